"""Scenes, problems, problem files, generation and the expert planner."""

import json

import numpy as np
import pytest

import avoid_everything as ae


def test_generated_problems_round_trip_through_a_problem_file(tmp_path, avoid_bin):
    problems = ae.generate("tabletop", seed=7, count=2, ik_retries=200)
    assert [p.env for p in problems] == ["tabletop", "tabletop"]
    path = tmp_path / "problems.json"
    ae.save_problems(problems, path)
    again = ae.load_problems(path)
    assert [p.to_dict() for p in again] == [p.to_dict() for p in problems]
    # The binary makes the same set from the same seed.
    avoid_bin("scene", "--env", "tabletop", "--seed", 7, "--count", 2, "--ik-retries", 200, "--no-pictures", "--out", tmp_path / "cli")
    cli = json.loads((tmp_path / "cli" / "problems.json").read_text())["problems"]
    assert cli == [p.to_dict() for p in problems]


def test_official_hdf5_problems_load():
    from conftest import FIXTURES

    problems = ae.load_problems(FIXTURES / "official_inference.hdf5")
    assert len(problems) > 0 and problems[0].start.shape == (7,)


def test_a_problem_from_arrays_and_its_scene():
    box = {"centre": np.array([0.5, 0.0, 0.2]), "dims": [0.2, 0.2, 0.4], "quaternion": [1.0, 0, 0, 0]}
    cyl = {"centre": [0.0, 0.6, 0.3], "radius": 0.05, "height": 0.6, "quaternion": [1.0, 0, 0, 0]}
    scene = ae.Scene(cuboids=[box], cylinders=[cyl])
    assert len(scene) == 2 and "cuboids=1" in repr(scene)
    d = scene.sdf(np.array([[0.5, 0.0, 0.2], [0.5, 0.0, 1.0], [0.0, 0.6, 0.3]]))
    np.testing.assert_allclose(d, [-0.1, 0.6, -0.05], atol=1e-12)
    pts = scene.surface_points(100, seed=3)
    assert pts.shape == (100, 3) and pts.dtype == np.float32
    assert np.all(np.abs(scene.sdf(pts.astype(np.float64))) < 1e-5)
    robot = ae.Robot()
    problem = ae.Problem(scene, robot.neutral, robot.target_pose(robot.neutral))
    assert problem.goal is None and problem.env is None
    assert ae.Scene.from_dict(problem.scene.to_dict()).to_dict() == scene.to_dict()


def test_plan_reaches_the_goal_without_collisions():
    problem = ae.generate("cubby", seed=4, ik_retries=200)[0]
    path = ae.plan(problem, planner="rrt-connect", seed=1)
    assert path.ndim == 2 and path.shape[1] == 7 and len(path) >= 2
    np.testing.assert_allclose(path[0], problem.start, atol=1e-9)
    np.testing.assert_allclose(path[-1], problem.goal, atol=1e-6)
    check = ae.collision_check(path, problem.scene, rule="planning", adapter="cpu")
    assert not check["scene_collision"].any() and not check["self_collision"].any()


def test_bad_scenes_and_problems_are_refused():
    with pytest.raises(ae.InvalidInputError, match="negative"):
        ae.Scene(cuboids=[{"centre": [0, 0, 0], "dims": [-1, 1, 1], "quaternion": [1, 0, 0, 0]}])
    with pytest.raises(ae.InvalidInputError, match="unknown field|missing field"):
        ae.Scene(cuboids=[{"center": [0, 0, 0], "dims": [1, 1, 1], "quaternion": [1, 0, 0, 0]}])
    robot = ae.Robot()
    bent = robot.target_pose(robot.neutral)
    bent[:3, :3] *= 2.0
    with pytest.raises(ae.InvalidInputError, match="target pose"):
        ae.Problem(ae.Scene(), robot.neutral, bent)
    with pytest.raises(FileNotFoundError):
        ae.load_problems("/nonexistent/problems.json")
    with pytest.raises(ae.InvalidInputError, match="env|environment|cubby"):
        ae.generate("kitchen")
    with pytest.raises(ae.InvalidInputError, match="goal"):
        ae.plan(ae.Problem(ae.Scene(), robot.neutral, robot.target_pose(robot.neutral)))
