"""IID-Offline: the upper bound, the one strategy that declares it reads earlier data.

schedule "joint" (the default): one model trained on the shuffled union of every
experience when the stream ends, the upper bound of the comparison; the phases before
train nothing, and every row of its loss matrix is
that model's, so its forgetting is not defined. schedule "cumulative": at phase i it
trains on the shuffled union of experiences 0..i from the model of phase i-1, an upper
bound at every point of the stream, at about T / 2 times the joint model's cost.
"""

from dataclasses import dataclass

from nicag.cl import Strategy
from nicag.errors import InputError

SCHEDULES = ("joint", "cumulative")


@dataclass(frozen=True)
class OfflineParams:
    schedule: str = "joint"

    def __post_init__(self):
        if self.schedule not in SCHEDULES:
            raise InputError(f"schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")


class IIDOffline(Strategy):
    """Joint training on the union of the experiences; validation on their union too."""

    Params = OfflineParams
    trains_on_union = True

    @property
    def learns_at_end(self) -> bool:
        return self.params.schedule == "joint"
