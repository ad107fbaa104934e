"""Glue shared by every strategy with a memory buffer: retrieval, augmentation of what is
retrieved, and the replay and distillation terms of each minibatch (the paper's Eq. 3-7).

Per minibatch B of the current experience, a replay strategy retrieves |B| grasps from its
buffer at random, split over the buffer's parts as `retrieval()` says (|B| / 2 weakly and
|B| / 2 strongly learned for the two-part memories; |B| from a one-part memory), so every
replay method sees the same number of replayed grasps per step. Each retrieved set is
augmented (jitter, point dropout, a random rotation of cloud and grasp together) when the
strategy's `augment` is set, then either replayed (its grasp loss, times lambda_replay) or
distilled against the previous model (nicag.cl.distill). The buffer is updated once, after
each experience, by the strategy's `update_memory`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nicag.cl.distill import distillation_loss, distillation_weights, frozen_copy
from nicag.cl.memory import MemoryBuffer
from nicag.cl.template import Strategy
from nicag.data.augment import Augmentation

REPLAY, DISTILL = "replay", "distill"
# the paper's augmentation of retrieved samples: jitter, dropout and rotation about all axes
RETRIEVAL_AUGMENTATION = Augmentation(rotate=True)


@dataclass(frozen=True)
class Retrieval:
    """One share of a minibatch's retrieval: `share` of |B| from buffer part `part`
    (None: any), used as REPLAY or DISTILL."""

    part: int | None
    share: float
    use: str = REPLAY


class ReplayStrategy(Strategy):
    """A strategy with a buffer of `memory_size` grasps. Subclasses give `retrieval()` and
    `update_memory()`; Params must have lambda_replay and augment."""

    uses_memory = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.memory = MemoryBuffer(self.memory_size)
        self.previous = None  # the frozen model of the experience before, for distillation

    def retrieval(self) -> list[Retrieval]:
        return [Retrieval(None, 1.0, REPLAY)]

    def update_memory(self) -> None:
        raise NotImplementedError

    def uses_distillation(self) -> bool:
        return any(r.use == DISTILL for r in self.retrieval())

    # ---- callbacks ----------------------------------------------------------------------------
    def before_experience(self):
        if self.uses_distillation():
            self.previous = frozen_copy(self.model) if self.experience_index > 0 else None

    def after_experience(self):
        self.model.eval()
        self.update_memory()

    def extra_losses(self, batch) -> dict[str, torch.Tensor]:
        if len(self.memory) == 0:
            return {}
        out = {}
        for r in self.retrieval():
            count = max(1, int(round(r.share * len(batch))))
            samples = self.memory.retrieve(count, self.generator, r.part)
            if samples is None or (r.use == DISTILL and self.previous is None):
                continue
            if self.params.augment:
                samples = RETRIEVAL_AUGMENTATION(samples, self.generator)
            if r.use == REPLAY:
                key = "replay" if r.part is None else f"replay_{'weak' if r.part == 0 else 'strong'}"
                out[key] = out.get(key, 0) + self.params.lambda_replay * self.batch_loss(samples).mean()
            else:
                out.update(distillation_loss(self.model, self.previous, self.kinematics, samples, self.kd_weights()))
        return out

    def kd_weights(self):
        p = self.params
        return distillation_weights(p.lambda_kl, p.lambda_v, p.lambda_theta, p.loss_scale, self.config.weights,
                                    self.model.hand.spec.dof)

    # ---- helpers for update_memory ---------------------------------------------------------------
    def current_pool(self):
        """The buffer's grasps and the current experience's training grasps, as one Pool."""
        return self.memory.pool_with(self.view.train(), self.view.name, self.experience_index)

    def strategy_state(self) -> dict:
        return {"memory": self.memory.state_dict()}

    def load_strategy_state(self, state: dict) -> None:
        self.memory.load_state_dict(state["memory"])
