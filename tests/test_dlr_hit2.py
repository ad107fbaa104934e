"""The DLR/HIT Hand II model against its published numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nicag_hands.dlr_hit2 import FINGERS, URDF
from nicag_hands.dlr_hit2 import generate_urdf


def test_urdf_is_what_the_generator_writes():
    assert URDF.read_text() == generate_urdf.build_urdf()


def test_twenty_joints_in_the_paper_order(dlr):
    expected = tuple(f"{f}_j{k}" for f in FINGERS for k in range(4))
    assert dlr.spec.joint_names == expected
    assert len(dlr.spec.couplings) == 5
    for finger in FINGERS:
        assert any(c.follower == f"{finger}_j3" and c.source == f"{finger}_j2" and c.multiplier == 1
                   for c in dlr.spec.couplings)


def test_limits_are_the_published_software_limits(dlr):
    deg = math.pi / 180
    for finger in FINGERS:
        i = dlr.spec.index(f"{finger}_j0")
        assert dlr.spec.lower[i:i + 4] == pytest.approx([-15 * deg, 5 * deg, 5 * deg, 5 * deg])
        assert dlr.spec.upper[i:i + 4] == pytest.approx([15 * deg, 85 * deg, 65 * deg, 65 * deg])
        assert dlr.spec.effort[i:i + 4] == pytest.approx([15, 1.15, 0.6, 0.35])
        assert dlr.spec.damping[i:i + 4] == pytest.approx([0.5] * 4)


def test_published_worked_check_of_the_middle_finger(dlr):
    kin = dlr.kinematics(dtype=torch.float64)
    theta = torch.zeros(2, 20, dtype=torch.float64)
    m = dlr.spec.index("middle_j0")
    theta[1, m + 1:m + 4] = torch.tensor([0.8, 0.6, 0.6])
    tips = kin.link_poses(theta)["middle_tip"][:, :3, 3] * 1000
    assert np.abs(tips[0].numpy() - [-3.7, 10.0, 223.8]).max() < 1.0
    assert np.abs(tips[1].numpy() - [84, 10, 150]).max() < 1.0


def test_flexion_curls_toward_the_palm_side(dlr):
    kin = dlr.kinematics(dtype=torch.float64)
    tips = kin.fingertips(torch.tensor(np.stack([dlr.spec.pregrasp, dlr.spec.closed])))
    moved = tips[1] - tips[0]
    for k, finger in enumerate(FINGERS[1:], start=1):
        assert moved[k, 0] > 0.04 and moved[k, 2] < -0.05, finger  # toward +x, down the palm


def test_geometry_stays_inside_the_published_palm_extent(dlr):
    palm = dlr.link_meshes()["palm"]
    lo, hi = palm.bounds * 1000
    assert (lo >= np.array([-38, -62, -12]) - 1e-6).all() and (hi <= np.array([87, 65, 132]) + 1e-6).all()
    open_hand = dlr.mesh(dlr.spec.pregrasp)
    assert open_hand.bounds[1, 2] * 1000 == pytest.approx(117.78 + 55 + 25 + 26.6, abs=1.5)


def test_closed_configuration_does_not_self_penetrate(dlr):
    import trimesh

    manager = trimesh.collision.CollisionManager()
    for name, mesh in dlr.link_meshes(dlr.spec.closed).items():
        manager.add_object(name, mesh)
    _, pairs = manager.in_collision_internal(return_names=True)
    finger = lambda link: link.split("_")[0]  # noqa: E731
    across = [p for p in pairs if finger(p[0]) != finger(p[1]) and "palm" not in p]
    assert not across
