"""Policy: the official forward against the committed PyTorch fixtures, the
control-loop step against `avoid infer`, batching, and torch interop."""

import numpy as np
import pytest

import avoid_everything as ae
from conftest import DEFAULT_WEIGHTS, fixture_weights, read_safetensors, safetensors_bytes


@pytest.mark.parametrize(
    "fixture, prefix, names",
    [
        ("mpiformer_small.safetensors", "mpiformer.", ["point_cloud", "point_cloud_labels", "q", "bounds"]),
        ("mpinets_small.safetensors", "", ["xyz", "q"]),
    ],
)
@pytest.mark.parametrize("adapter", ["cpu", "software"])
def test_forward_reproduces_the_pytorch_fixture(fixture, prefix, names, adapter):
    tensors, weights = fixture_weights(fixture, prefix)
    policy = ae.Policy(weights, adapter=adapter)
    assert policy.model == ("mpiformer" if prefix else "mpinets")
    delta = policy.forward(*[tensors[n] for n in names])
    want = tensors["stage.delta_q"]
    assert delta.dtype == np.float32 and delta.shape == want.shape
    scale = np.abs(want).max()
    assert np.abs(delta - want).max() <= 1e-4 * scale + 1e-6, (delta, want)


def test_forward_takes_torch_tensors_and_gives_one_back():
    torch = pytest.importorskip("torch")
    tensors, weights = fixture_weights("mpiformer_small.safetensors", "mpiformer.")
    policy = ae.Policy(weights, adapter="cpu")
    args = [torch.from_numpy(tensors[n].copy()) for n in ["point_cloud", "point_cloud_labels", "q", "bounds"]]
    delta = policy(*args)
    assert isinstance(delta, torch.Tensor)
    np.testing.assert_array_equal(delta.numpy(), policy.forward(*[a.numpy() for a in args]))


def _observation(policy, count=2, seed=3):
    problems = ae.generate("cubby", seed=seed, count=count, ik_retries=200)
    pts = np.stack([p.scene.surface_points(policy.obstacle_points, seed=1, index=i) for i, p in enumerate(problems)])
    q = np.stack([p.start for p in problems])
    target = np.stack([p.target for p in problems])
    return pts, q, target


def test_step_equals_avoid_infer(tmp_path, avoid_bin):
    policy = ae.Policy(DEFAULT_WEIGHTS, adapter="cpu")
    pts, q, target = _observation(policy)
    step = policy.step(pts, q, target)
    obs = tmp_path / "obs.safetensors"
    obs.write_bytes(safetensors_bytes({"obstacle_points": pts, "q": q, "target": target}))
    out = tmp_path / "out.safetensors"
    avoid_bin("infer", "--weights", DEFAULT_WEIGHTS, "--input", obs, "--out", out)
    want, _ = read_safetensors(out)
    for name in ["next_q", "delta", "delta_normalized"]:
        np.testing.assert_array_equal(getattr(step, name), want[name], err_msg=name)
    np.testing.assert_allclose(step.next_q - q, step.delta, atol=1e-12)


def test_a_batch_is_its_rows_stepped_alone():
    policy = ae.Policy(adapter="cpu")
    pts, q, target = _observation(policy, count=3, seed=5)
    batch = policy.step(pts, q, target)
    assert batch.next_q.shape == (3, 7)
    for i in range(3):
        one = policy.step(pts[i], q[i], target[i])
        assert one.next_q.shape == (7,)
        np.testing.assert_allclose(one.next_q, batch.next_q[i], atol=1e-5)


def test_float64_points_and_float32_poses_are_accepted():
    policy = ae.Policy(adapter="cpu")
    pts, q, target = _observation(policy, count=1)
    a = policy.step(pts[0], q[0], target[0])
    b = policy.step(pts[0].astype(np.float64), q[0].astype(np.float32), target[0].astype(np.float32))
    np.testing.assert_allclose(a.next_q, b.next_q, atol=1e-4)


def test_step_depth_sees_the_scene_through_a_camera():
    policy = ae.Policy(adapter="cpu")
    robot = ae.Robot()
    problem = ae.generate("tabletop", seed=2, ik_retries=200)[0]
    # A camera at x = 2 m looking back along -x at the robot (OpenCV axes:
    # x right = world y, y down = world -z, z forward = world -x), seeing a
    # flat wall 1 m away everywhere.
    camera = np.array([[0, 0, -1, 2.0], [1, 0, 0, 0], [0, -1, 0, 0.5], [0, 0, 0, 1.0]])
    depth = np.full((480, 640), 1.0, dtype=np.float32)
    step = policy.step_depth(depth, camera, problem.start, problem.target)
    assert step.next_q.shape == (7,) and np.all(np.isfinite(step.next_q))
    lower, upper = robot.joint_limits
    assert np.all(step.next_q >= lower - 1e-9) and np.all(step.next_q <= upper + 1e-9)
    with pytest.raises(ae.InvalidInputError, match="depth"):
        policy.step_depth(depth[:10], camera, problem.start, problem.target)


def test_repr_and_properties():
    policy = ae.Policy(adapter="cpu")
    assert "mpiformer" in repr(policy) and policy.source == "the default model"
    assert policy.config["obstacle_points"] == policy.obstacle_points
    assert "host" in policy.adapter.lower() or "cpu" in policy.adapter.lower()
