"""Robot: FK against `avoid robot fk`, the spheres, and the collision check."""

import json

import numpy as np
import pytest

import avoid_everything as ae


def test_fk_equals_the_binarys(avoid_bin):
    robot = ae.Robot()
    rng = np.random.default_rng(0)
    lower, upper = robot.joint_limits
    qs = rng.uniform(lower, upper, size=(3, 7))
    frames = robot.fk(qs)
    assert frames.shape == (3, len(robot.frame_names), 4, 4)
    spheres = robot.spheres(qs)
    targets = robot.target_pose(qs)
    for i, q in enumerate(qs):
        report = json.loads(avoid_bin("robot", "fk", "--q", ",".join(repr(float(v)) for v in q), "--spheres"))
        assert [f["name"] for f in report["frames"]] == robot.frame_names
        want = np.array([f["matrix"] for f in report["frames"]])
        np.testing.assert_allclose(frames[i], want, atol=1e-12)
        np.testing.assert_allclose(targets[i], np.array(report["target"]["matrix"]), atol=1e-12)
        want_spheres = np.array([s["centre"] + [s["radius"]] for s in report["spheres"]])
        np.testing.assert_allclose(spheres[i], want_spheres, atol=1e-12)


def test_fk_is_rigid_and_starts_at_the_base():
    robot = ae.Robot()
    frames = robot.fk(robot.neutral[None])[0]
    np.testing.assert_allclose(frames[0], np.eye(4), atol=1e-12)
    for m in frames:
        np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-9)


def _box(centre, dims):
    return {"centre": list(centre), "dims": list(dims), "quaternion": [1, 0, 0, 0]}


def test_collision_check_sees_a_box_through_the_arm():
    robot = ae.Robot()
    q = robot.neutral
    hand = robot.target_pose(q)[:3, 3]
    hit = ae.Scene(cuboids=[_box(hand, [0.2, 0.2, 0.2])])
    far = ae.Scene(cuboids=[_box([3.0, 3.0, 3.0], [0.2, 0.2, 0.2])])
    for adapter in ["cpu", "software"]:
        both = ae.collision_check(np.stack([q, q]), hit, adapter=adapter)
        assert both["scene_collision"].tolist() == [True, True]
        assert float(both["scene_clearance"][0]) < 0
        clear = ae.collision_check(q, far, adapter=adapter)
        assert not clear["scene_collision"] and not clear["self_collision"]
        assert float(clear["scene_clearance"]) > 2.0


def test_collision_check_clearance_matches_the_spheres_and_the_sdf():
    robot = ae.Robot()
    q = robot.neutral
    scene = ae.Scene(cuboids=[_box([0.6, 0.0, 0.3], [0.1, 0.8, 0.6])])
    spheres = robot.spheres(q[None])[0]
    expected = np.min(scene.sdf(spheres[:, :3]) - spheres[:, 3])
    got = ae.collision_check(q, scene, adapter="cpu")["scene_clearance"]
    assert abs(float(got) - expected) < 1e-5


def test_bad_configurations_are_refused():
    robot = ae.Robot()
    with pytest.raises(ae.InvalidInputError, match="shape"):
        robot.fk(np.zeros((2, 6)))
    with pytest.raises(ValueError, match="not finite"):
        robot.fk(np.full((1, 7), np.nan))
    with pytest.raises(ae.InvalidInputError, match="rule"):
        ae.collision_check(robot.neutral, ae.Scene(), rule="loose")
