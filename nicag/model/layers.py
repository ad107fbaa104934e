"""Building blocks: a PointNet encoder and residual MLP blocks."""

from __future__ import annotations

import torch
from torch import nn


class PointNetEncoder(nn.Module):
    """Per-point MLP then a max pool: a permutation-invariant global feature of a cloud."""

    def __init__(self, hidden: tuple[int, ...], features: int):
        super().__init__()
        widths = (3, *hidden, features)
        layers: list[nn.Module] = []
        for k, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
            layers.append(nn.Linear(a, b))
            if k < len(widths) - 2:
                layers += [nn.LayerNorm(b), nn.ReLU()]
        self.point_mlp = nn.Sequential(*layers)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) -> (B, features)."""
        per_point = self.point_mlp(points)
        if per_point.requires_grad:  # the backward needs the index of each maximum
            return per_point.max(dim=-2).values
        # the same values about ten times faster on a CPU, where indices are not needed
        # (evaluation, scoring, the frozen model of distillation)
        return per_point.amax(dim=-2)


class ResidualBlock(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, width), nn.ReLU(), nn.Linear(width, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.net(x)


def residual_mlp(inputs: int, width: int, blocks: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(inputs, width), nn.ReLU(), *[ResidualBlock(width) for _ in range(blocks)],
        nn.LayerNorm(width), nn.Linear(width, outputs),
    )
