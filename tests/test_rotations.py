import numpy as np
import pinocchio as pin
import pytest
import torch
from scipy.spatial.transform import Rotation

from nicag import rotations as R
from nicag.urdf import _rpy_matrix

f64 = torch.float64


def test_quaternion_matrix_round_trip():
    q = R.random_quaternions(500, generator=torch.Generator().manual_seed(0), dtype=f64)
    m = R.quat_to_matrix(q)
    assert torch.allclose(m @ m.transpose(-1, -2), torch.eye(3, dtype=f64).expand(500, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(m), torch.ones(500, dtype=f64), atol=1e-12)
    assert torch.allclose(R.matrix_to_quat(m), q, atol=1e-10)


def test_quaternion_convention_is_wxyz_like_scipy():
    q = R.random_quaternions(50, generator=torch.Generator().manual_seed(1), dtype=f64)
    xyzw = q[:, [1, 2, 3, 0]].numpy()
    assert np.allclose(R.quat_to_matrix(q).numpy(), Rotation.from_quat(xyzw).as_matrix(), atol=1e-12)


def test_matrix_to_quat_near_180_degrees():
    # the w ~ 0 branch: rotations by pi about each axis
    for axis in torch.eye(3, dtype=f64):
        m = R.axis_angle_to_matrix(axis, torch.tensor(np.pi, dtype=f64))
        assert torch.allclose(R.quat_to_matrix(R.matrix_to_quat(m)), m, atol=1e-12)


def test_quat_multiply_composes_rotations():
    g = torch.Generator().manual_seed(2)
    a, b = R.random_quaternions(20, g, f64), R.random_quaternions(20, g, f64)
    assert torch.allclose(R.quat_to_matrix(R.quat_multiply(a, b)), R.quat_to_matrix(a) @ R.quat_to_matrix(b), atol=1e-12)


def test_rot6d_round_trip_and_gram_schmidt():
    m = R.quat_to_matrix(R.random_quaternions(100, torch.Generator().manual_seed(3), f64))
    assert torch.allclose(R.rot6d_to_matrix(R.matrix_to_rot6d(m)), m, atol=1e-12)
    noisy = R.rot6d_to_matrix(torch.randn(100, 6, dtype=f64))
    assert torch.allclose(noisy @ noisy.transpose(-1, -2), torch.eye(3, dtype=f64).expand(100, 3, 3), atol=1e-12)
    assert (torch.linalg.det(noisy) > 0).all()


def test_rpy_matches_urdf_reader_and_pinocchio():
    rng = np.random.default_rng(4)
    for rpy in rng.uniform(-np.pi, np.pi, size=(20, 3)):
        ours = R.rpy_to_matrix(torch.tensor(rpy)).numpy()
        assert np.allclose(ours, pin.rpy.rpyToMatrix(*rpy), atol=1e-12)
        assert np.allclose(ours, _rpy_matrix(*rpy), atol=1e-12)


def test_axis_angle_matches_scipy():
    rng = np.random.default_rng(5)
    axis = rng.normal(size=(30, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(-3, 3, 30)
    ours = R.axis_angle_to_matrix(torch.tensor(axis), torch.tensor(angle)).numpy()
    assert np.allclose(ours, Rotation.from_rotvec(axis * angle[:, None]).as_matrix(), atol=1e-12)


def test_random_quaternions_are_seeded_and_spread():
    a = R.random_quaternions(4000, torch.Generator().manual_seed(6), f64)
    b = R.random_quaternions(4000, torch.Generator().manual_seed(6), f64)
    assert torch.equal(a, b)
    # uniform on SO(3): the mean rotation matrix is near zero
    assert R.quat_to_matrix(a).mean(0).abs().max() < 0.05


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rotation_gradients_are_finite(dtype):
    q = R.random_quaternions(8, torch.Generator().manual_seed(7), dtype).requires_grad_(True)
    r6 = torch.randn(8, 6, dtype=dtype, requires_grad=True)
    (R.quat_to_matrix(q).sum() + R.rot6d_to_matrix(r6).sum()).backward()
    assert torch.isfinite(q.grad).all() and torch.isfinite(r6.grad).all()
