"""Experience replay with reservoir sampling (ER) and with rainbow memory (ER-RM)."""

from __future__ import annotations

from dataclasses import dataclass

from nicag.cl.memory import rainbow_select, reservoir_update
from nicag.cl.replay import ReplayStrategy, check_augmentation


@dataclass(frozen=True)
class ERParams:
    lambda_replay: float = 0.5  # Table 1
    augment: bool = False  # ER replays its samples as stored


class ER(ReplayStrategy):
    """Reservoir buffer, random retrieval, replayed with weight lambda_replay."""

    Params = ERParams

    def update_memory(self):
        reservoir_update(self.memory, self.view.train(), self.view.name, self.experience_index, self.generator)


@dataclass(frozen=True)
class ERRMParams:
    lambda_replay: float = 0.5  # Table 1
    augment: bool = True  # rainbow memory trains on augmented memory samples
    perturbations: int = 6  # T, the perturbed copies each uncertainty is measured over
    # the replayed copies' turns: "so3" (about all axes, the paper's), "vertical", "upright"
    replay_augmentation: str = "so3"

    def __post_init__(self):
        check_augmentation("replay_augmentation", self.replay_augmentation)


class ERRM(ReplayStrategy):
    """Rainbow memory: the buffer spans each object's uncertainty range; retrieved
    samples augmented and replayed."""

    Params = ERRMParams

    def update_memory(self):
        pool = self.current_pool()
        uncertainty = self.pool_uncertainty(pool)
        keep = rainbow_select(uncertainty, pool.samples.object_index, self.memory.capacity, self.generator)
        self.memory.keep(pool, keep, score=uncertainty[keep])
