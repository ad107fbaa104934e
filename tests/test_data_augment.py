"""Augmentation: jitter and dropout keep the cloud's shape; a rotation turns the cloud and
the grasp together, so the posed hand turns with the object."""

from __future__ import annotations

import pytest
import torch

from test_data_helpers import fake_experience
from nicag.data.augment import (Augmentation, jitter, point_dropout, random_rotate, random_rotations, rotate_grasps,
                                rotate_points)


def test_rotated_grasp_poses_the_hand_as_the_rotated_original(hand):
    e = fake_experience(hand, m=16)
    kin = hand.kinematics(dtype=torch.float64)
    rotations = random_rotations(16, torch.Generator().manual_seed(1))
    with torch.no_grad():
        before = kin.surface_points(e.grasps)
        after = kin.surface_points(rotate_grasps(e.grasps, rotations))
    expected = rotate_points(before, rotations)
    assert (after - expected).abs().max() < 1e-6


def test_random_rotate_turns_each_cloud_with_its_grasps(dlr):
    samples = fake_experience(dlr, m=12).samples("train", dtype=torch.float64)
    kin = dlr.kinematics(dtype=torch.float64)
    for per_sample in (False, True):
        rotated, rotations = random_rotate(samples, torch.Generator().manual_seed(2), per_sample=per_sample)
        cloud_of = rotated.object_index
        assert torch.allclose(rotated.points[cloud_of], rotate_points(samples.points[samples.object_index], rotations[cloud_of]))
        with torch.no_grad():
            hand_before = kin.surface_points(samples.grasps)
            hand_after = kin.surface_points(rotated.grasps)
        assert (hand_after - rotate_points(hand_before, rotations[cloud_of])).abs().max() < 1e-6
        # the hand keeps its place relative to the cloud: distances between them are unchanged
        d_before = torch.cdist(hand_before, samples.points[samples.object_index])
        d_after = torch.cdist(hand_after, rotated.points[cloud_of])
        assert (d_before - d_after).abs().max() < 1e-9


def test_jitter_is_clipped_gaussian_noise():
    points = torch.zeros(4, 500, 3)
    noisy = jitter(points, sigma=0.01, clip=0.015, generator=torch.Generator().manual_seed(0))
    assert noisy.shape == points.shape and noisy.abs().max() <= 0.015 + 1e-7
    assert 0.007 < noisy.std() < 0.011
    assert torch.equal(jitter(points, sigma=0.0), points)


def test_dropout_keeps_the_shape_and_copies_kept_points():
    points = torch.randn(3, 256, 3, generator=torch.Generator().manual_seed(0))
    out = point_dropout(points, max_ratio=0.9, generator=torch.Generator().manual_seed(1))
    assert out.shape == points.shape
    for original, dropped in zip(points, out):
        matches = (dropped[:, None] == original[None]).all(-1)
        assert matches.any(1).all()  # every point is one of the cloud's own points
        kept = (dropped == original).all(-1)  # those left in place
        copies = matches[~kept].nonzero()[:, 1]
        assert kept[copies].all()  # replacements copy kept points
    single = torch.randn(1, 2, 3)
    assert point_dropout(single, 0.99).shape == single.shape


def test_augmentation_recipe_on_a_sample_set(dlr):
    samples = fake_experience(dlr, m=10).samples("train")
    out = Augmentation(rotate=True)(samples, torch.Generator().manual_seed(0))
    assert out.points.shape == samples.points.shape and len(out) == len(samples)
    assert not torch.equal(out.grasps.t, samples.grasps.t)
    same = Augmentation(sigma=0.0, max_dropout=0.0)(samples)
    assert torch.equal(same.points, samples.points) and torch.equal(same.grasps.t, samples.grasps.t)
    with pytest.raises(Exception):
        point_dropout(samples.points, max_ratio=1.0)


def test_rotation_about_the_vertical_keeps_heights(dlr):
    samples = fake_experience(dlr, m=10).samples("train", dtype=torch.float64)
    upright = Augmentation(sigma=0.0, max_dropout=0.0, rotate=True, rotation_axis=(0.0, 0.0, 1.0))
    out = upright(samples, torch.Generator().manual_seed(3))
    kin = dlr.kinematics(dtype=torch.float64)
    with torch.no_grad():
        before, after = kin.surface_points(samples.grasps), kin.surface_points(out.grasps)
    # every point of the cloud and of the hand keeps its height and its distance from the axis
    assert torch.allclose(out.points[..., 2], samples.points[..., 2])
    assert torch.allclose(out.points[..., :2].norm(dim=-1), samples.points[..., :2].norm(dim=-1))
    assert torch.allclose(after[..., 2], before[..., 2], atol=1e-9)
    assert not torch.allclose(after, before)
    with pytest.raises(Exception, match="non-zero 3-vector"):
        Augmentation(rotate=True, rotation_axis=(0.0, 0.0, 0.0))(samples)
