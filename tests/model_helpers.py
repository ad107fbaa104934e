"""Small real fixtures for the grasp model's tests: a tiny config, random grasps, a cloud."""

from __future__ import annotations

import numpy as np
import torch
import trimesh

import nicag
from nicag.model import make_model_config
from nicag.rotations import random_quaternions

TINY = make_model_config(point_features=32, point_hidden=(16,), hidden=32, blocks=1, latent=4)


def random_grasps(hand, n, seed=0, dtype=torch.float32):
    rng = np.random.default_rng(seed)
    theta = hand.spec.couple(rng.uniform(hand.spec.lower, hand.spec.upper, (n, hand.spec.dof)))
    q = random_quaternions(n, torch.Generator().manual_seed(seed), dtype=torch.float64)
    t = torch.tensor(rng.normal(scale=0.08, size=(n, 3)))
    return nicag.Grasp(t, q, torch.tensor(theta)).to(dtype=dtype)


def cloud(n=256, seed=0):
    points, _ = trimesh.sample.sample_surface(trimesh.creation.cylinder(radius=0.04, height=0.15), n, seed=seed)
    return torch.tensor(points, dtype=torch.float32)


def mean_grasp_model(hand, samples, config=TINY):
    """A GraspCVAE whose decoder gives the samples' mean grasp whatever its input."""
    from nicag.losses import mean_grasps
    from nicag.model import GraspCVAE

    model = GraspCVAE(hand, config)
    with torch.no_grad():
        _, frames = model._condition(samples.points, None)
        vector = model.grasp_vector(mean_grasps(samples), frames)[0]
        joints = ((vector[9:] + 1) / 2).clamp(1e-4, 1 - 1e-4)
        last = model.decoder[-1]
        last.weight.zero_()
        last.bias.copy_(torch.cat([vector[:9], torch.log(joints / (1 - joints))]))
    return model
