"""The finger-finger overlap term measures only spheres whose clusters come near; these
checks hold it to numbers worked by hand and to the brute-force sum over every pair."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nicag.energy import terms
from nicag.energy.hand_body import CLUSTER_SIZE, HandBody
from nicag.energy.hand_spheres import HandSpheres, hand_spheres


def _spheres(links, centres, radii, fingers) -> HandSpheres:
    empty = np.zeros(0)
    return HandSpheres(pad_link=np.zeros(0, int), pad_point=np.zeros((0, 3)), pad_finger=np.zeros(0, int),
                       pad_distal=empty.astype(bool), sphere_link=np.array(links), sphere_centre=np.array(centres, float),
                       sphere_radius=np.array(radii, float), sphere_finger=np.array(fingers), opposing=0)


def _translations(*offsets) -> torch.Tensor:
    """(1, L, 4, 4) link poses: link k moved by offsets[k]."""
    poses = torch.eye(4, dtype=torch.float64).repeat(1, len(offsets), 1, 1)
    poses[0, :, :3, 3] = torch.tensor(offsets, dtype=torch.float64)
    return poses


def test_overlap_worked_by_hand():
    # link 0 (finger 0): radius 1 cm at the origin; link 1 (finger 1): radius 1 cm at x;
    # link 2 (finger 0 again, 1.5 cm from link 0's sphere): the same finger never counts;
    # link 3 (the palm, finger -1) sits on link 1's sphere and never counts either
    body = HandBody(_spheres([0, 1, 2, 3], [[0, 0, 0]] * 4, [0.01] * 4, [0, 1, 0, -1]), torch.float64)
    # total: (2 cm - x) from links 0-1 plus (2 cm - |x - 1.5 cm|) from links 2-1, where positive
    for x, expected in [(0.015, 0.005 + 0.020), (0.025, 0.0 + 0.010), (0.005, 0.015 + 0.010), (0.04, 0.0)]:
        poses = _translations((0, 0, 0), (x, 0, 0), (0.015, 0, 0), (x, 0, 0))
        centres = body.sphere_centres(poses)
        assert float(body.self_overlap(poses, centres)) == pytest.approx(expected, abs=1e-11)


def test_coincident_centres_give_a_finite_gradient():
    body = HandBody(_spheres([0, 1], [[0, 0, 0]] * 2, [0.01] * 2, [0, 1]), torch.float64)
    poses = _translations((0, 0, 0), (0, 0, 0))
    centres = body.sphere_centres(poses).requires_grad_(True)
    value = body.self_overlap(poses, centres)
    (grad,) = torch.autograd.grad(value.sum(), centres)
    assert float(value.detach()) == pytest.approx(0.02) and torch.isfinite(grad).all()


def _random_poses(hand, count: int, seed: int = 0):
    spec = hand.spec
    generator = np.random.default_rng(seed)
    theta = spec.couple(spec.lower + generator.random((count, spec.dof)) * (spec.upper - spec.lower))
    return hand.kinematics(dtype=torch.float64).link_poses_tensor(torch.tensor(theta))


def test_equals_the_sum_over_every_pair(hand):
    # every registered hand (conftest), random joints across the limits
    from nicag.data.hand_frames import hand_frames

    spheres = hand_spheres(hand, hand_frames(hand))
    body = HandBody(spheres, torch.float64)
    poses = _random_poses(hand, 200)
    centres = body.sphere_centres(poses).requires_grad_(True)
    brute = terms.self_overlap(centres[:, body.finger_spheres], body.pair, body.pair_reach)
    culled = body.self_overlap(poses, centres)
    assert (brute > 0).sum() >= 10  # the random joints do make fingers overlap
    assert torch.allclose(culled, brute, rtol=0, atol=1e-12)
    (g_brute,) = torch.autograd.grad(brute.sum(), centres)
    (g_culled,) = torch.autograd.grad(culled.sum(), centres)
    assert torch.allclose(g_culled, g_brute, rtol=0, atol=1e-9)


def test_clusters_hold_their_spheres_and_split_long_links():
    # 20 spheres in a row on one link: three clusters of at most CLUSTER_SIZE, each
    # bounding sphere holding its own spheres
    row = [[0.005 * k, 0, 0] for k in range(20)]
    body = HandBody(_spheres([0] * 20 + [1], row + [[0, 0, 0]], [0.004] * 21, [0] * 20 + [1]), torch.float64)
    assert len(body.bound_link) == 3 + 1 and CLUSTER_SIZE == 8
    assert len(body.cluster_first) == 3  # each cluster of link 0 against link 1's single one
    assert int(body.pair_offset[-1]) == 20  # every cross-finger sphere pair once
