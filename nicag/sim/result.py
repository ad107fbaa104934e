"""GraspResult: what the simulation says about one grasp, and the failure reasons."""

from __future__ import annotations

from dataclasses import asdict, dataclass

NO_CONTACT = "no contact"
INITIAL_PENETRATION = "initial penetration"
DROPPED = "dropped"
SLIPPED = "slipped"
UNSTABLE = "unstable simulation"
TOO_FEW_FINGERS = "too few fingers"
REASONS = (NO_CONTACT, INITIAL_PENETRATION, DROPPED, SLIPPED, TOO_FEW_FINGERS, UNSTABLE)

# protocol phases, the step a result ended in
PLACE, CLOSE, LIFT, SHAKE, DONE = "place", "close", "gravity", "shake", "done"


@dataclass(frozen=True)
class GraspResult:
    """The verdict on one grasp.

    success: the object was held in every gravity direction. reason: "" on success, else
    one of REASONS (of the first direction that failed). phase: the protocol step the
    first failure happened in ("done" on success). directions_held: how many gravity
    directions held; direction_reasons: per direction tried, in the config's order, ""
    (held) or why not (empty when the grasp failed before the hand closed).
    object_displacement (m) and object_rotation (rad): the most the object moved and
    turned relative to the hand since the hand closed, over the directions tried.
    contacts: hand-object contacts at the end of the last direction; touching_links: the
    hand links in those contacts; touching_fingers: the distinct fingers among them.
    initial_penetration: metres of overlap of MuJoCo's collision geometry with the hand
    placed at the grasp pose; initial_depth (m) and initial_volume (m^3): the overlap on
    the real meshes (0 when the config does not bound it). backoff, opening: the
    pre-grasp used (wrist distance behind the grasp in m; finger opening from the grasp,
    0, to the hand's open pre-grasp, 1). sim_time: simulated seconds; wall_time: seconds
    it took.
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
    directions_held: int = 0
    direction_reasons: tuple[str, ...] = ()
    object_rotation: float = 0.0
    touching_fingers: int = 0
    initial_depth: float = 0.0
    initial_volume: float = 0.0

    def to_dict(self) -> dict:
        """Plain JSON-ready values."""
        out = asdict(self)
        out["touching_links"] = list(self.touching_links)
        out["direction_reasons"] = list(self.direction_reasons)
        return out


def success_rate(results) -> float:
    """Fraction of successful results (0.0 for none)."""
    results = list(results)
    return sum(r.success for r in results) / len(results) if results else 0.0
