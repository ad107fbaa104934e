"""The memory buffer and the policies that fill it.

The buffer holds at most `capacity` grasps, each with a reference to its object's cloud
(one cloud per object, stored once), the experience it came from, a score and a part
(0: weakly learned or the only part, 1: strongly learned). Policies pick what stays:

- `reservoir_update` (ER): every grasp the stream shows is kept with probability
  capacity / seen (Vitter's algorithm R);
- `rainbow_select` (ER-RM, NI-WL-RM): per object, sort by uncertainty and take samples at
  even intervals across the whole range (not the most uncertain ones); slots left over
  are filled at random;
- `weakly_learned` (NI-WL*): the k samples of lowest learnability;
- `diverse_strongly_learned` (NI-WL-RM-KD): the rest, in descending learnability, taken
  at an interval of |rest| / k, so the kept samples span the learnability range.

Both learnability rules rank on the loss itself (learnability exp(-L) falls as L grows):
exp(-L) is exactly 0 in float64 once L exceeds about 745, so ranking on it would tie every
such sample and break the ties by pool position. `learnability_scores` (Eq. 2) is for
reporting.

Scores (`per_sample_loss`, `learnability_scores`, `uncertainty_scores`) are one batched
pass over the pool, linear in its size: the pool is sorted by object so each cloud is
encoded about once per batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nicag.data.samples import SampleSet
from nicag.errors import InputError
from nicag.grasp import Grasp

WEAK, STRONG = 0, 1


@dataclass
class Pool:
    """Candidates for the buffer: samples with their experience ids, parts and scores."""

    samples: SampleSet
    experience: torch.Tensor  # (M,) long
    names: list  # object name of each cloud of samples.points

    def __len__(self) -> int:
        return len(self.samples)


class MemoryBuffer:
    """At most `capacity` grasps with their clouds, experience ids, scores and parts."""

    def __init__(self, capacity: int):
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise InputError(f"a memory buffer holds a positive number of grasps, got {capacity!r}")
        self.capacity = capacity
        self.clouds: dict[str, torch.Tensor] = {}  # object name -> (N, 3)
        # object name -> its signed distance field (a FieldStack of one), where the pool
        # had them: the training terms need them on replayed grasps as on current ones
        self.fields: dict = {}
        self.names: list[str] = []  # object name of each stored grasp's cloud, by index
        self.object_index = torch.zeros(0, dtype=torch.long)  # into self.names
        self.grasps: Grasp | None = None
        self.experience = torch.zeros(0, dtype=torch.long)
        self.score = torch.zeros(0, dtype=torch.float64)
        self.part = torch.zeros(0, dtype=torch.long)
        self.seen = 0  # grasps the stream has shown (reservoir sampling)

    def __len__(self) -> int:
        return len(self.object_index)

    def __repr__(self) -> str:
        return f"MemoryBuffer({len(self)} of {self.capacity} grasps, {len(self.clouds)} objects)"

    # ---- reading --------------------------------------------------------------------------------
    def samples(self, index: torch.Tensor | None = None) -> SampleSet:
        """The stored grasps (at `index`) as a SampleSet with the clouds they use."""
        if len(self) == 0:
            raise InputError("the memory buffer is empty")
        points = torch.stack([self.clouds[n] for n in self.names])
        fields = None
        if self.names and all(n in self.fields for n in self.names):
            from nicag.energy.object_field import FieldStack

            fields = FieldStack.cat([self.fields[n] for n in self.names])
        full = SampleSet(points, self.object_index, self.grasps, fields)
        return full if index is None else full.subset(index)

    def part_index(self, part: int | None) -> torch.Tensor:
        return torch.arange(len(self)) if part is None else torch.nonzero(self.part == part).flatten()

    def draw(self, n: int, generator: torch.Generator, part: int | None = None) -> torch.Tensor | None:
        """Indices of n stored grasps (of one part) at random, without repeats where there
        are enough; None when that part is empty."""
        index = self.part_index(part)
        if len(index) == 0 or n < 1:
            return None
        if len(index) >= n:
            return index[torch.randperm(len(index), generator=generator)[:n]]
        return index[torch.randint(len(index), (n,), generator=generator)]

    def retrieve(self, n: int, generator: torch.Generator, part: int | None = None) -> SampleSet | None:
        """n stored grasps (of one part) at random (`draw`) as a SampleSet; None when empty."""
        index = self.draw(n, generator, part)
        return None if index is None else self.samples(index)

    def pool_with(self, samples: SampleSet | None = None, name: str | None = None, experience: int = -1) -> Pool:
        """The buffer's grasps followed by `samples` of object `name` (the current
        experience's train split) as one Pool."""
        sets, ids, names = [], [], []
        if len(self):
            sets.append(self.samples())
            ids.append(self.experience)
            names += self.names
        if samples is not None and len(samples):
            if len(samples.points) != 1 or name is None:
                raise InputError("pool_with adds one experience: one cloud and its object's name")
            sets.append(samples)
            ids.append(torch.full((len(samples),), int(experience), dtype=torch.long))
            names.append(name)
        if not sets:
            raise InputError("an empty buffer and no new samples make no pool")
        return Pool(SampleSet.concat(sets), torch.cat(ids), names)

    # ---- writing --------------------------------------------------------------------------------
    def keep(self, pool: Pool, index, part=None, score=None) -> None:
        """Replace the contents with pool items `index` (at most `capacity`)."""
        index = torch.as_tensor(index, dtype=torch.long)
        if len(index) > self.capacity:
            raise InputError(f"{len(index)} grasps do not fit a buffer of {self.capacity}")
        if len(torch.unique(index)) != len(index):
            raise InputError("a buffer keeps each pool item once")
        used, remapped = torch.unique(pool.samples.object_index[index], return_inverse=True)
        self.names = [pool.names[int(k)] for k in used]
        self.clouds = {pool.names[int(k)]: pool.samples.points[int(k)].clone() for k in used}
        fields = pool.samples.fields
        self.fields = {} if fields is None else {pool.names[int(k)]: fields.select(k.reshape(1)) for k in used}
        self.object_index = remapped.reshape(-1)
        self.grasps = pool.samples.grasps[index]
        self.experience = pool.experience[index].clone()
        self.part = torch.zeros(len(index), dtype=torch.long) if part is None else torch.as_tensor(part, dtype=torch.long).clone()
        self.score = torch.zeros(len(index), dtype=torch.float64) if score is None else torch.as_tensor(score, dtype=torch.float64).clone()
        if len(self.part) != len(index) or len(self.score) != len(index):
            raise InputError("keep needs one part and one score per kept grasp")

    # ---- checkpoints ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"capacity": self.capacity, "names": list(self.names), "clouds": dict(self.clouds),
                "object_index": self.object_index, "experience": self.experience, "score": self.score,
                "part": self.part, "seen": self.seen,
                "fields": {name: {"values": f.values, "low": f.low, "high": f.high, "rotation": f.rotation}
                           for name, f in self.fields.items()},
                "grasps": None if self.grasps is None else {"t": self.grasps.t, "q": self.grasps.q, "theta": self.grasps.theta}}

    def load_state_dict(self, state: dict) -> None:
        if state["capacity"] != self.capacity:
            raise InputError(f"a saved buffer of {state['capacity']} grasps does not fit one of {self.capacity}")
        self.names, self.clouds = list(state["names"]), dict(state["clouds"])
        self.fields = {}
        if state.get("fields"):  # buffers saved before fields were kept have none
            from nicag.energy.object_field import FieldStack

            self.fields = {name: FieldStack(f["values"], f["low"], f["high"], f["rotation"])
                           for name, f in state["fields"].items()}
        self.object_index, self.experience = state["object_index"], state["experience"]
        self.score, self.part, self.seen = state["score"], state["part"], int(state["seen"])
        g = state["grasps"]
        self.grasps = None if g is None else Grasp(g["t"], g["q"], g["theta"])


# ---- policies -------------------------------------------------------------------------------------
def reservoir_update(buffer: MemoryBuffer, samples: SampleSet, name: str, experience: int,
                     generator: torch.Generator) -> None:
    """Show the buffer each grasp of `samples` in turn: while it has room it keeps them;
    then grasp number s of the stream (1-based) replaces a random slot with probability
    capacity / s (algorithm R), so every grasp seen is kept with probability capacity / seen."""
    pool = buffer.pool_with(samples, name, experience)
    slots, buffer.seen = reservoir_slots(list(range(len(buffer))), range(len(buffer), len(pool)),
                                         buffer.capacity, buffer.seen, generator)
    buffer.keep(pool, slots)


def reservoir_slots(slots: list, arrivals, capacity: int, seen: int, generator: torch.Generator) -> tuple[list, int]:
    """Algorithm R on indices: `slots` (the items a reservoir of `capacity` holds after `seen`
    items of the stream) shown each of `arrivals` in turn. Returns the slots held then and
    the new count seen; every item of the stream is held with probability capacity / seen."""
    slots = list(slots)
    for k in arrivals:
        seen += 1
        if len(slots) < capacity:
            slots.append(k)
        else:
            j = int(torch.randint(seen, (1,), generator=generator))
            if j < capacity:
                slots[j] = k
    return slots, seen


def weakly_learned(loss: torch.Tensor, k: int) -> torch.Tensor:
    """Indices of the k samples of lowest learnability: the k of highest loss, most weakly
    learned first (equal losses in pool order)."""
    k = min(int(k), len(loss))
    return torch.argsort(_ranking_key(loss), descending=True, stable=True)[:k]


def interval_pick(ordered: torch.Tensor, k: int) -> torch.Tensor:
    """k items of an ordered index at an even interval len / k, from the first on."""
    n, k = len(ordered), min(int(k), len(ordered))
    if k == 0:
        return ordered[:0]
    return ordered[torch.floor(torch.arange(k, dtype=torch.float64) * (n / k)).long()]


def diverse_strongly_learned(loss: torch.Tensor, rest: torch.Tensor, k: int) -> torch.Tensor:
    """Of the pool items `rest`, k taken in descending learnability (ascending loss) at an
    interval of |rest| / k, from the most strongly learned on."""
    ordered = rest[torch.argsort(_ranking_key(loss)[rest], stable=True)]
    return interval_pick(ordered, k)


def _ranking_key(loss: torch.Tensor) -> torch.Tensor:
    """The loss as a float64 ranking key; a NaN loss (a diverged model) is refused."""
    loss = torch.as_tensor(loss).double()
    if bool(torch.isnan(loss).any()):
        bad = torch.nonzero(torch.isnan(loss)).flatten()[:5].tolist()
        raise InputError(f"learnability ranks on the loss and the loss of samples {bad} is NaN")
    return loss


def rainbow_select(uncertainty: torch.Tensor, groups: torch.Tensor, k: int, generator: torch.Generator,
                   candidates: torch.Tensor | None = None) -> torch.Tensor:
    """k of the `candidates` (default: all) chosen as rainbow memory does: each group (object)
    gets an equal share, its samples sorted by uncertainty and taken at even intervals from
    least to most uncertain; slots a small group cannot fill are filled at random."""
    candidates = torch.arange(len(uncertainty)) if candidates is None else candidates
    k = min(int(k), len(candidates))
    chosen = []
    present = torch.unique(groups[candidates])
    share = k // max(len(present), 1)
    for g in present:
        members = candidates[groups[candidates] == g]
        ordered = members[torch.argsort(uncertainty[members], stable=True)]
        chosen.append(interval_pick(ordered, share))
    chosen = torch.cat(chosen) if chosen else candidates[:0]
    if len(chosen) < k:
        left = candidates[~torch.isin(candidates, chosen)]
        chosen = torch.cat([chosen, left[torch.randperm(len(left), generator=generator)[:k - len(chosen)]]])
    return chosen


LOSS_PARTS = ("total", "paper", "wrist")


# ---- scores ---------------------------------------------------------------------------------------
def _by_object(samples: SampleSet) -> torch.Tensor:
    return torch.argsort(samples.object_index, stable=True)


@torch.no_grad()
def per_sample_loss(model, kinematics, samples: SampleSet, weights, batch_size: int = 1024,
                    part: str = "total") -> torch.Tensor:
    """(M,) grasp loss of each sample (z = the posterior mean), in the samples' order.
    part: "total" (what training minimises and rankings use), "paper" (the paper's L, what
    tables report) or "wrist" (nicag's extra terms); see nicag.losses.LossTerms."""
    from nicag.train import evaluate_loss

    if part not in LOSS_PARTS:
        raise InputError(f"unknown loss part {part!r}; parts: {', '.join(LOSS_PARTS)}")
    order = _by_object(samples)
    loss = getattr(evaluate_loss(model, kinematics, samples.subset(order), weights, batch_size), part)
    out = torch.empty_like(loss)
    out[order] = loss
    return out


def learnability_scores(model, kinematics, samples: SampleSet, weights) -> torch.Tensor:
    """Eq. 2 for every sample: exp(-loss) under the model just trained. For reporting: it
    is 0 in float64 for every loss above about 745, so rankings use `per_sample_loss`."""
    from nicag.losses import learnability

    return learnability(per_sample_loss(model, kinematics, samples, weights).double())


@torch.no_grad()
def uncertainty_scores(model, kinematics, samples: SampleSet, weights, generator: torch.Generator,
                       perturbations: int = 6, augmentation=None) -> torch.Tensor:
    """Rainbow memory's uncertainty for a grasp generator: the standard deviation of each
    sample's loss over `perturbations` perturbed copies (jitter, point dropout and one
    random rotation of cloud and grasp together). The reference counts disagreeing class
    votes; a generator has no classes, so the spread of its loss stands in."""
    from nicag.data.augment import Augmentation

    augmentation = augmentation or Augmentation(rotate=True)
    losses = torch.stack([per_sample_loss(model, kinematics, augmentation(samples, generator), weights)
                          for _ in range(int(perturbations))])
    return losses.double().std(0)
