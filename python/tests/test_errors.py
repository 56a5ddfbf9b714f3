"""Bad input gets a clear, typed error, never garbage."""

import numpy as np
import pytest

import avoid_everything as ae


@pytest.fixture(scope="module")
def setup():
    policy = ae.Policy(adapter="cpu")
    problem = ae.generate("cubby", seed=1, ik_retries=200)[0]
    pts = problem.scene.surface_points(policy.obstacle_points)
    return policy, problem, pts


def test_wrong_shapes(setup):
    policy, problem, pts = setup
    with pytest.raises(ae.InvalidInputError, match="obstacle_points.*shape"):
        policy.step(pts[:10], problem.start, problem.target)
    with pytest.raises(ae.InvalidInputError, match="q.*shape"):
        policy.step(pts, problem.start[:6], problem.target)
    with pytest.raises(ae.InvalidInputError, match="target.*shape"):
        policy.step(pts, problem.start, problem.target[:3])


def test_wrong_dtypes(setup):
    policy, problem, pts = setup
    with pytest.raises(TypeError, match="q has dtype int64"):
        policy.step(pts, np.zeros(7, dtype=np.int64), problem.target)
    with pytest.raises(ae.InvalidTypeError, match="dtype"):
        policy.step(pts.astype(str), problem.start, problem.target)


def test_non_finite_and_out_of_range(setup):
    policy, problem, pts = setup
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        policy.step(bad, problem.start, problem.target)
    with pytest.raises(ae.InvalidInputError, match="joint limits"):
        policy.step(pts, problem.start + 10.0, problem.target)
    skew = problem.target.copy()
    skew[0, 1] += 0.5
    with pytest.raises(ae.InvalidInputError, match="target"):
        policy.step(pts, problem.start, skew)


def test_non_contiguous_inputs_are_fine(setup):
    policy, problem, pts = setup
    wide = np.zeros((pts.shape[0], 6), dtype=np.float32)
    wide[:, ::2] = pts
    a = policy.step(wide[:, ::2], problem.start, problem.target)
    b = policy.step(pts, problem.start, problem.target)
    np.testing.assert_array_equal(a.next_q, b.next_q)


def test_missing_and_malformed_weights(tmp_path):
    with pytest.raises(FileNotFoundError):
        ae.Policy(tmp_path / "none.safetensors", adapter="cpu")
    (tmp_path / "junk.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ae.InvalidInputError, match="junk"):
        ae.Policy(tmp_path / "junk.safetensors", adapter="cpu")
    with pytest.raises(ae.InvalidInputError, match="adapter"):
        ae.Policy(adapter="quantum")


def test_forward_argument_count(setup):
    policy, _, _ = setup
    with pytest.raises(ae.InvalidInputError, match="4 arguments"):
        policy.forward(np.zeros((1, 10, 3), np.float32))


def test_every_error_is_an_avoid_error():
    for cls in [ae.InvalidInputError, ae.InvalidTypeError, ae.AvoidFileNotFoundError, ae.AvoidOSError, ae.DeviceError]:
        assert issubclass(cls, ae.AvoidError)


def test_a_policy_can_insist_on_its_model():
    from conftest import fixture_weights

    _, mpinets = fixture_weights("mpinets_small.safetensors", "")
    assert ae.Policy(mpinets, adapter="cpu", model="mpinets").model == "mpinets"
    with pytest.raises(ae.InvalidInputError, match="mpinets model, not mpiformer"):
        ae.Policy(mpinets, adapter="cpu", model="mpiformer")
    with pytest.raises(ae.InvalidInputError, match="model 'transformer'"):
        ae.Policy(adapter="cpu", model="transformer")
