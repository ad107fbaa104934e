"""GraspStream: experiences one after another, and what training may see at each phase.

During phase i (training on experience i) a StreamPhase gives the train and val splits of
experiences 0..i and nothing else: a later experience or any test split raises
PhaseAccessError. Test splits come only from the evaluation accessor
`stream.test_sets(upto=i)`, which training code has no reason to call.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from nicag.data.errors import PhaseAccessError
from nicag.data.experience import GraspExperience
from nicag.errors import InputError

TRAINING_SPLITS = ("train", "val")


class GraspStream:
    """An ordered, non-iid sequence of experiences (one object each), loaded on demand.

    experiences: GraspExperience objects, or (name, loader) pairs where loader() returns
    the experience (a dataset's lazy readers). seed: None keeps the given order; an integer
    shuffles it with that seed. `order` records the names in stream order.
    """

    def __init__(self, experiences: Sequence, seed: int | None = None):
        entries = []
        for item in experiences:
            if isinstance(item, GraspExperience):
                entries.append((item.name, _constant(item)))
            else:
                name, loader = item
                entries.append((str(name), loader))
        names = [n for n, _ in entries]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise InputError(f"a stream holds each object once; repeated: {', '.join(repeated)}")
        if seed is not None:
            permutation = np.random.default_rng(int(seed)).permutation(len(entries))
            entries = [entries[k] for k in permutation]
        self.seed = seed
        self._entries = entries
        self._cache: dict[int, GraspExperience] = {}

    @property
    def order(self) -> list[str]:
        """Object names in stream order."""
        return [n for n, _ in self._entries]

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"GraspStream({len(self)} experiences, seed={self.seed})"

    def _check_index(self, i: int, what: str = "experience") -> int:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise InputError(f"{what} index must be an integer, got {i!r}")
        if not 0 <= i < len(self):
            raise InputError(f"{what} index {i} is outside the stream of {len(self)} experiences")
        return int(i)

    def _experience(self, i: int) -> GraspExperience:
        if i not in self._cache:
            experience = self._entries[i][1]()
            if experience.name != self._entries[i][0]:
                raise InputError(f"stream entry {i} should be {self._entries[i][0]!r} but loaded {experience.name!r}")
            self._cache[i] = experience
        return self._cache[i]

    def phase(self, i: int) -> "StreamPhase":
        """The training view of phase i: train and val splits of experiences 0..i.

        Use it directly or as a context (`with stream.phase(i) as phase:`); after the block
        the view refuses every access.
        """
        return StreamPhase(self, self._check_index(i, "phase"))

    def phases(self):
        """StreamPhase 0, 1, ..., one per experience, in order."""
        for i in range(len(self)):
            yield self.phase(i)

    # ---- evaluation accessors -----------------------------------------------------------
    def test_sets(self, upto: int) -> list:
        """Test SampleSets of experiences 0..upto (evaluation only), in stream order."""
        upto = self._check_index(upto)
        return [self._experience(j).samples("test") for j in range(upto + 1)]

    def evaluation_sets(self, split: str, upto: int) -> list:
        """SampleSets of one split ('train', 'val' or 'test') of experiences 0..upto, for
        evaluation (e.g. the final model's loss on the union of all training sets)."""
        upto = self._check_index(upto)
        return [self._experience(j).samples(split) for j in range(upto + 1)]

    def experience_for_evaluation(self, i: int) -> GraspExperience:
        """The whole experience i, test split included: for evaluation and tools, never
        for training."""
        return self._experience(self._check_index(i))


def _constant(experience: GraspExperience) -> Callable[[], GraspExperience]:
    return lambda: experience


class StreamPhase:
    """What training may read during phase `index`: experiences 0..index, train and val only."""

    def __init__(self, stream: GraspStream, index: int):
        self._stream = stream
        self.index = index
        self._open = True

    def __enter__(self) -> "StreamPhase":
        return self

    def __exit__(self, *exc) -> None:
        self._open = False

    def __repr__(self) -> str:
        return f"StreamPhase({self.index} of {len(self._stream)}: {self._stream.order[self.index]!r})"

    def _check(self, j: int | None) -> int:
        if not self._open:
            raise PhaseAccessError(f"phase {self.index} is over; ask the stream for a new phase")
        if j is None:
            return self.index
        if isinstance(j, bool) or not isinstance(j, (int, np.integer)):
            raise InputError(f"experience index must be an integer, got {j!r}")
        if j < 0:
            raise InputError(f"experience index must not be negative, got {j}")
        if j > self.index:
            raise PhaseAccessError(
                f"phase {self.index} may read experiences 0..{self.index}; experience {j} "
                f"({self._stream.order[j] if j < len(self._stream) else 'beyond the stream'}) comes later"
            )
        return int(j)

    @property
    def name(self) -> str:
        """The current experience's object name."""
        return self._stream.order[self.index]

    @property
    def is_last(self) -> bool:
        """Whether this is the stream's last experience."""
        return self.index == len(self._stream) - 1

    @property
    def seen_names(self) -> list[str]:
        """Names of experiences 0..index."""
        self._check(None)
        return self._stream.order[:self.index + 1]

    def experience(self, j: int | None = None) -> "ExperienceView":
        """The training view of experience j <= index (default: the current one)."""
        return ExperienceView(self, self._stream._experience(self._check(j)))

    def train(self, j: int | None = None):
        """Train SampleSet of experience j (default: the current one)."""
        return self.experience(j).samples("train")

    def val(self, j: int | None = None):
        """Validation SampleSet of experience j (default: the current one)."""
        return self.experience(j).samples("val")

    def seen(self, split: str = "train"):
        """One SampleSet of a training split ('train' or 'val') over experiences 0..index."""
        from nicag.data.samples import SampleSet

        return SampleSet.concat([self.experience(j).samples(split) for j in range(self.index + 1)])


class ExperienceView:
    """One experience as training sees it: its cloud, and its train and val splits."""

    def __init__(self, phase: StreamPhase, experience: GraspExperience):
        self._phase = phase
        self._experience = experience

    def __repr__(self) -> str:
        return f"ExperienceView({self.name!r}, train {self.count('train')}, val {self.count('val')})"

    @property
    def name(self) -> str:
        """The object's name."""
        return self._experience.name

    @property
    def points(self) -> np.ndarray:
        """(N, 3) surface points of the object."""
        self._phase._check(None)
        return self._experience.points

    def _split(self, split: str) -> str:
        self._phase._check(None)
        if split == "test":
            raise PhaseAccessError(
                f"the test split of {self.name!r} is not for training; evaluate with stream.test_sets(upto=i)"
            )
        if split not in TRAINING_SPLITS:
            raise InputError(f"unknown split {split!r}; training reads {', '.join(TRAINING_SPLITS)}")
        return split

    def count(self, split: str) -> int:
        """Number of grasps in a training split."""
        return len(self._experience.indices(self._split(split)))

    def samples(self, split: str, dtype=None):
        """The split ('train' or 'val') as a nicag.data.SampleSet."""
        return self._experience.samples(self._split(split), dtype)

    def grasps(self, split: str):
        """The grasps (nicag.Grasp) of a training split."""
        return self._experience.grasps_of(self._split(split))

    def metrics(self, split: str) -> dict:
        """{metric: array} of the grasps of a training split."""
        index = self._experience.indices(self._split(split))
        return {k: np.asarray(v)[index] for k, v in self._experience.metrics.items()}
