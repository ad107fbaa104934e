"""Experiences: 6:2:2 splits, disjoint and stable under the seed; SampleSets for training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from test_data_helpers import fake_experience
from nicag.data.experience import GraspExperience, object_seed, split_code, split_labels
from nicag.errors import InputError
from nicag.data.samples import SampleSet


@pytest.mark.parametrize("n", [0, 1, 5, 10, 37, 200, 3600])
def test_splits_are_6_2_2_and_cover_every_grasp(n):
    labels = split_labels(n, seed=3)
    assert labels.shape == (n,) and labels.dtype == np.int8
    counts = np.bincount(labels, minlength=3)
    assert counts.sum() == n
    assert counts[0] == round(0.6 * n) and counts[1] == round(0.2 * n)
    if n >= 5:
        assert (counts > 0).all()


def test_splits_are_stable_under_the_seed_and_change_with_it():
    a, b, c = split_labels(500, 7), split_labels(500, 7), split_labels(500, 8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_object_seed_is_stable_and_distinct():
    assert object_seed("household/mug_00", 0) == object_seed("household/mug_00", 0)
    assert object_seed("household/mug_00", 0) == 955197964  # the same on every machine and Python
    assert object_seed("household/mug_00", 1) != object_seed("household/mug_00", 0)
    assert object_seed("household/mug_01", 0) != object_seed("household/mug_00", 0)


def test_split_indices_are_disjoint_and_samples_are_sample_sets(dlr):
    e = fake_experience(dlr, m=50)
    parts = [set(e.indices(s).tolist()) for s in ("train", "val", "test")]
    assert not (parts[0] & parts[1]) and not (parts[0] & parts[2]) and not (parts[1] & parts[2])
    assert set().union(*parts) == set(range(50))
    train = e.samples("train")
    assert isinstance(train, SampleSet) and len(train) == len(parts[0])
    assert train.points.shape == (1, len(e.points), 3) and train.points.dtype == torch.float32
    assert torch.equal(train.grasps.t, e.grasps.t[torch.as_tensor(e.indices("train"))].float())
    assert e.samples("test", dtype=torch.float64).grasps.t.dtype == torch.float64


def test_bad_inputs_are_refused(dlr):
    e = fake_experience(dlr, m=10)
    with pytest.raises(InputError, match="unknown split"):
        e.samples("validation")
    with pytest.raises(InputError, match="one label per grasp"):
        GraspExperience("x", e.points, e.grasps, e.split[:3])
    with pytest.raises(InputError, match="metric 'bad'"):
        GraspExperience("x", e.points, e.grasps, e.split, metrics={"bad": np.zeros(3)})
    with pytest.raises(InputError):
        split_code("all")


def test_the_stored_mesh_becomes_the_object(dlr):
    e = fake_experience(dlr)
    obj = e.object()
    assert obj.name == e.name and obj.density == 500.0
    assert np.array_equal(obj.mesh.vertices, e.mesh_vertices)


def test_with_points_thins_the_cloud_to_a_fixed_subset(dlr):
    experience = fake_experience(dlr, m=10, n_points=64)
    thin = experience.with_points(16)
    assert thin.points.shape == (16, 3) and thin.name == experience.name and len(thin) == len(experience)
    rows = {tuple(p) for p in experience.points.tolist()}
    assert all(tuple(p) in rows for p in thin.points.tolist())  # a subset, not new points
    assert np.array_equal(thin.points, experience.with_points(16).points)  # fixed by the experience's seed
    assert experience.with_points(64) is experience and experience.with_points(100) is experience
    with pytest.raises(InputError, match="positive number of points"):
        experience.with_points(0)
