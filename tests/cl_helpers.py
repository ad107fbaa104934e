"""A tiny real stream and model for the continual-learning tests: fake experiences of
random grasps (no simulation), the tiny CVAE, a few epochs."""

from __future__ import annotations

import dataclasses

import torch

from model_helpers import TINY
from nicag.data import GraspStream
from nicag.model import GraspCVAE
from nicag.train import TrainConfig
from test_data_helpers import fake_experience

SMALL_TRAIN = TrainConfig(epochs=2, batch_size=8)
TINY_CLOUD = dataclasses.replace(TINY, num_points=64)


def tiny_experiences(hand, count: int = 3, m: int = 20):
    return [fake_experience(hand, f"test/o{k}", m=m, seed=k) for k in range(count)]


def tiny_stream(hand, count: int = 3, m: int = 20) -> GraspStream:
    return GraspStream(tiny_experiences(hand, count, m))


def tiny_model(hand, seed: int = 0) -> GraspCVAE:
    torch.manual_seed(seed)
    return GraspCVAE(hand, TINY_CLOUD)


# A pool of 12 grasps built by hand: object a (items 0-5, from experience 0) and object b
# (items 6-11, experience 1), each grasp tagged by its pool index in its first joint, with
# known losses (five of them large enough that exp(-L) is 0 in float64) and uncertainties.
HAND_LOSS = torch.tensor([5, 750, 2, 760, 7, 800, 3, 900, 1, 4, 1000, 6], dtype=torch.float64)
HAND_UNCERTAINTY = torch.tensor([0.9, 0.1, 0.5, 0.3, 0.7, 0.2, 0.8, 0.6, 0.4, 0.05, 0.35, 0.15], dtype=torch.float64)


def tagged_samples(count: int, objects: int = 1, first_tag: int = 0, dof: int = 20, seed: int = 0):
    """`count` grasps over `objects` clouds (in equal runs), grasp k tagged first_tag + k in
    its first joint (a rotation leaves joints as they are), random wrists."""
    from nicag.data.samples import SampleSet
    from nicag.grasp import Grasp

    generator = torch.Generator().manual_seed(seed)
    grasps = Grasp.identity(torch.zeros(count, dof))
    grasps = Grasp(torch.rand(count, 3, generator=generator) * 0.2 - 0.1, grasps.q, grasps.theta.clone())
    grasps.theta[:, 0] = torch.arange(first_tag, first_tag + count, dtype=torch.float32)
    index = torch.arange(count) * objects // count
    return SampleSet(torch.rand(objects, 64, 3, generator=generator) * 0.06 - 0.03, index, grasps)


def tags(samples) -> list[int]:
    return samples.grasps.theta[:, 0].round().long().tolist()


def hand_pool():
    from nicag.cl.memory import Pool

    samples = tagged_samples(12, objects=2)
    return Pool(samples, torch.tensor([0] * 6 + [1] * 6), ["test/a", "test/b"])


def with_known_scores(cls):
    """`cls` scoring every pool by the tags of its grasps: HAND_LOSS and HAND_UNCERTAINTY
    instead of a model's, over `hand_pool()` (the selection rules alone)."""

    class Known(cls):
        known_loss, known_uncertainty = HAND_LOSS, HAND_UNCERTAINTY

        def current_pool(self):
            return hand_pool()

        def pool_losses(self, pool):
            return self.known_loss[pool.samples.grasps.theta[:, 0].round().long()]

        def pool_uncertainty(self, pool):
            return self.known_uncertainty[pool.samples.grasps.theta[:, 0].round().long()]

    return Known
