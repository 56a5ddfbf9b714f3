"""The Python examples run (briefly) and print what they promise."""

import subprocess
import sys

from conftest import REPO

EXAMPLES = REPO / "examples" / "python"


def run(script, *args):
    out = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_control_loop():
    text = run("control_loop.py", "--steps", "3", "--hz", "1000", "--adapter", "cpu")
    assert "achieved" in text and "final distance" in text


def test_evaluate():
    text = run("evaluate.py", "--count", "1", "--adapter", "cpu")
    assert "tabletop" in text and "cubby" in text


def test_bench_step():
    text = run("bench_step.py", "--calls", "2", "--adapter", "cpu")
    assert "| 2 |" in text and "added per call" in text
