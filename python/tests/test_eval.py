"""Rollouts and evaluation reproduce `avoid eval` on the same problems."""

import json

import numpy as np

import avoid_everything as ae
from conftest import DEFAULT_WEIGHTS


def test_evaluate_and_rollout_reproduce_avoid_eval(tmp_path, avoid_bin):
    problems = ae.generate("cubby", seed=11, count=3, ik_retries=200)
    path = tmp_path / "problems.json"
    ae.save_problems(problems, path)
    avoid_bin("eval", "--weights", DEFAULT_WEIGHTS, "--problems", path, "--batch", 2, "--out", tmp_path / "eval")
    want = json.loads((tmp_path / "eval" / "eval.json").read_text())

    policy = ae.Policy(DEFAULT_WEIGHTS, adapter="cpu")
    got = ae.evaluate(policy, path, batch=2)
    assert got["summary"] == want["summary"]
    assert got["problems"] == want["problems"]

    run = ae.rollout(policy, problems, steps=70, batch=2)
    assert run["summary"] == want["summary"] and run["results"] == want["problems"]
    robot = ae.Robot()
    for p, traj, r in zip(problems, run["trajectories"], run["results"]):
        assert traj.shape == (r["states"], 7)
        np.testing.assert_allclose(traj[0], p.start, atol=1e-6)
        # The reported final error is the distance of the last state's gripper to the target.
        err_cm = 100 * np.linalg.norm(robot.target_pose(traj[-1])[:3, 3] - p.target[:3, 3])
        assert abs(err_cm - r["position_error_cm"]) < 1e-3


def test_a_rollout_runs_the_steps_asked():
    problems = ae.generate("tabletop", seed=12, count=2, ik_retries=200)
    run = ae.rollout(None, problems, steps=5, adapter="cpu")
    for traj in run["trajectories"]:
        assert 1 <= len(traj) <= 6


def test_depth_observation_matches_avoid_eval(tmp_path, avoid_bin):
    problems = ae.generate("tabletop", seed=13, count=1, ik_retries=200)
    path = tmp_path / "problems.json"
    ae.save_problems(problems, path)
    avoid_bin("eval", "--weights", DEFAULT_WEIGHTS, "--problems", path, "--observation", "depth", "--out", tmp_path / "eval")
    want = json.loads((tmp_path / "eval" / "eval-depth.json").read_text())
    got = ae.evaluate(ae.Policy(DEFAULT_WEIGHTS, adapter="cpu"), path, observation="depth")
    assert got["problems"] == want["problems"] and got["summary"] == want["summary"]
