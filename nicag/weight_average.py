"""An exponential moving average of a model's weights, for validation and the final model.

The average of the weights over the last few hundred steps carries less of the noise of
the last minibatches than the last step's weights do. docs/model.md has what it did on
the quick stream.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch

from nicag.errors import InputError


class WeightAverage:
    """`average = decay * average + (1 - decay) * weights` after every optimizer step.

    The decay is warmed up as min(decay, (1 + n) / (10 + n)) after n updates, so the
    first steps' random weights are forgotten quickly. Integer tensors are copied.
    """

    def __init__(self, model: torch.nn.Module, decay: float):
        if not isinstance(decay, (int, float)) or isinstance(decay, bool) or not 0.0 <= decay < 1.0:
            raise InputError(f"weight average decay must be a number in [0, 1), got {decay!r}")
        self.decay = float(decay)
        self.updates = 0
        self.state = {name: value.detach().clone() for name, value in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        decay = min(self.decay, (1 + self.updates) / (10 + self.updates))
        for name, value in model.state_dict().items():
            average = self.state[name]
            if average.dtype.is_floating_point:
                average.lerp_(value.detach(), 1.0 - decay)
            else:
                average.copy_(value)
        self.updates += 1

    @contextmanager
    def applied(self, model: torch.nn.Module):
        """The model holds the averaged weights inside the block, its own ones after."""
        own = {name: value.detach().clone() for name, value in model.state_dict().items()}
        model.load_state_dict(self.state)
        try:
            yield model
        finally:
            model.load_state_dict(own)

    def state_dict(self) -> dict:
        return {"decay": self.decay, "updates": self.updates, "state": self.state}

    def load_state_dict(self, saved: dict) -> None:
        self.decay, self.updates = float(saved["decay"]), int(saved["updates"])
        self.state = {name: value.clone() for name, value in saved["state"].items()}
