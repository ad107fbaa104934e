"""Glue shared by every strategy with a memory buffer: retrieval, augmentation of what is
retrieved, and the replay and distillation terms of each minibatch (the paper's Eq. 3-7).

Per minibatch B of the current experience, a replay strategy retrieves |B| grasps from its
buffer at random, split over the buffer's parts as `retrieval()` says (|B| / 2 weakly and
|B| / 2 strongly learned for the two-part memories; |B| from a one-part memory), so every
replay method sees the same number of replayed grasps per step. Each retrieved set is
augmented (jitter, point dropout, a random rotation of cloud and grasp together) when the
strategy's `augment` is set, then either replayed (lambda_replay times the mean grasp loss
over every replayed grasp of the step) or distilled against the previous model
(nicag.cl.distill). The buffer is updated once, after each experience, by the strategy's
`update_memory`.

Two choices of a distilling strategy's Params (NI-WL-RM-KD's), each with the paper's
literal reading as one value:

- `distill_gate`: "teacher_better" distils a retrieved sample only where the previous
  model's grasp loss on it is below the current model's (both from the step's one pass),
  and replays it otherwise; "none" distils every one. "Strongly learned" is a ranking, so
  after an experience the model had not yet learned, the strong half holds grasps the
  previous model explains badly, and distilling them anchors the student to that model's
  errors.
- `distill_augmentation`: the copies distilled. "upright" (not turned; jitter and dropout
  as for replay), "vertical" (turned about the object's vertical only, the turns the model
  is equivariant to), "so3" (turned about all axes, as the replayed ones). The previous
  model is asked what it answers on these copies; it was scored, and learned, upright.

Params without these fields distil every retrieved sample, augmented as the replayed ones.
`replay_augmentation` (the same three values; "so3", the paper's, where Params lack it)
says how the replayed copies are turned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from nicag.cl.distill import KD_TERMS, distillation_weights, frozen_copy
from nicag.cl.memory import MemoryBuffer
from nicag.cl.template import Strategy
from nicag.data.augment import Augmentation

REPLAY, DISTILL = "replay", "distill"
# the paper's augmentation of retrieved samples: jitter, dropout and rotation about all axes
RETRIEVAL_AUGMENTATION = Augmentation(rotate=True)
DISTILL_GATES = ("teacher_better", "none")
# the augmentation of the distilled copies, by `distill_augmentation`
DISTILL_AUGMENTATION = {
    "upright": Augmentation(),
    "vertical": Augmentation(rotate=True, rotation_axis=(0.0, 0.0, 1.0)),
    "so3": RETRIEVAL_AUGMENTATION,
}
DISTILL_AUGMENTATIONS = tuple(DISTILL_AUGMENTATION)


def check_augmentation(name: str, value) -> None:
    """Refuse a `distill_augmentation` or `replay_augmentation` that is not one of
    DISTILL_AUGMENTATIONS, naming the field."""
    from nicag.errors import InputError

    if value not in DISTILL_AUGMENTATION:
        raise InputError(f"{name} must be one of {', '.join(DISTILL_AUGMENTATIONS)}, got {value!r}")


@dataclass(frozen=True)
class Retrieval:
    """One share of a minibatch's retrieval: `share` of |B| from buffer part `part`
    (None: any), used as REPLAY or DISTILL."""

    part: int | None
    share: float
    use: str = REPLAY


def share_counts(shares: list[float], count: int) -> list[int]:
    """How many of `count` retrieved grasps each share gets: round(share * count) of the
    running total, so that shares summing to 1 give exactly `count` (|B|/2 and |B|/2 of
    an odd |B| differ by one, the first larger); at least 1 each."""
    out, done, total = [], 0, 0.0
    for share in shares:
        total += share
        upto = int(math.floor(total * count + 0.5))
        out.append(max(1, upto - done))
        done = max(upto, done + 1)
    return out


class ReplayStrategy(Strategy):
    """A strategy with a buffer of `memory_size` grasps. Subclasses give `retrieval()` and
    `update_memory()`; Params must have lambda_replay and augment."""

    uses_memory = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.memory = MemoryBuffer(self.memory_size)
        self.previous = None  # the frozen model of the experience before, for distillation
        self.last_distilled = None  # the gate's choice over the last step's grasps retrieved to distil
        self.last_trained = None  # the last step's batch and retrieved grasps, as one SampleSet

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

        self.last_distilled = None
        retrieved, union = self.retrieve_parts(len(batch))
        self.last_trained = batch if union is None else SampleSet.concat([batch, union])
        if self.previous is not None and any(use == DISTILL for use, _ in retrieved):
            return self._replay_and_distill(batch, retrieved, self.last_trained)
        replayed = [union.subset(rows) for use, rows in retrieved if use == REPLAY]
        together = SampleSet.concat([batch, *replayed]) if replayed else batch
        loss = self.batch_loss(together)
        out = {"current": loss[:len(batch)].mean()}
        if replayed:  # one mean over every replayed grasp: two replayed halves weigh as one ER batch
            out["replay"] = self.params.lambda_replay * loss[len(batch):].mean()
        return out

    def _replay_and_distill(self, batch, retrieved, together) -> dict[str, torch.Tensor]:
        """Eq. 7 with distillation: one call of the current model over `together` (the
        batch, then every retrieved grasp), one of the previous model over the grasps
        retrieved to distil, one kinematics pass over every predicted hand and one over
        every reference hand. The gate (`distill_rows`) then sends each of those grasps to
        distillation or replay."""
        from nicag.cl.distill import distillation_terms, previous_outputs
        from nicag.grasp import Grasp
        from nicag.losses import grasp_loss

        n, total = len(batch), len(together)
        replay_rows = [rows + n for use, rows in retrieved if use == REPLAY]
        candidates = torch.cat([rows + n for use, rows in retrieved if use == DISTILL])
        sampled = torch.ones(total, dtype=torch.bool)
        sampled[candidates] = False  # decoded from the posterior mean, as the previous model is
        out = self.model(together.points, together.grasps, object_index=together.object_index, sample=sampled)
        old = previous_outputs(self.previous, together.subset(candidates))
        kinematics = self.kinematics
        dtype = kinematics.dtype
        posed = kinematics.surface_points(out.grasp.to(dtype=dtype))
        with torch.no_grad():
            reference = kinematics.surface_points(Grasp.cat([together.grasps, old.grasp]).to(dtype=dtype))
        targets, old_posed = reference[:total], reference[total:]
        weights = self.weights
        loss = grasp_loss(kinematics, out.grasp, together.grasps, out.mu, out.logvar, weights, out.rotation,
                          out.prior_mu, out.prior_logvar, surface_points=(posed, targets)).total
        teacher_loss = None
        if self.distill_gate() == "teacher_better":
            with torch.no_grad():
                teacher_loss = grasp_loss(kinematics, old.grasp, together.grasps[candidates], old.mu, old.logvar,
                                          weights, old.rotation, old.prior_mu, old.prior_logvar,
                                          surface_points=(old_posed, targets[candidates])).total
        distilled = self.distill_rows(teacher_loss, loss[candidates].detach())
        self.last_distilled = distilled
        replayed = torch.cat([*replay_rows, candidates[~distilled]])
        terms = {"current": loss[:n].mean()}
        if len(replayed):
            terms["replay"] = self.params.lambda_replay * loss[replayed].mean()
        if bool(distilled.any()):
            rows = candidates[distilled]
            terms.update(distillation_terms(out.rows(rows), old.rows(distilled), kinematics, self.kd_weights(),
                                            surface_points=(posed[rows], old_posed[distilled])))
        else:  # the same terms every step, so that logs keep their columns
            terms.update({name: loss.new_zeros(()) for name in KD_TERMS})
        return terms

    def physics_samples(self, batch):
        """The batch and every grasp retrieved beside it (replayed or distilled): the
        training terms keep a replayed object's grasps out of it as they do the current
        object's. The batch alone where the retrieved grasps lack the objects' fields (a
        buffer saved before it kept them), so that the batch keeps its hand-in-object term."""
        trained = self.last_trained
        if trained is None or (trained.fields is None and batch.fields is not None):
            return batch
        return trained

    def distill_gate(self) -> str:
        return getattr(self.params, "distill_gate", "none")

    @staticmethod
    def distill_rows(teacher_loss: torch.Tensor | None, student_loss: torch.Tensor) -> torch.Tensor:
        """Which grasps retrieved to distil are distilled (True) or replayed (False): with
        the gate, those whose loss under the previous model is strictly below their loss
        under the current one (both z at the posterior mean); without it, all."""
        if teacher_loss is None:
            return torch.ones(len(student_loss), dtype=torch.bool)
        return teacher_loss < student_loss

    def retrieve(self, count: int) -> list[tuple[str, object]]:
        """(use, SampleSet) for each share of `retrieval()` that the buffer can fill, drawn
        at random, then augmented when `augment` is set (`retrieval_augmentation`; the shares
        augmented alike together, one draw per object cloud)."""
        retrieved, union = self.retrieve_parts(count)
        return [(use, union.subset(rows)) for use, rows in retrieved]

    def retrieve_parts(self, count: int) -> tuple[list[tuple[str, torch.Tensor]], object]:
        """What `retrieve` draws, as one SampleSet (each object's cloud once per
        augmentation) and (use, rows of it) for each share."""
        from nicag.data.samples import SampleSet

        if len(self.memory) == 0:
            return [], None
        picks = []
        for r, n in zip(self.retrieval(), share_counts([r.share for r in self.retrieval()], count)):
            index = self.memory.draw(n, self.generator, r.part)
            if index is not None:
                picks.append((r.use, index))
        if not picks:
            return [], None
        # the shares augmented alike are augmented together: one draw per object cloud
        groups: dict = {}
        for k, (use, _) in enumerate(picks):
            groups.setdefault(self.retrieval_augmentation(use), []).append(k)
        sets, rows, start = [], {}, 0
        for augmentation, members in groups.items():
            part = self.memory.samples(torch.cat([picks[k][1] for k in members]))
            sets.append(part if augmentation is None else augmentation(part, self.generator))
            for k in members:
                rows[k] = torch.arange(start, start + len(picks[k][1]))
                start += len(picks[k][1])
        union = sets[0] if len(sets) == 1 else SampleSet.concat(sets)
        return [(use, rows[k]) for k, (use, _) in enumerate(picks)], union

    def retrieval_augmentation(self, use: str) -> Augmentation | None:
        """The augmentation of the grasps retrieved for `use`; None: as stored."""
        if not self.params.augment:
            return None
        if use == DISTILL:
            return DISTILL_AUGMENTATION[getattr(self.params, "distill_augmentation", "so3")]
        return DISTILL_AUGMENTATION[getattr(self.params, "replay_augmentation", "so3")]

    def kd_weights(self):
        p = self.params
        return distillation_weights(p.lambda_kl, p.lambda_v, p.lambda_theta, p.loss_scale)

    # ---- helpers for update_memory ---------------------------------------------------------------
    def current_pool(self):
        """The buffer's grasps and the current experience's training grasps, as one Pool."""
        return self.memory.pool_with(self.view.train(), self.view.name, self.experience_index)

    def pool_losses(self, pool) -> torch.Tensor:
        """(M,) float64 grasp loss of every pool item under the model just trained (z at the
        posterior mean): what learnability (Eq. 2) ranks."""
        from nicag.cl.memory import per_sample_loss

        return per_sample_loss(self.model, self.kinematics, pool.samples, self.config.weights).double()

    def pool_uncertainty(self, pool) -> torch.Tensor:
        """(M,) rainbow memory's uncertainty of every pool item (`uncertainty_scores`)."""
        from nicag.cl.memory import uncertainty_scores

        return uncertainty_scores(self.model, self.kinematics, pool.samples, self.config.weights, self.generator,
                                  self.params.perturbations)

    def strategy_state(self) -> dict:
        return {"memory": self.memory.state_dict()}

    def load_strategy_state(self, state: dict) -> None:
        self.memory.load_state_dict(state["memory"])
