"""SimConfig: every number of the grasp simulation, scene and protocol, in one place."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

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
    elliptic_cones: bool = True  # exact friction cones: a held object does not creep out
    impratio: float = 10.0  # friction constraints stiffer than normal ones, against slip
    friction: float = 0.9  # sliding friction of hand and object geoms
    torsional_friction: float = 0.005  # m; contact patch radius for twisting
    rolling_friction: float = 0.0001  # m
    condim: int = 4  # normal + 2 tangential + torsional
    density: float = 500.0  # kg/m^3, used when the object does not say its mass
    object_mass: float | None = None  # kg; overrides object.mass and density
    gravity: float = 9.81  # m/s^2, along -z of the object (world) frame
    servo_error: float = 0.1  # a finger servo reaches its effort limit at this fraction of its range
    servo_bandwidth: float = 20.0  # Hz; armature is raised so no servo rings faster than this
    default_effort: float = 1.0  # N m (N) for joints whose URDF gives no effort limit
    weld_timeconst: float = 0.01  # s; stiffness of the wrist's weld to its mocap target
    # ---- protocol ------------------------------------------------------------------
    max_initial_penetration: float = 0.01  # deeper hand-object overlap at the grasp pose: rejected
    backoff: float = 0.06  # pre-grasp: wrist this far back along the approach direction
    approach_time: float = 0.15
    close_time: float = 0.25  # joint targets ramp from the pre-grasp to the grasp over this time
    squeeze: float = 0.1  # targets driven past the grasp by this fraction of each joint's range
    settle_time: float = 0.3  # longest wait for the closed hand (and later the lifted object) to settle
    settle_speed: float = 0.02  # rad/s (m/s) of the hand joints, and m/s of the object: settled below this
    gravity_time: float = 0.5  # longest wait with gravity on
    shake_amplitude: float = 0.01  # wrist translation, each axis in turn
    shake_frequency: float = 4.0  # Hz
    shake_periods: int = 1  # full sine periods per axis
    max_displacement: float = 0.03  # object moved further relative to the hand: not held
    max_speed: float = 50.0  # m/s or rad/s anywhere: the simulation has gone unstable
    control_every: int = 5  # physics steps between control updates and checks

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if value is None or isinstance(value, bool):
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"SimConfig.{field.name} must be a finite number, got {value!r}")
            if value < 0:
                raise InputError(f"SimConfig.{field.name} must not be negative, got {value!r}")
        for name in ("timestep", "servo_error", "servo_bandwidth", "weld_timeconst", "density", "shake_frequency"):
            if getattr(self, name) <= 0:
                raise InputError(f"SimConfig.{name} must be positive, got {getattr(self, name)!r}")
        if self.condim not in (1, 3, 4, 6):
            raise InputError(f"SimConfig.condim must be 1, 3, 4 or 6, got {self.condim!r}")
        if self.object_mass is not None and self.object_mass <= 0:
            raise InputError(f"SimConfig.object_mass must be positive, got {self.object_mass!r}")
        if int(self.control_every) < 1 or int(self.solver_iterations) < 1:
            raise InputError("SimConfig.control_every and solver_iterations must be at least 1")

    def replace(self, **changes) -> "SimConfig":
        """A copy with some fields changed (unknown names are refused)."""
        valid = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - valid)
        if unknown:
            raise InputError(f"unknown SimConfig field(s) {', '.join(unknown)}")
        return dataclasses.replace(self, **changes)
