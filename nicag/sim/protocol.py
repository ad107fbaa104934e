"""The success protocol, run on one grasp in a compiled scene.

0. place: hand at the grasp pose, kinematically. An initial overlap with the object
   beyond the config's bounds rejects the grasp: on the real meshes
   (`max_initial_depth`, `max_initial_volume`, through the simulator's overlap
   callable) and on MuJoCo's collision geometry (`max_initial_penetration`).
1. close: object held still, no gravity; the hand starts at a pre-grasp, moves in
   along its approach direction, closes to the grasp's joints driven `squeeze`
   further, and waits until it settles. The pre-grasp is the first of
   `pregrasp_candidates` (wrist backed off, fingers opened part of the way from the
   grasp toward the hand's open pre-grasp) whose approach touches nothing; the grasp
   pose itself is the last resort. The closed, settled state is saved.
For each of `gravity_directions`, from that saved state:
2. gravity: the object is let go and gravity acts on it along the direction; the
   fingers keep pushing.
3. shake: the wrist oscillates along x, y and z of the object frame in turn, each time
   also turning about the same axis through the object's centre.
   The direction holds when, at the end, at least `min_fingers` fingers touch the
   object, and it has moved less than `max_displacement` and turned less than
   `max_rotation` relative to the hand since step 1 ended.
Success: every direction holds.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager

import mujoco
import numpy as np

from nicag.sim import result as R
from nicag.sim.result import GraspResult
from nicag.sim.hand_model import closing_direction
from nicag.sim.scene import GraspScene


@contextmanager
def quiet_mujoco():
    """Keep MuJoCo's instability warnings off stderr: a blown-up grasp is a result
    (reason UNSTABLE, read from data.warning), not a message."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def approach_direction(hand) -> np.ndarray:
    """Unit vector in the hand base frame along which the hand moves onto an object:
    `Hand.approach`, the hand's checked `palm_normal` metadata when given, else the
    direction from its palm to its closed fingertips."""
    return np.array(hand.approach, dtype=np.float64)


def _rotation(quat: np.ndarray) -> np.ndarray:
    matrix = np.zeros(9)
    mujoco.mju_quat2Mat(matrix, quat)
    return matrix.reshape(3, 3)


class _Ended(Exception):
    """Raised inside a run when the verdict is known before the last step."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class Protocol:
    """Runs the protocol on grasps in one scene (reset between grasps, never recompiled)."""

    def __init__(self, scene: GraspScene):
        self.scene = scene
        self.config = scene.config
        spec = scene.hand.spec
        self.approach = approach_direction(scene.hand)
        self.pregrasp = spec.couple(spec.pregrasp)
        span = np.where(np.isfinite(spec.upper - spec.lower), spec.upper - spec.lower, math.pi)
        self.push = self.config.squeeze * span * closing_direction(spec)
        self._every = int(self.config.control_every)
        self._dt = scene.model.opt.timestep * self._every  # seconds per control update
        self._link_finger = scene.hand.link_fingers
        self._sim_time = 0.0
        self._phase = R.PLACE
        self._reference, self._reference_rotation = np.zeros(3), np.eye(3)
        self._displacement = self._rotation = 0.0

    # ---- one grasp ---------------------------------------------------------------------
    def run(self, position, quat, theta, overlap=None, stop_at_failure: bool = False) -> GraspResult:
        """Judge one grasp: wrist position (3,), quaternion w-x-y-z (4,), joints (dof,).

        overlap: a callable (position, quat, theta) -> (depth m, volume m^3) on the real
        meshes, needed when the config bounds them. stop_at_failure: stop at the first
        direction that fails (same verdict, fewer directions tried).
        """
        start = time.perf_counter()
        s, cfg = self.scene, self.config
        position = np.asarray(position, dtype=np.float64)
        quat = np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat)
        theta = s.hand.spec.couple(np.asarray(theta, dtype=np.float64))
        self._sim_time, self._displacement, self._rotation = 0.0, 0.0, 0.0
        self._failed_phase = None
        backoff = opening = depth = volume = 0.0
        reasons: list[str] = []
        penetration = self._place(position, quat, theta)
        try:
            # MuJoCo's geometry contains the real meshes (each convex part holds its piece of
            # the object, each hand geom is the URDF's shape or its hull): no overlap there, none here
            if cfg.needs_overlap and penetration > 0:
                if overlap is None:
                    raise RuntimeError("this SimConfig bounds the initial overlap: pass an overlap callable")
                depth, volume = (float(v) for v in overlap(position, quat, theta))
            if ((cfg.max_initial_penetration is not None and penetration > cfg.max_initial_penetration)
                    or (cfg.max_initial_depth is not None and depth > cfg.max_initial_depth)
                    or (cfg.max_initial_volume is not None and volume > cfg.max_initial_volume)):
                raise _Ended(R.INITIAL_PENETRATION)
            backoff, opening, fingers = self._pregrasp(position, quat, theta)
            self._close(position, quat, theta, backoff, fingers)
            closed = self._save()
            for direction in cfg.gravity_directions:
                reasons.append(self._hold(closed, position, quat, np.asarray(direction)))
                if stop_at_failure and reasons[-1]:
                    break
            reason = next((r for r in reasons if r), "")
        except _Ended as ended:
            reason = ended.reason
        s.hold_object(False)
        count, links = self._contacts() if reason != R.UNSTABLE else (0, ())
        return GraspResult(
            success=reason == "", reason=reason, phase=R.DONE if reason == "" else self._failed_phase or self._phase,
            object_displacement=self._displacement, contacts=count, touching_links=links,
            initial_penetration=penetration, backoff=backoff, opening=opening, sim_time=self._sim_time,
            wall_time=time.perf_counter() - start, directions_held=sum(r == "" for r in reasons),
            direction_reasons=tuple(reasons), object_rotation=self._rotation,
            touching_fingers=len(self._fingers(links)), initial_depth=depth, initial_volume=volume,
        )

    # ---- the steps -----------------------------------------------------------------------
    def _place(self, position, quat, theta) -> float:
        """0. The hand at the grasp pose, kinematically: metres of hand-object overlap."""
        self._phase = R.PLACE
        self.scene.reset()
        self.scene.place(position, quat, theta)
        _, dist = self.scene.hand_object_contacts()
        return max(0.0, -float(dist.min(initial=0.0)))

    def _pregrasp(self, position, quat, theta) -> tuple[float, float, np.ndarray]:
        """(backoff, opening, joints) of the first candidate whose approach touches nothing."""
        direction = _rotation(quat) @ self.approach
        checks = max(1, int(self.config.approach_checks))
        for backoff, opening in self.config.pregrasp_candidates:
            fingers = theta + opening * (self.pregrasp - theta)
            steps = checks if backoff > 0 else 0
            if not any(self.scene.hand_touches_object(position - backoff * (1 - k / max(steps, 1)) * direction,
                                                      quat, fingers) for k in range(steps + 1)):
                return backoff, opening, fingers
        return 0.0, 0.0, theta

    def _close(self, position, quat, theta, backoff: float, fingers: np.ndarray) -> None:
        """1. Object held still, no gravity: approach from the pre-grasp, close, settle."""
        self._phase = R.CLOSE
        s, cfg, d = self.scene, self.config, self.scene.data
        start = position - backoff * (_rotation(quat) @ self.approach)
        s.reset()
        s.place(start, quat, fingers)
        s.hold_object(True)
        if backoff > 0:
            for fraction in self._ramp(cfg.approach_time):
                d.mocap_pos[s.mocap] = start + fraction * (position - start)
                self._step()
        d.mocap_pos[s.mocap] = position
        opened, target = fingers[s.actuated], (theta + self.push)[s.actuated]
        for fraction in self._ramp(cfg.close_time):
            d.ctrl[:] = opened + fraction * (target - opened)
            self._step()
        for _ in range(self._updates(cfg.settle_time)):
            self._step()
            if self._hand_speed() < cfg.settle_speed:
                break
        mujoco.mj_forward(s.model, d)
        if not self._contacts()[0]:
            raise _Ended(R.NO_CONTACT)
        self._reference, self._reference_rotation = s.object_pose_in_hand()

    def _save(self) -> np.ndarray:
        """The closed, settled state (every direction starts from it)."""
        s = self.scene
        state = np.empty(mujoco.mj_stateSize(s.model, _STATE))
        mujoco.mj_getState(s.model, s.data, state, _STATE)
        self._closed_time = self._sim_time
        return state

    def _hold(self, closed: np.ndarray, position, quat, direction: np.ndarray) -> str:
        """Steps 2 and 3 along one gravity direction from the closed state: "" if held, else why."""
        s = self.scene
        mujoco.mj_setState(s.model, s.data, closed, _STATE)
        mujoco.mj_forward(s.model, s.data)
        try:
            self._lift(direction)
            self._shake(position, quat)
            reason = self._verdict()
            if reason and self._failed_phase is None:
                self._failed_phase = R.DONE
            return reason
        except _Ended as ended:
            if ended.reason == R.UNSTABLE:
                raise
            return ended.reason
        finally:
            if self._failed_phase is None and self._phase != R.DONE:
                self._failed_phase = self._phase

    def _lift(self, direction: np.ndarray) -> None:
        """2. The object let go under gravity along `direction`; the fingers keep their targets."""
        self._phase = R.LIFT
        s, cfg = self.scene, self.config
        s.hold_object(False)
        s.model.opt.gravity[:] = cfg.gravity * direction
        at_least = self._updates(cfg.min_gravity_time)  # the object starts at rest: let it move first
        for k in range(1, self._updates(cfg.gravity_time) + 1):
            self._step()
            self._check_held()
            if k >= at_least and self._object_speed() < cfg.settle_speed:
                break

    def _shake(self, position, quat) -> None:
        """3. The wrist oscillates along the object frame's x, y and z in turn, turning about
        the same axis through the object's centre as it goes."""
        self._phase = R.SHAKE
        s, cfg = self.scene, self.config
        d = s.data
        omega = 2 * math.pi * cfg.shake_frequency
        updates = self._updates(cfg.shake_periods / cfg.shake_frequency)
        centre = d.xipos[s.object_body].copy()  # the object's centre of mass
        arm = position - centre
        turned = np.zeros(4)
        for axis in range(3):
            for k in range(1, updates + 1):
                wave = math.sin(omega * k * self._dt)
                offset = np.zeros(3)
                offset[axis] = cfg.shake_amplitude * wave
                if cfg.shake_rotation > 0:
                    turn = np.zeros(4)
                    half = 0.5 * cfg.shake_rotation * wave
                    turn[0], turn[1 + axis] = math.cos(half), math.sin(half)
                    mujoco.mju_mulQuat(turned, turn, quat)
                    d.mocap_quat[s.mocap] = turned
                    d.mocap_pos[s.mocap] = centre + _rotation(turn) @ arm + offset
                else:
                    d.mocap_pos[s.mocap] = position + offset
                self._step()
                self._check_held()
        d.mocap_pos[s.mocap] = position
        d.mocap_quat[s.mocap] = quat

    def _verdict(self) -> str:
        """"" if the object has not moved or turned too far and enough fingers touch it."""
        self._phase = R.DONE
        self._check_held()
        count, links = self._contacts()
        if not count:
            return R.DROPPED
        if len(self._fingers(links)) < self.config.min_fingers:
            return R.TOO_FEW_FINGERS
        return ""

    # ---- helpers -----------------------------------------------------------------------
    def _updates(self, seconds: float) -> int:
        return max(1, round(seconds / self._dt)) if seconds > 0 else 0

    def _ramp(self, seconds: float):
        """Fractions 1/n .. 1 over the control updates of `seconds` (just 1.0 for zero time)."""
        n = self._updates(seconds)
        return [k / n for k in range(1, n + 1)] if n else [1.0]

    def _step(self) -> None:
        """Advance one control update; a blown-up state ends the run as UNSTABLE."""
        s = self.scene
        mujoco.mj_step(s.model, s.data, nstep=self._every)
        self._sim_time += self._dt
        d = s.data
        warned = any(d.warning[w].number for w in _INSTABILITY_WARNINGS)
        speed = np.abs(d.qvel).max(initial=0.0)
        if warned or not (np.isfinite(speed) and speed < self.config.max_speed and np.isfinite(d.qpos).all()):
            raise _Ended(R.UNSTABLE)

    def _check_held(self) -> None:
        """End the direction once the object has moved or turned too far relative to the hand."""
        position, rotation = self.scene.object_pose_in_hand()
        moved = float(np.linalg.norm(position - self._reference))
        cosine = (np.trace(self._reference_rotation.T @ rotation) - 1) / 2
        turned = float(math.acos(min(1.0, max(-1.0, cosine))))
        self._displacement = max(self._displacement, moved)
        self._rotation = max(self._rotation, turned)
        limit = self.config.max_rotation
        if moved > self.config.max_displacement or (limit is not None and turned > limit):
            raise _Ended(R.SLIPPED if self._contacts()[0] else R.DROPPED)

    def _fingers(self, links) -> set:
        """The distinct fingers among hand links."""
        return {self._link_finger.get(link) for link in links} - {None}

    def _contacts(self) -> tuple[int, tuple[str, ...]]:
        geoms, _ = self.scene.hand_object_contacts()
        return len(geoms), tuple(sorted({self.scene.geom_link(g) for g in geoms}))

    def _hand_speed(self) -> float:
        return float(np.abs(self.scene.data.qvel[self.scene.hand_dofs]).max(initial=0.0))

    def _object_speed(self) -> float:
        dof = self.scene.object_dof
        return float(np.linalg.norm(self.scene.data.qvel[dof:dof + 3]))


_STATE = mujoco.mjtState.mjSTATE_INTEGRATION

_INSTABILITY_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                         mujoco.mjtWarning.mjWARN_BADQVEL)
