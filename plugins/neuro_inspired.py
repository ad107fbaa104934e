"""The paper's neuro-inspired algorithm and its variants.

All four keep the weakly learned half of the buffer, the samples of lowest learnability
(Eq. 2) over buffer and current experience, scored by the model just trained, and replay
it (Eq. 3). They differ in the other half:

- NI-WL: none; the whole buffer is weakly learned and replayed;
- NI-WL-RD: a random draw from the rest (the paper's "randomly selective ER"), replayed;
- NI-WL-RM: rainbow memory over the rest, replayed;
- NI-WL-RM-KD: diverse strongly learned samples, the rest in descending learnability taken
  at an even interval, distilled against the previous model (Eq. 4-6) instead of replayed.
The minibatch loss is Eq. 7: L(B) + lambda_replay L(B_wl) + L_kd(B_sl).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nicag.cl.memory import (STRONG, WEAK, diverse_strongly_learned, learnability_scores, rainbow_select,
                             uncertainty_scores, weakly_learned)
from nicag.cl.replay import DISTILL, REPLAY, ReplayStrategy, Retrieval
from nicag.errors import InputError


@dataclass(frozen=True)
class NIParams:
    lambda_replay: float = 0.5  # Table 1
    augment: bool = True  # retrieved samples are jittered, thinned and turned (the paper)
    perturbations: int = 6  # T of rainbow memory (NI-WL-RM only)


@dataclass(frozen=True)
class NIKDParams:
    lambda_replay: float = 0.5  # Table 1
    lambda_kl: float = 0.1  # Table 1
    lambda_theta: float = 0.5  # Table 1
    lambda_v: float = 30.0  # Table 1
    # "nicag": Table 1's weights carried over to nicag's loss scale; "paper": literal (nicag.cl.distill)
    loss_scale: str = "nicag"
    augment: bool = True

    def __post_init__(self):
        from nicag.cl.distill import SCALES

        if self.loss_scale not in SCALES:
            raise InputError(f"loss_scale must be one of {', '.join(SCALES)}, got {self.loss_scale!r}")
        for name in ("lambda_replay", "lambda_kl", "lambda_theta", "lambda_v"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise InputError(f"{name} must be a non-negative number, got {value!r}")


class _WeaklyLearned(ReplayStrategy):
    """The weakly learned half and one rule for the other half (`pick_strong`)."""

    Params = NIParams

    def retrieval(self):
        return [Retrieval(WEAK, 0.5, REPLAY), Retrieval(STRONG, 0.5, self.strong_use)]

    strong_use = REPLAY

    def update_memory(self):
        pool = self.current_pool()
        learnability = learnability_scores(self.model, self.kinematics, pool.samples, self.config.weights)
        weak_count, strong_count = self.halves(min(self.memory.capacity, len(pool)))
        weak = weakly_learned(learnability, weak_count)
        rest = torch.nonzero(~torch.isin(torch.arange(len(pool)), weak)).flatten()
        strong = self.pick_strong(pool, learnability, rest, strong_count) if strong_count else rest[:0]
        index = torch.cat([weak, strong])
        parts = torch.cat([torch.full((len(weak),), WEAK), torch.full((len(strong),), STRONG)])
        self.memory.keep(pool, index, part=parts, score=learnability[index])

    def halves(self, kept: int) -> tuple[int, int]:
        """How many of the `kept` grasps are weakly and strongly learned."""
        return kept - kept // 2, kept // 2

    def pick_strong(self, pool, learnability, rest, k):
        raise NotImplementedError


class NIWL(_WeaklyLearned):
    """Weakly learned replay only: the whole buffer is the lowest-learnability samples."""

    def retrieval(self):
        return [Retrieval(WEAK, 1.0, REPLAY)]

    def halves(self, kept: int) -> tuple[int, int]:
        return kept, 0


class NIWLRD(_WeaklyLearned):
    """Weakly learned half plus a random half of the rest, both replayed."""

    def pick_strong(self, pool, learnability, rest, k):
        return rest[torch.randperm(len(rest), generator=self.generator)[:k]]


class NIWLRM(_WeaklyLearned):
    """Weakly learned half plus a rainbow-memory half of the rest, both replayed."""

    def pick_strong(self, pool, learnability, rest, k):
        uncertainty = uncertainty_scores(self.model, self.kinematics, pool.samples, self.config.weights,
                                         self.generator, self.params.perturbations)
        return rainbow_select(uncertainty, pool.samples.object_index, k, self.generator, candidates=rest)


class NIWLRMKD(_WeaklyLearned):
    """The full algorithm: weakly learned replay plus distillation on diverse strongly
    learned samples (Eq. 7)."""

    Params = NIKDParams
    strong_use = DISTILL

    def pick_strong(self, pool, learnability, rest, k):
        return diverse_strongly_learned(learnability, rest, k)
