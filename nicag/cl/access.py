"""What a strategy may read during phase i: experience i's train and val splits (and its
own memory buffer, which it holds itself). An earlier experience only through a declared
union (`Strategy.trains_on_union`, IID-Offline's upper bound); a later one or any test
split never (the stream's StreamPhase refuses those for everyone)."""

from __future__ import annotations

from nicag.data.errors import PhaseAccessError


class StrategyView:
    """The phase as one strategy sees it; every read goes through the stream's own checks."""

    def __init__(self, phase, strategy_name: str, trains_on_union: bool):
        self._phase = phase
        self._strategy = strategy_name
        self._union = bool(trains_on_union)

    @property
    def index(self) -> int:
        return self._phase.index

    @property
    def is_last(self) -> bool:
        """Whether this is the stream's last experience."""
        return self._phase.is_last

    @property
    def name(self) -> str:
        """The current experience's object name."""
        return self._phase.name

    def _check(self, j: int | None) -> int | None:
        if j is not None and j != self._phase.index and not self._union:
            raise PhaseAccessError(
                f"strategy {self._strategy!r} read experience {j} during phase {self._phase.index}: a strategy "
                f"sees only the current experience and its own memory buffer, unless it declares "
                f"trains_on_union = True (as IID-Offline does)")
        return j

    def experience(self, j: int | None = None):
        """The training view (nicag.data.ExperienceView) of the current experience, or of
        experience j for a strategy that declares it trains on the union."""
        return self._phase.experience(self._check(j))

    def train(self, j: int | None = None):
        return self._phase.train(self._check(j))

    def val(self, j: int | None = None):
        return self._phase.val(self._check(j))

    def union(self, split: str = "train"):
        """One SampleSet of a training split over experiences 0..i (declared strategies only)."""
        if not self._union:
            raise PhaseAccessError(f"strategy {self._strategy!r} asked for the union of experiences 0.."
                                   f"{self._phase.index}; only a strategy that declares trains_on_union = True may")
        return self._phase.seen(split)
