"""Glue shared by every strategy with a memory buffer: retrieval, augmentation of what is
retrieved, and the replay and distillation terms of each minibatch (the paper's Eq. 3-7).

Per minibatch B of the current experience, a replay strategy retrieves |B| grasps from its
buffer at random, split over the buffer's parts as `retrieval()` says (|B| / 2 weakly and
|B| / 2 strongly learned for the two-part memories; |B| from a one-part memory), so every
replay method sees the same number of replayed grasps per step. Each retrieved set is
augmented (jitter, point dropout, a random rotation of cloud and grasp together) when the
strategy's `augment` is set, then either replayed (lambda_replay times the mean grasp loss
over every replayed grasp of the step) or distilled against the previous model (nicag.cl.distill). The buffer is updated once, after
each experience, by the strategy's `update_memory`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nicag.cl.distill import distillation_weights, frozen_copy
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

    def minibatch_losses(self, batch) -> dict[str, torch.Tensor]:
        """Eq. 7 for one minibatch: the current batch and every retrieved grasp in one model
        call (each cloud encoded once); distilled grasps decode their posterior mean there
        beside the sampled codes of the rest, and the previous model sees only those."""
        from nicag.data.samples import SampleSet

        retrieved, union = self.retrieve_parts(len(batch))
        if self.previous is not None and any(use == DISTILL for use, _ in retrieved):
            return self._replay_and_distill(batch, retrieved, union)
        replayed = [union.subset(rows) for use, rows in retrieved if use == REPLAY]
        together = SampleSet.concat([batch, *replayed]) if replayed else batch
        loss = self.batch_loss(together)
        out = {"current": loss[:len(batch)].mean()}
        if replayed:  # one mean over every replayed grasp: two replayed halves weigh as one ER batch
            out["replay"] = self.params.lambda_replay * loss[len(batch):].mean()
        return out

    def _replay_and_distill(self, batch, retrieved, union) -> dict[str, torch.Tensor]:
        """Eq. 7 with distillation: one call of the current model over the batch and every
        retrieved grasp, one of the previous model over the distilled ones, one kinematics
        pass over every predicted hand and one over every reference hand."""
        from nicag.cl.distill import distillation_terms, previous_outputs
        from nicag.data.samples import SampleSet
        from nicag.grasp import Grasp
        from nicag.losses import grasp_loss

        together = SampleSet.concat([batch, union])
        n = len(batch)
        replay_rows = [rows + n for use, rows in retrieved if use == REPLAY]
        distill_rows = torch.cat([rows + n for use, rows in retrieved if use == DISTILL])
        sampled = torch.ones(len(together), dtype=torch.bool)
        sampled[distill_rows] = False
        scored = torch.nonzero(sampled).flatten()  # the batch's rows, then the replayed ones
        out = self.model(together.points, together.grasps, object_index=together.object_index, sample=sampled)
        old = previous_outputs(self.previous, together.subset(distill_rows))
        kinematics = self.kinematics
        dtype = kinematics.dtype
        posed = kinematics.surface_points(out.grasp.to(dtype=dtype))
        with torch.no_grad():
            reference = kinematics.surface_points(Grasp.cat([together.grasps[scored], old.grasp]).to(dtype=dtype))
        fit = out.rows(scored)
        loss = grasp_loss(kinematics, fit.grasp, together.grasps[scored], fit.mu, fit.logvar, self.config.weights,
                          fit.rotation, fit.prior_mu, fit.prior_logvar,
                          surface_points=(posed[scored], reference[:len(scored)])).total
        terms = {"current": loss[:n].mean()}
        if replay_rows:
            terms["replay"] = self.params.lambda_replay * loss[n:].mean()
        terms.update(distillation_terms(out.rows(distill_rows), old, kinematics, self.kd_weights(),
                                        surface_points=(posed[distill_rows], reference[len(scored):])))
        return terms

    def retrieve(self, count: int) -> list[tuple[str, object]]:
        """(use, SampleSet) for each share of `retrieval()` that the buffer can fill, drawn
        at random, then augmented together (one draw per object cloud) when `augment` is set."""
        retrieved, union = self.retrieve_parts(count)
        return [(use, union.subset(rows)) for use, rows in retrieved]

    def retrieve_parts(self, count: int) -> tuple[list[tuple[str, torch.Tensor]], object]:
        """What `retrieve` draws, as one SampleSet (each object's cloud once) and (use, rows
        of it) for each share."""
        if len(self.memory) == 0:
            return [], None
        picks = []
        for r in self.retrieval():
            index = self.memory.draw(max(1, int(round(r.share * count))), self.generator, r.part)
            if index is not None:
                picks.append((r.use, index))
        if not picks:
            return [], None
        union = self.memory.samples(torch.cat([index for _, index in picks]))
        if self.params.augment:
            union = RETRIEVAL_AUGMENTATION(union, self.generator)
        out, start = [], 0
        for use, index in picks:
            out.append((use, torch.arange(start, start + len(index))))
            start += len(index)
        return out, union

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
