"""The wheel imports cleanly and carries its type information."""

import subprocess
import sys
from pathlib import Path

import avoid_everything as ae


def test_imports_without_warnings():
    out = subprocess.run(
        [sys.executable, "-W", "error", "-c", "import avoid_everything as ae; print(ae.__version__)"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ae.__version__ and out.stderr == ""


def test_ships_type_stubs():
    package = Path(ae.__file__).parent
    assert (package / "py.typed").exists()
    stubs = (package / "_native.pyi").read_text()
    for name in ["class Policy", "class Robot", "class Scene", "class Problem", "def evaluate", "def train"]:
        assert name in stubs, name


def test_public_names_have_docstrings():
    for name in ae.__all__:
        obj = getattr(ae, name)
        assert obj.__doc__, name
