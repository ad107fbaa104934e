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
