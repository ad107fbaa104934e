"""Experiences made without simulation, for tests of the data layer's bookkeeping."""

from __future__ import annotations

import numpy as np
import torch

from nicag.data.experience import GraspExperience, object_seed, split_labels
from nicag.grasp import Grasp
from nicag.rotations import random_quaternions


def fake_experience(hand, name: str = "test/cube", m: int = 20, n_points: int = 64, seed: int = 0) -> GraspExperience:
    """A cube's experience with random grasps that respect the hand's limits and couplings."""
    import trimesh

    rng = np.random.default_rng(seed)
    spec = hand.spec
    theta = spec.couple(rng.uniform(spec.lower, spec.upper, size=(m, spec.dof)))
    q = random_quaternions(m, torch.Generator().manual_seed(seed), dtype=torch.float64)
    grasps = Grasp(torch.tensor(rng.normal(size=(m, 3)) * 0.1), q, torch.tensor(theta))
    mesh = trimesh.creation.box((0.05, 0.06, 0.07))
    s = object_seed(name, seed)
    return GraspExperience(
        name=name, points=rng.normal(size=(n_points, 3)).astype(np.float32) * 0.03, grasps=grasps,
        split=split_labels(m, s), metrics={"penetration_depth": rng.uniform(0, 0.004, m), "contacts": rng.integers(0, 9, m)},
        seed=s, mesh_vertices=np.asarray(mesh.vertices), mesh_faces=np.asarray(mesh.faces), density=500.0,
    )
