"""Torch kinematics against Pinocchio (the independent reference) and autograd, float64."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import torch

import nicag
from nicag.errors import InputError
from nicag.rotations import quat_to_matrix, random_quaternions, rotation_angle_between


def random_theta(hand, n, seed=0):
    """Configurations uniform within the limits, with couplings holding."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(hand.spec.lower, hand.spec.upper, size=(n, hand.spec.dof))
    return torch.tensor(hand.spec.couple(theta))


def pinocchio_q(hand, theta_row):
    model = hand.pinocchio_model
    q = np.zeros(model.nq)
    for k, name in enumerate(hand.spec.joint_names):
        q[model.idx_qs[model.getJointId(name)]] = theta_row[k]
    return q


def test_link_poses_match_pinocchio(hand):
    kin = hand.kinematics(dtype=torch.float64)
    model = hand.pinocchio_model
    data = model.createData()
    theta = random_theta(hand, 40)
    poses = kin.link_poses(theta)
    assert set(poses) == set(hand.urdf_info.links)
    for b in range(len(theta)):
        pin.framesForwardKinematics(model, data, pinocchio_q(hand, theta[b].numpy()))
        for link, pose in poses.items():
            ref = data.oMf[model.getFrameId(link, pin.FrameType.BODY)]
            assert np.abs(pose[b, :3, 3].numpy() - ref.translation).max() < 1e-9, link
            angle = rotation_angle_between(pose[b, :3, :3], torch.tensor(ref.rotation))
            assert float(angle) < 1e-7, link  # arccos near 1 loses half the digits
            assert np.abs(pose[b, :3, :3].numpy() - ref.rotation).max() < 1e-9, link


def test_jacobians_match_pinocchio(hand):
    kin = hand.kinematics(dtype=torch.float64)
    model = hand.pinocchio_model
    data = model.createData()
    links = [name for name in kin.link_names if name != hand.urdf_info.root_link]
    index = [kin.link_names.index(name) for name in links]
    for theta in random_theta(hand, 5, seed=1):
        def positions_and_rotations(th):
            poses = kin.link_poses_tensor(th)[index]
            return poses[:, :3, 3], poses[:, :3, :3]

        d_pos, d_rot = torch.autograd.functional.jacobian(positions_and_rotations, theta)
        rot = positions_and_rotations(theta)[1]
        q = pinocchio_q(hand, theta.numpy())
        for k, link in enumerate(links):
            ref = pin.computeFrameJacobian(
                model, data, q, model.getFrameId(link, pin.FrameType.BODY), pin.LOCAL_WORLD_ALIGNED
            )
            for j, joint in enumerate(hand.spec.joint_names):
                column = ref[:, model.idx_vs[model.getJointId(joint)]]
                assert np.abs(d_pos[k, :, j].numpy() - column[:3]).max() < 1e-9, (link, joint)
                # angular velocity: the skew matrix dR/dtheta R^T
                omega = d_rot[k, :, :, j] @ rot[k].T
                vee = torch.stack([omega[2, 1], omega[0, 2], omega[1, 0]])
                assert np.abs(vee.numpy() - column[3:]).max() < 1e-9, (link, joint)


def test_surface_points_pass_gradcheck(hand):
    kin = hand.kinematics(dtype=torch.float64)
    theta = random_theta(hand, 2, seed=2).requires_grad_(True)
    t = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
    q = random_quaternions(2, dtype=torch.float64).requires_grad_(True)

    def points(t, q, theta):
        return kin.surface_points(nicag.Grasp(t, q, theta))[:, ::7]

    assert torch.autograd.gradcheck(points, (t, q, theta), eps=1e-6, atol=1e-7)


def test_gradients_reach_wrist_and_every_joint(hand):
    kin = hand.kinematics(dtype=torch.float64)
    theta = random_theta(hand, 3, seed=3).requires_grad_(True)
    t = torch.zeros(3, 3, dtype=torch.float64, requires_grad=True)
    q = random_quaternions(3, dtype=torch.float64).requires_grad_(True)
    target = torch.randn(kin.num_surface_points, 3, dtype=torch.float64)
    loss = ((kin.surface_points(nicag.Grasp(t, q, theta)) - target) ** 2).sum()
    loss.backward()
    assert (t.grad.abs().sum(-1) > 0).all()
    assert (q.grad.abs().sum(-1) > 0).all()
    moved = theta.grad.abs().sum(0)
    assert (moved > 0).all(), [j for j, g in zip(hand.spec.joint_names, moved) if g == 0]


def test_batched_equals_one_by_one(hand):
    kin = hand.kinematics(dtype=torch.float64)
    theta = random_theta(hand, 6, seed=4)
    grasp = nicag.Grasp(torch.randn(6, 3, dtype=torch.float64), random_quaternions(6, dtype=torch.float64), theta)
    batched = kin.surface_points(grasp)
    single = torch.stack([kin.surface_points(grasp[b]) for b in range(6)])
    assert torch.allclose(batched, single, atol=1e-12)
    nested = kin.surface_points(nicag.Grasp(grasp.t.reshape(2, 3, 3), grasp.q.reshape(2, 3, 4), theta.reshape(2, 3, -1)))
    assert torch.allclose(nested.reshape(batched.shape), batched, atol=1e-12)


def test_wrist_pose_moves_every_link_rigidly(hand):
    kin = hand.kinematics(dtype=torch.float64)
    theta = random_theta(hand, 4, seed=5)
    grasp = nicag.Grasp(torch.randn(4, 3, dtype=torch.float64), random_quaternions(4, dtype=torch.float64), theta)
    base = kin.link_poses_tensor(theta)
    world = kin.link_poses_tensor(theta, wrist=grasp)
    expected = grasp.wrist_matrix()[:, None] @ base
    assert torch.allclose(world, expected, atol=1e-12)
    points_base = kin.surface_points(theta)
    points_world = kin.surface_points(grasp)
    rot = quat_to_matrix(grasp.q)
    assert torch.allclose(points_world, points_base @ rot.transpose(-1, -2) + grasp.t[:, None], atol=1e-12)


def test_float32_agrees_with_float64(hand):
    theta = random_theta(hand, 8, seed=6)
    p64 = hand.kinematics(dtype=torch.float64).surface_points(theta)
    p32 = hand.kinematics(dtype=torch.float32).surface_points(theta.float())
    assert p32.dtype == torch.float32
    assert (p32.double() - p64).abs().max() < 1e-5


def test_surface_points_are_fixed_and_on_the_geometry(hand):
    kin = hand.kinematics(dtype=torch.float64)
    again = nicag.load_hand(hand.spec).kinematics(dtype=torch.float64)
    assert torch.equal(kin.chunk_points, again.chunk_points)
    assert 0.5 * hand.spec.surface_points <= kin.num_surface_points <= 1.5 * hand.spec.surface_points
    assert set(kin.surface_links) == set(hand.spec.geometry_links)
    theta = random_theta(hand, 1, seed=7)[0]
    points = kin.surface_points(theta).numpy()
    mesh = hand.mesh(theta)
    _, distance, _ = mesh.nearest.on_surface(points)
    assert distance.max() < 1e-9


@pytest.mark.parametrize(
    "bad, message",
    [
        (lambda dof: torch.zeros(dof + 1, dtype=torch.float64), "entries"),
        (lambda dof: torch.full((2, dof), float("nan"), dtype=torch.float64), "NaN"),
        (lambda dof: torch.full((dof,), float("inf"), dtype=torch.float64), "inf"),
        (lambda dof: torch.zeros(dof, dtype=torch.long), "floating"),
        (lambda dof: torch.zeros(dof, dtype=torch.float32), "dtype"),
        (lambda dof: torch.tensor(0.0, dtype=torch.float64), "shape"),
    ],
)
def test_bad_theta_is_refused_by_name(hand, bad, message):
    kin = hand.kinematics(dtype=torch.float64)
    with pytest.raises(InputError, match=message):
        kin.link_poses(bad(hand.spec.dof))
    with pytest.raises(InputError, match=message):
        kin.surface_points(bad(hand.spec.dof))


def test_bad_wrist_is_refused(hand):
    kin = hand.kinematics(dtype=torch.float64)
    theta = random_theta(hand, 3)
    with pytest.raises(InputError, match="wrist"):
        kin.link_poses(theta, wrist=torch.eye(3, dtype=torch.float64))
    with pytest.raises(InputError, match="batch shape"):
        kin.link_poses(theta, wrist=torch.eye(4, dtype=torch.float64).expand(2, 4, 4))
