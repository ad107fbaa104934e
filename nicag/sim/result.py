"""GraspResult: what the simulation says about one grasp, and the failure reasons."""

from __future__ import annotations

from dataclasses import asdict, dataclass

NO_CONTACT = "no contact"
INITIAL_PENETRATION = "initial penetration"
DROPPED = "dropped"
SLIPPED = "slipped"
UNSTABLE = "unstable simulation"
REASONS = (NO_CONTACT, INITIAL_PENETRATION, DROPPED, SLIPPED, UNSTABLE)

# protocol phases, the step a result ended in
PLACE, CLOSE, LIFT, SHAKE, DONE = "place", "close", "gravity", "shake", "done"


@dataclass(frozen=True)
class GraspResult:
    """The verdict on one grasp.

    success: the object is still held after the shake. reason: "" on success, else one of
    REASONS. phase: the protocol step the simulation ended in. object_displacement: metres
    the object moved relative to the hand since the hand closed. contacts: hand-object
    contacts at the end; touching_links: the hand links in those contacts.
    initial_penetration: metres of hand-object overlap with the hand placed at the grasp
    pose. backoff, opening: the pre-grasp used (wrist distance behind the grasp in m;
    finger opening from the grasp, 0, to the hand's open pre-grasp, 1). sim_time:
    simulated seconds; wall_time: seconds it took.
    """

    success: bool
    reason: str
    phase: str
    object_displacement: float
    contacts: int
    touching_links: tuple[str, ...]
    initial_penetration: float
    backoff: float
    opening: float
    sim_time: float
    wall_time: float

    def to_dict(self) -> dict:
        """Plain JSON-ready values."""
        out = asdict(self)
        out["touching_links"] = list(self.touching_links)
        return out


def success_rate(results) -> float:
    """Fraction of successful results (0.0 for none)."""
    results = list(results)
    return sum(r.success for r in results) / len(results) if results else 0.0
