"""SimConfig: every number of the grasp simulation, scene and protocol, in one place."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from nicag._fields import replace_checked
from nicag.errors import InputError


@dataclass(frozen=True)
class SimConfig:
    """Numbers of the MuJoCo scene and of the four-step success protocol.

    Lengths in metres, times in seconds, angles in radians. docs/simulation.md explains
    each one; the defaults are the ones the tests and benchmarks were tuned with.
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
    # deeper hand-object overlap at the grasp pose is rejected before simulating; None lets
    # the physics resolve it, as the paper's protocol does (generated grasps are judged so)
    max_initial_penetration: float | None = 0.01
    # pre-grasps tried in order, (wrist backoff along the approach in m, finger opening
    # from the grasp (0) to the hand's open pre-grasp (1)); the first whose approach
    # touches nothing is used, the grasp pose itself when none is clear
    pregrasp_candidates: tuple = ((0.06, 1.0), (0.06, 0.5), (0.0, 1.0), (0.0, 0.5), (0.0, 0.25))
    approach_checks: int = 4  # poses checked for contact along each candidate's approach
    approach_time: float = 0.15
    close_time: float = 0.15  # joint targets ramp from the pre-grasp to the grasp over this time
    squeeze: float = 0.1  # targets driven past the grasp by this fraction of each joint's range
    settle_time: float = 0.3  # longest wait for the closed hand (and later the lifted object) to settle
    settle_speed: float = 0.05  # rad/s (m/s) of the hand joints, and m/s of the object: settled below this
    gravity_time: float = 0.5  # longest wait with gravity on
    min_gravity_time: float = 0.1  # shortest: the object starts at rest, so it must get time to fall
    shake_amplitude: float = 0.008  # wrist translation, each axis in turn
    shake_frequency: float = 5.0  # Hz
    shake_periods: int = 1  # full sine periods per axis
    max_displacement: float = 0.03  # object moved further relative to the hand: not held
    max_speed: float = 500.0  # m/s or rad/s anywhere: the simulation has blown up
    control_every: int = 5  # physics steps between control updates and checks

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if value is None or isinstance(value, bool) or field.name in ("pregrasp_candidates", "collision",
                                                                          "contact_impedance"):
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
        if int(self.control_every) < 1 or int(self.solver_iterations) < 1:
            raise InputError("SimConfig.control_every and solver_iterations must be at least 1")

    def replace(self, **changes) -> "SimConfig":
        """A copy with some fields changed (unknown names are refused)."""
        return replace_checked(self, **changes)
