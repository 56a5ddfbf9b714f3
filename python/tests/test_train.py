"""Training from Python: a short run, Ctrl-C (a checkpoint, then
KeyboardInterrupt), and resuming from that checkpoint."""

import signal
import subprocess
import sys
import time

import pytest

import avoid_everything as ae
from conftest import FIXTURES

DATA = FIXTURES / "official_train.hdf5"
TINY = dict(small=True, d_model=32, layers=1, batch=2, checkpoint_every=1000)

# A tiny step takes about a millisecond: the run must be far longer than the
# wait for its first logged steps, or the SIGINT can come after it has ended.
# The child sets Python's own Ctrl-C handler, as an interactive session has:
# a test run started in the background of a shell without job control (`nohup
# … &`) inherits SIGINT ignored, and Python then leaves it ignored, so the
# signal would never arrive (three CI runs started that way hung or ran to the end).
SCRIPT = """
import signal
import sys
signal.signal(signal.SIGINT, signal.default_int_handler)
import avoid_everything as ae
ae.train(data=sys.argv[1], out=sys.argv[2], steps=1000000, adapter="cpu", quiet=True,
         small=True, d_model=32, layers=1, batch=2, checkpoint_every=1000)
"""


def test_ctrl_c_writes_a_checkpoint_and_the_run_resumes(tmp_path):
    run = tmp_path / "run"
    child = subprocess.Popen(
        [sys.executable, "-c", SCRIPT, str(DATA), str(run)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    log = run / "log.csv"
    began = time.time()
    while not (log.exists() and len(log.read_text().splitlines()) >= 2):
        assert child.poll() is None, child.communicate()
        assert time.time() - began < 300, "no step logged"
        time.sleep(0.2)
    child.send_signal(signal.SIGINT)
    try:
        _, stderr = child.communicate(timeout=300)
    finally:
        if child.poll() is None:  # timed out: the run must not outlive the test
            child.kill()
            child.communicate()
    assert child.returncode != 0 and "KeyboardInterrupt" in stderr, stderr
    assert (run / "weights.safetensors").exists() and (run / "optimizer.safetensors").exists()
    done = len(log.read_text().splitlines()) - 1
    assert 1 <= done < 1000000

    summary = ae.train(data=DATA, out=run, steps=done + 2, resume=True, adapter="cpu", quiet=True, **TINY)
    assert summary["resumed_at"] == done and summary["steps"] == done + 2
    assert not summary["interrupted"]
    policy = ae.Policy(summary["weights"], adapter="cpu")
    assert policy.config["d_model"] == 32


def test_unknown_settings_are_refused(tmp_path):
    with pytest.raises(ae.InvalidInputError, match="learning_rate"):
        ae.train(data=DATA, out=tmp_path / "r", learning_rate=1.0, adapter="cpu", quiet=True)


def test_rope_and_dagger_run_with_the_clis_flags(tmp_path):
    from conftest import DEFAULT_WEIGHTS

    rope = ae.rope(
        DEFAULT_WEIGHTS, DATA, tmp_path / "rope", updates=1, max_iterations=2, batch=2, rollout_steps=5,
        adapter="cpu", quiet=True,
    )
    assert 1 <= rope["iterations"] <= 2 and rope["rolled_out"] >= 2
    assert (tmp_path / "rope" / "weights.safetensors").exists()
    dagger = ae.dagger(
        DEFAULT_WEIGHTS, DATA, tmp_path / "dagger", rounds=1, problems_per_round=2, steps_per_round=1, batch=2,
        rollout_batch=2, adapter="cpu", quiet=True,
    )
    assert len(dagger["rounds"]) == 1 and dagger["steps"] == 1
    with pytest.raises(ae.InvalidInputError, match="--updates"):
        ae.rope(DEFAULT_WEIGHTS, DATA, tmp_path / "bad", updates=0, adapter="cpu", quiet=True)
    with pytest.raises(ae.InvalidInputError, match="--warp"):
        ae.dagger(DEFAULT_WEIGHTS, DATA, tmp_path / "bad2", warp=9, adapter="cpu", quiet=True)
