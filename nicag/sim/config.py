"""SimConfig: every number of the grasp simulation, scene and protocol, in one place."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from nicag._fields import replace_checked
from nicag.errors import InputError


_NON_NUMERIC = ("pregrasp_candidates", "collision", "contact_impedance", "gravity_directions")


@dataclass(frozen=True)
class SimConfig:
    """Numbers of the MuJoCo scene and of the success protocol.

    Lengths in metres, times in seconds, angles in radians. The defaults are the headline
    success test (`SIM_PRESETS["headline"]`); `SimConfig.preset("paper")` is the paper's
    protocol read literally. docs/simulation.md explains each number.
    """

    # ---- scene ---------------------------------------------------------------------
    timestep: float = 0.002
    solver_iterations: int = 30
    line_search_iterations: int = 10
    elliptic_cones: bool = False  # pyramidal cones: as firm a hold here, and twice as fast
    impratio: float = 1.0  # ratio of frictional to normal constraint stiffness
    noslip_iterations: int = 0  # no-slip passes; 5 stop a held object's slow creep at 1.4-1.7x the cost
    contact_timeconst: float = 0.005  # s; contact stiffness (solref): stiffer contacts creep less
    contact_impedance: tuple = (0.95, 0.99)  # solimp d0, dwidth: share of the constraint force kept
    friction: float = 0.9  # sliding friction of hand and object geoms
    torsional_friction: float = 0.005  # m; contact patch radius for twisting
    rolling_friction: float = 0.0001  # m
    condim: int = 4  # normal + 2 tangential + torsional
    collision: str = "parts"  # object collision geometry: "parts" (convex decomposition) or "hull"
    density: float = 500.0  # kg/m^3, used when the object does not say its mass
    object_mass: float | None = None  # kg; overrides object.mass and density
    gravity: float = 9.81  # m/s^2, along -z of the object (world) frame
    servo_error: float = 0.1  # a finger servo reaches its effort limit at this fraction of its range
    servo_bandwidth: float = 20.0  # Hz; armature is raised so no servo rings faster than this
    default_effort: float = 1.0  # N m (N) for joints whose URDF gives no effort limit
    weld_timeconst: float = 0.01  # s; stiffness of the wrist's weld to its mocap target
    # ---- protocol ------------------------------------------------------------------
    # Initial penetration, judged with the hand placed at the grasp pose, before simulating:
    # on the real meshes (FCL and exact inside tests of the hand's link geometry against the
    # object's closed mesh, `ContactEvaluator.overlap`): the deepest overlap of the two
    # solids (m) and their intersection volume (m^3); None: not checked
    max_initial_depth: float | None = 0.005
    max_initial_volume: float | None = 1.0e-6
    overlap_pitch: float = 0.002  # m; resolution of the intersection volume (a 4 mm plate has layers)
    # the same judged on MuJoCo's collision geometry (the object's convex parts), cheaper and
    # coarser; None: not checked
    max_initial_penetration: float | None = None
    # pre-grasps tried in order, (wrist backoff along the approach in m, finger opening
    # from the grasp (0) to the hand's open pre-grasp (1)); the first whose approach
    # touches nothing is used, the grasp pose itself when none is clear
    pregrasp_candidates: tuple = ((0.06, 1.0), (0.06, 0.5), (0.0, 1.0), (0.0, 0.5), (0.0, 0.25))
    approach_checks: int = 4  # poses checked for contact along each candidate's approach
    approach_time: float = 0.15
    close_time: float = 0.15  # joint targets ramp from the pre-grasp to the grasp over this time
    squeeze: float = 0.1  # targets driven past the grasp by this fraction of each joint's range
    # longest wait for the closed hand to settle: a finger closing its whole range moves at
    # effort / damping (2.3 rad/s for the DLR hand), so a shorter cap stops fingers mid-way
    settle_time: float = 1.0
    settle_speed: float = 0.05  # rad/s (m/s) of the hand joints, and m/s of the object: settled below this
    # gravity directions (unit vectors in the object frame), each tried in turn from the same
    # closed, settled state; a grasp succeeds only when it holds in every one
    gravity_directions: tuple = ((0.0, 0.0, -1.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0),
                                 (0.0, 1.0, 0.0), (0.0, -1.0, 0.0))
    gravity_time: float = 0.5  # longest wait with gravity on
    min_gravity_time: float = 0.1  # shortest: the object starts at rest, so it must get time to fall
    # shake, along (and about) the object frame's x, y and z in turn: wrist translation
    # amplitude * sin(2 pi f t) together with a turn of shake_rotation * sin(2 pi f t) about
    # the object's centre; peak acceleration amplitude * (2 pi f)^2 = 29.0 m/s^2 (3.0 g),
    # which throws off an object merely resting on the palm (a 2 g shake at 10 Hz did not)
    shake_amplitude: float = 0.015  # m
    shake_rotation: float = 0.15  # rad; peak angular acceleration 290 rad/s^2
    shake_frequency: float = 7.0  # Hz
    shake_periods: int = 1  # full sine periods per axis
    # at the end of every direction: at least this many distinct fingers (the thumb counts
    # as one; palm links never) touch the object; 0: any hand-object contact will do
    min_fingers: int = 2
    max_displacement: float = 0.02  # m the object may move relative to the hand since the hand closed
    max_rotation: float | None = 0.35  # rad (20 degrees) it may turn relative to the hand; None: any
    max_speed: float = 500.0  # m/s or rad/s anywhere: the simulation has blown up
    control_every: int = 5  # physics steps between control updates and checks

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if value is None or isinstance(value, bool) or field.name in _NON_NUMERIC:
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"SimConfig.{field.name} must be a finite number, got {value!r}")
            if value < 0:
                raise InputError(f"SimConfig.{field.name} must not be negative, got {value!r}")
        for name in ("timestep", "servo_error", "servo_bandwidth", "weld_timeconst", "density", "shake_frequency",
                     "contact_timeconst"):
            if getattr(self, name) <= 0:
                raise InputError(f"SimConfig.{name} must be positive, got {getattr(self, name)!r}")
        try:
            impedance = tuple(float(v) for v in self.contact_impedance)
        except (TypeError, ValueError):
            raise InputError("SimConfig.contact_impedance must be two numbers (d0, dwidth)") from None
        if len(impedance) != 2 or not all(0 < v < 1 for v in impedance):
            raise InputError(
                f"SimConfig.contact_impedance must be two numbers in (0, 1), got {self.contact_impedance!r}"
            )
        object.__setattr__(self, "contact_impedance", impedance)
        if self.collision not in ("parts", "hull"):
            raise InputError(f"SimConfig.collision must be 'parts' or 'hull', got {self.collision!r}")
        if self.condim not in (1, 3, 4, 6):
            raise InputError(f"SimConfig.condim must be 1, 3, 4 or 6, got {self.condim!r}")
        if self.object_mass is not None and self.object_mass <= 0:
            raise InputError(f"SimConfig.object_mass must be positive, got {self.object_mass!r}")
        try:
            candidates = tuple((float(b), float(o)) for b, o in self.pregrasp_candidates)
        except (TypeError, ValueError):
            raise InputError("SimConfig.pregrasp_candidates must be (backoff, opening) pairs") from None
        if not all(math.isfinite(b) and b >= 0 and 0 <= o <= 1 for b, o in candidates):
            raise InputError("SimConfig.pregrasp_candidates: backoff >= 0 m and opening in [0, 1]")
        object.__setattr__(self, "pregrasp_candidates", candidates)
        try:
            directions = tuple(tuple(float(v) for v in d) for d in self.gravity_directions)
        except (TypeError, ValueError):
            raise InputError("SimConfig.gravity_directions must be a sequence of (x, y, z) vectors") from None
        norms = [math.sqrt(sum(v * v for v in d)) for d in directions]
        if not directions or any(len(d) != 3 or not math.isfinite(n) or n < 1e-9 for d, n in zip(directions, norms)):
            raise InputError(f"SimConfig.gravity_directions must be non-zero (x, y, z) vectors, got {self.gravity_directions!r}")
        object.__setattr__(self, "gravity_directions", tuple(tuple(v / n for v in d) for d, n in zip(directions, norms)))
        for name in ("max_rotation", "max_initial_depth", "max_initial_volume"):
            if getattr(self, name) is not None and getattr(self, name) <= 0:
                raise InputError(f"SimConfig.{name} must be positive or None, got {getattr(self, name)!r}")
        if self.overlap_pitch <= 0:
            raise InputError(f"SimConfig.overlap_pitch must be positive, got {self.overlap_pitch!r}")
        if isinstance(self.min_fingers, bool) or int(self.min_fingers) != self.min_fingers:
            raise InputError(f"SimConfig.min_fingers must be a whole number, got {self.min_fingers!r}")
        if int(self.shake_periods) != self.shake_periods:
            raise InputError(f"SimConfig.shake_periods must be a whole number, got {self.shake_periods!r}")
        if int(self.control_every) < 1 or int(self.solver_iterations) < 1:
            raise InputError("SimConfig.control_every and solver_iterations must be at least 1")

    def replace(self, **changes) -> "SimConfig":
        """A copy with some fields changed (unknown names are refused)."""
        return replace_checked(self, **changes)

    @staticmethod
    def preset(name: str) -> "SimConfig":
        """A named success test: "headline" (the default) or "paper"; see SIM_PRESETS."""
        if name not in SIM_PRESETS:
            raise InputError(f"unknown success-test preset {name!r}; presets: {', '.join(SIM_PRESETS)}")
        return SIM_PRESETS[name]

    @property
    def needs_overlap(self) -> bool:
        """Whether the protocol measures the initial overlap on the real meshes."""
        return self.max_initial_depth is not None or self.max_initial_volume is not None

    def success_test(self) -> dict:
        """Which success test this config is: {"preset", "version", "changes"}.

        preset: the SIM_PRESETS entry it differs least from; changes: the fields that
        differ from it (JSON-ready values). Figures are comparable only between configs
        whose success_test() is equal (`check_same_success_test`).
        """
        best, best_changes = None, None
        for name, preset in SIM_PRESETS.items():
            changes = {f.name: _jsonable(getattr(self, f.name)) for f in dataclasses.fields(self)
                       if getattr(self, f.name) != getattr(preset, f.name)}
            if best_changes is None or len(changes) < len(best_changes):
                best, best_changes = name, changes
        return {"preset": best, "version": SUCCESS_TEST_VERSION, "changes": best_changes}

    def label(self) -> str:
        """A short name of the success test, e.g. "headline" or "paper, friction=0.3"."""
        test = self.success_test()
        changes = ", ".join(f"{k}={v}" for k, v in test["changes"].items())
        return f"{test['preset']}, {changes}" if changes else test["preset"]


def _jsonable(value):
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    return value


# The fields of the protocol (the rest describe the scene): from max_initial_depth on.
_FIELD_NAMES = [f.name for f in dataclasses.fields(SimConfig)]
PROTOCOL_FIELDS = tuple(_FIELD_NAMES[_FIELD_NAMES.index("max_initial_depth"):])

# Raised whenever the protocol's code changes what a config's verdicts mean.
SUCCESS_TEST_VERSION = 2


def check_same_success_test(a: dict, b: dict, what_a: str, what_b: str) -> None:
    """Refuse to compare figures judged by different success tests (`SimConfig.success_test()`)."""
    if a != b:
        raise InputError(
            f"{what_a} was judged by success test {_describe(a)} but {what_b} by {_describe(b)}; "
            "figures from different success tests cannot be compared"
        )


def _describe(test: dict | None) -> str:
    if not test:
        return "an unrecorded one"
    changes = ", ".join(f"{k}={v}" for k, v in (test.get("changes") or {}).items())
    return f"{test.get('preset')!r} v{test.get('version')}" + (f" ({changes})" if changes else "")


def with_rules(config: SimConfig, preset: str) -> SimConfig:
    """`config` with every protocol field of a preset (`PROTOCOL_FIELDS`) in place of its
    own, its scene (friction, mass, timestep...) kept."""
    target = SimConfig.preset(preset)
    return config.replace(**{name: getattr(target, name) for name in PROTOCOL_FIELDS})


def paper_reading(config: SimConfig) -> SimConfig:
    """`config` judged by the paper preset's rules, its scene kept: the lenient figure
    reported beside the headline."""
    return with_rules(config, "paper")


SIM_PRESETS = {
    # held in six gravity directions, a 2 g shake with turns, two fingers, bounded motion,
    # initial penetration bounded on the real meshes
    "headline": SimConfig(),
    # the paper's STAR Methods read literally: gravity along -z only, an 0.8 g shake along
    # x, y and z, any contact holds, no initial-penetration check
    "paper": SimConfig(
        max_initial_depth=None, max_initial_volume=None, max_initial_penetration=None,
        gravity_directions=((0.0, 0.0, -1.0),), shake_amplitude=0.008, shake_rotation=0.0, shake_frequency=5.0,
        min_fingers=0, max_displacement=0.03, max_rotation=None,
    ),
}
