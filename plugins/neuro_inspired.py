"""The paper's neuro-inspired algorithm and its variants.

All four keep the weakly learned half of the buffer, the samples of lowest learnability
(Eq. 2) over buffer and current experience, scored by the model just trained, and replay
it (Eq. 3). Learnability exp(-L) is ranked on the loss L itself (it underflows to 0 for
large losses; nicag.cl.memory). They differ in the other half:

- NI-WL: none; the whole buffer is weakly learned and replayed;
- NI-WL-RD: a random half (the paper's "randomly selective ER"), replayed: by default a
  reservoir over the stream, as ER's buffer is (`random_half`);
- NI-WL-RM: rainbow memory over the rest, replayed;
- NI-WL-RM-KD: diverse strongly learned samples, the rest in descending learnability taken
  at an even interval, distilled against the previous model (Eq. 4-6) where that model
  explains them better than the current one, replayed otherwise (`distill_gate`).
The minibatch loss is Eq. 7: L(B) + lambda_replay L(B_wl) + L_kd(B_sl).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nicag.cl.memory import STRONG, WEAK, diverse_strongly_learned, rainbow_select, reservoir_slots, weakly_learned
from nicag.cl.replay import DISTILL, DISTILL_GATES, REPLAY, ReplayStrategy, Retrieval, check_augmentation
from nicag.errors import InputError

RANDOM_HALVES = ("reservoir", "uniform_each_update")


def _check_choice(name: str, value, choices) -> None:
    if value not in choices:
        raise InputError(f"{name} must be one of {', '.join(choices)}, got {value!r}")


@dataclass(frozen=True)
class NIParams:
    lambda_replay: float = 0.5  # Table 1
    augment: bool = True  # retrieved samples are jittered, thinned and turned (the paper)
    perturbations: int = 6  # T of rainbow memory (NI-WL-RM only)
    # the replayed copies' turns: "so3" (about all axes, the paper's), "vertical", "upright"
    replay_augmentation: str = "so3"

    def __post_init__(self):
        check_augmentation("replay_augmentation", self.replay_augmentation)


@dataclass(frozen=True)
class NIRDParams(NIParams):
    # "reservoir": the random half is a reservoir over the stream (ER's algorithm R);
    # "uniform_each_update": drawn afresh from the pool at each update (later objects dominate)
    random_half: str = "reservoir"

    def __post_init__(self):
        super().__post_init__()
        _check_choice("random_half", self.random_half, RANDOM_HALVES)


@dataclass(frozen=True)
class NIKDParams:
    lambda_replay: float = 0.5  # Table 1
    lambda_kl: float = 0.1  # Table 1
    lambda_theta: float = 0.5  # Table 1
    lambda_v: float = 30.0  # Table 1
    # "paper": Table 1's weights as printed, in the paper's units, which nicag's loss is in;
    # "si": the same numbers on metres squared (nicag.cl.distill)
    loss_scale: str = "paper"
    augment: bool = True
    # "teacher_better": a retrieved strong sample is distilled only where the previous model's
    # grasp loss on it is below the current model's, replayed otherwise; "none": all distilled
    distill_gate: str = "teacher_better"
    # the copies distilled: "upright" (not turned), "vertical" (turned about the object's
    # vertical, which the model is equivariant to), "so3" (about all axes, as the replayed ones)
    distill_augmentation: str = "vertical"
    # the replayed copies' turns (the weakly learned half, and strong rows the gate replays)
    replay_augmentation: str = "so3"

    def __post_init__(self):
        from nicag.cl.distill import SCALES

        _check_choice("loss_scale", self.loss_scale, SCALES)
        _check_choice("distill_gate", self.distill_gate, DISTILL_GATES)
        check_augmentation("distill_augmentation", self.distill_augmentation)
        check_augmentation("replay_augmentation", self.replay_augmentation)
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
        loss = self.pool_losses(pool)
        weak, strong = self.choose(pool, loss, min(self.memory.capacity, len(pool)))
        index = torch.cat([weak, strong])
        parts = torch.cat([torch.full((len(weak),), WEAK), torch.full((len(strong),), STRONG)])
        self.memory.keep(pool, index, part=parts, score=loss[index])

    def choose(self, pool, loss, kept: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Pool indices of the weakly learned half, then of the other half."""
        weak_count, strong_count = self.halves(kept)
        weak = weakly_learned(loss, weak_count)
        rest = torch.nonzero(~torch.isin(torch.arange(len(pool)), weak)).flatten()
        strong = self.pick_strong(pool, loss, rest, strong_count) if strong_count else rest[:0]
        return weak, strong

    def halves(self, kept: int) -> tuple[int, int]:
        """How many of the `kept` grasps are weakly and strongly learned."""
        return kept - kept // 2, kept // 2

    def pick_strong(self, pool, loss, rest, k):
        """k pool indices of `rest` (the pool less the weakly learned half) for the other half."""
        raise NotImplementedError


class NIWL(_WeaklyLearned):
    """Weakly learned replay only: the whole buffer is the lowest-learnability samples."""

    def retrieval(self):
        return [Retrieval(WEAK, 1.0, REPLAY)]

    def halves(self, kept: int) -> tuple[int, int]:
        return kept, 0


class NIWLRD(_WeaklyLearned):
    """Weakly learned half plus a random half, both replayed. The random half is by default
    a reservoir over the stream: every grasp the stream has shown is in it with probability
    (|M| / 2) / seen, whatever experience it came from. It is drawn first, the weakly learned
    half then from the rest of the pool, so the halves never overlap and together hold the
    pool's lowest-learnability grasps. random_half="uniform_each_update": a uniform draw
    from the pool left after the weakly learned half, at each update."""

    Params = NIRDParams

    def choose(self, pool, loss, kept):
        if self.params.random_half == "uniform_each_update":
            return super().choose(pool, loss, kept)
        held = self.memory.part_index(STRONG).tolist()  # pool position = buffer position
        strong, self.memory.seen = reservoir_slots(held, range(len(self.memory), len(pool)),
                                                   self.memory.capacity // 2, self.memory.seen, self.generator)
        strong = torch.tensor(strong, dtype=torch.long)
        rest = torch.nonzero(~torch.isin(torch.arange(len(pool)), strong)).flatten()
        weak = rest[weakly_learned(loss[rest], kept - len(strong))]
        return weak, strong

    def pick_strong(self, pool, loss, rest, k):
        return rest[torch.randperm(len(rest), generator=self.generator)[:k]]


class NIWLRM(_WeaklyLearned):
    """Weakly learned half plus a rainbow-memory half of the rest, both replayed."""

    def pick_strong(self, pool, loss, rest, k):
        uncertainty = self.pool_uncertainty(pool)
        return rainbow_select(uncertainty, pool.samples.object_index, k, self.generator, candidates=rest)


class NIWLRMKD(_WeaklyLearned):
    """The full algorithm: weakly learned replay plus distillation on diverse strongly
    learned samples (Eq. 7)."""

    Params = NIKDParams
    strong_use = DISTILL

    def pick_strong(self, pool, loss, rest, k):
        return diverse_strongly_learned(loss, rest, k)
