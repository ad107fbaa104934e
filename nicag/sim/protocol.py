"""The four-step success protocol of the paper, run on one grasp in a compiled scene.

0. place: hand at the grasp pose, kinematically; overlap deeper than
   max_initial_penetration rejects the grasp (None: no check, the paper's protocol).
1. close: object held still, no gravity; the hand starts at a pre-grasp, moves in
   along its approach direction, closes to the grasp's joints driven `squeeze`
   further, and waits until it settles. The pre-grasp is the first of
   `pregrasp_candidates` (wrist backed off, fingers opened part of the way from the
   grasp toward the hand's open pre-grasp) whose approach touches nothing; the grasp
   pose itself is the last resort.
2. gravity: the object is let go and gravity acts on it; the fingers keep pushing.
3. shake: the wrist oscillates along x, y and z of the world in turn.
Success: the object still touches the hand and moved less than max_displacement
relative to it since step 1 ended.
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
    """Unit vector in the hand base frame along which the hand moves onto an object.

    The hand's `palm_normal` metadata when given; otherwise the mean motion of the
    fingertips from the pre-grasp to the closed configuration; +z as a last resort.
    """
    normal = hand.spec.metadata.get("palm_normal")
    if normal is not None:
        vector = np.asarray(normal, dtype=np.float64)
    else:
        import torch

        vector = np.zeros(3)
        if hand.spec.fingertip_links:
            kin = hand.kinematics(dtype=torch.float64)
            with torch.no_grad():
                open_ = kin.fingertips(torch.tensor(hand.spec.pregrasp)).numpy()
                closed = kin.fingertips(torch.tensor(hand.spec.closed)).numpy()
            vector = (closed - open_).mean(0)
    norm = float(np.linalg.norm(vector))
    return vector / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])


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
        self._sim_time = 0.0
        self._phase = R.PLACE
        self._reference = np.zeros(3)
        self._displacement = 0.0

    # ---- one grasp ---------------------------------------------------------------------
    def run(self, position, quat, theta) -> GraspResult:
        """Judge one grasp: wrist position (3,), quaternion w-x-y-z (4,), joints (dof,)."""
        start = time.perf_counter()
        s = self.scene
        position = np.asarray(position, dtype=np.float64)
        quat = np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat)
        theta = s.hand.spec.couple(np.asarray(theta, dtype=np.float64))
        self._sim_time, self._displacement = 0.0, 0.0
        backoff = opening = 0.0
        penetration = self._place(position, quat, theta)
        try:
            limit = self.config.max_initial_penetration
            if limit is not None and penetration > limit:
                raise _Ended(R.INITIAL_PENETRATION)
            backoff, opening, fingers = self._pregrasp(position, quat, theta)
            self._close(position, quat, theta, backoff, fingers)
            self._lift()
            self._shake(position)
            reason = self._verdict()
        except _Ended as ended:
            reason = ended.reason
        s.hold_object(False)
        count, links = self._contacts() if reason != R.UNSTABLE else (0, ())
        return GraspResult(
            success=reason == "", reason=reason, phase=R.DONE if reason == "" else self._phase,
            object_displacement=self._displacement, contacts=count, touching_links=links,
            initial_penetration=penetration, backoff=backoff, opening=opening, sim_time=self._sim_time,
            wall_time=time.perf_counter() - start,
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
        self._reference = s.object_pose_in_hand()[0]

    def _lift(self) -> None:
        """2. The object let go under gravity; the fingers keep their targets."""
        self._phase = R.LIFT
        s, cfg = self.scene, self.config
        s.hold_object(False)
        s.model.opt.gravity[:] = (0.0, 0.0, -cfg.gravity)
        at_least = self._updates(cfg.min_gravity_time)  # the object starts at rest: let it move first
        for k in range(1, self._updates(cfg.gravity_time) + 1):
            self._step()
            self._check_held()
            if k >= at_least and self._object_speed() < cfg.settle_speed:
                break

    def _shake(self, position) -> None:
        """3. The wrist oscillates along the world's x, y and z in turn."""
        self._phase = R.SHAKE
        s, cfg = self.scene, self.config
        omega = 2 * math.pi * cfg.shake_frequency
        updates = self._updates(cfg.shake_periods / cfg.shake_frequency)
        for axis in range(3):
            for k in range(1, updates + 1):
                offset = np.zeros(3)
                offset[axis] = cfg.shake_amplitude * math.sin(omega * k * self._dt)
                s.data.mocap_pos[s.mocap] = position + offset
                self._step()
                self._check_held()
        s.data.mocap_pos[s.mocap] = position

    def _verdict(self) -> str:
        """Success ("") if the object still touches the hand and has not moved too far."""
        self._phase = R.DONE
        self._check_held()
        return "" if self._contacts()[0] else R.DROPPED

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
        """End the run once the object has moved max_displacement relative to the hand."""
        self._displacement = float(np.linalg.norm(self.scene.object_pose_in_hand()[0] - self._reference))
        if self._displacement > self.config.max_displacement:
            raise _Ended(R.SLIPPED if self._contacts()[0] else R.DROPPED)

    def _contacts(self) -> tuple[int, tuple[str, ...]]:
        geoms, _ = self.scene.hand_object_contacts()
        return len(geoms), tuple(sorted({self.scene.geom_link(g) for g in geoms}))

    def _hand_speed(self) -> float:
        return float(np.abs(self.scene.data.qvel[self.scene.hand_dofs]).max(initial=0.0))

    def _object_speed(self) -> float:
        dof = self.scene.object_dof
        return float(np.linalg.norm(self.scene.data.qvel[dof:dof + 3]))


_INSTABILITY_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                         mujoco.mjtWarning.mjWARN_BADQVEL)
