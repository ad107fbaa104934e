"""The MuJoCo scene of one hand and one object, compiled once and reset per grasp.

`hand_model` builds the hand from its URDF (servos, couplings, contact exclusions, the
wrist), `object_body` the object (convex parts, mass); docs/simulation.md has the numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from nicag.sim.config import SimConfig
from nicag.sim.hand_model import WRIST_TARGET, hand_spec
from nicag.sim.object_body import OBJECT_BODY, OBJECT_HOLD, add_object

if TYPE_CHECKING:
    from nicag.hand import Hand


@dataclass
class GraspScene:
    """A compiled hand-object model, its data, and the indices the protocol needs."""

    hand: Hand
    config: SimConfig
    model: mujoco.MjModel
    data: mujoco.MjData
    root_link: str
    joint_qpos: np.ndarray  # qpos address of each joint, theta order
    joint_dof: np.ndarray  # dof address of each joint, theta order
    actuated: np.ndarray  # theta index of each actuator, actuator order
    hand_bodies: np.ndarray
    hand_geoms: np.ndarray
    object_geoms: np.ndarray

    @cached_property
    def root_body(self) -> int:
        """Body id of the hand's root link."""
        return self.model.body(self.root_link).id

    def _free_joint(self, body: int, addresses) -> int:
        """The qpos or dof address (per `addresses`) of the free joint of `body`."""
        return int(addresses[self.model.body_jntadr[body]])

    @cached_property
    def root_qpos(self) -> int:
        """qpos address of the root link's free joint (position, then quaternion)."""
        return self._free_joint(self.root_body, self.model.jnt_qposadr)

    @cached_property
    def root_dof(self) -> int:
        """dof address of the root link's free joint."""
        return self._free_joint(self.root_body, self.model.jnt_dofadr)

    @cached_property
    def mocap(self) -> int:
        """Mocap index of the wrist target."""
        return int(self.model.body_mocapid[self.model.body(WRIST_TARGET).id])

    @cached_property
    def object_body(self) -> int:
        """Body id of the object."""
        return self.model.body(OBJECT_BODY).id

    @cached_property
    def object_hold(self) -> int:
        """Equality id of the weld that holds the object still."""
        return self.model.equality(OBJECT_HOLD).id

    def hold_object(self, held: bool) -> None:
        """Weld the object to its starting pose, the origin (held), or let it go."""
        self.data.eq_active[self.object_hold] = 1 if held else 0

    @cached_property
    def object_qpos(self) -> int:
        """qpos address of the object's free joint."""
        return self._free_joint(self.object_body, self.model.jnt_qposadr)

    @cached_property
    def object_dof(self) -> int:
        """dof address of the object's free joint (linear velocity first)."""
        return self._free_joint(self.object_body, self.model.jnt_dofadr)

    @cached_property
    def hand_dofs(self) -> np.ndarray:
        """Dof addresses of the hand's joints (not its free root joint)."""
        return np.sort(self.joint_dof)

    @cached_property
    def _is_hand_geom(self) -> np.ndarray:
        mask = np.zeros(self.model.ngeom, dtype=bool)
        mask[self.hand_geoms] = True
        return mask

    @cached_property
    def _is_object_geom(self) -> np.ndarray:
        mask = np.zeros(self.model.ngeom, dtype=bool)
        mask[self.object_geoms] = True
        return mask

    def reset(self) -> None:
        """Back to the compiled state: zero velocities, no warnings, gravity off."""
        mujoco.mj_resetData(self.model, self.data)
        self.model.opt.gravity[:] = 0.0
        self.hold_object(False)

    def place(self, position, quat, theta) -> None:
        """Put the wrist (and its target) at a pose and the joints at theta, at rest."""
        d = self.data
        d.qpos[self.root_qpos:self.root_qpos + 3] = position
        d.qpos[self.root_qpos + 3:self.root_qpos + 7] = quat
        d.mocap_pos[self.mocap] = position
        d.mocap_quat[self.mocap] = quat
        d.qpos[self.joint_qpos] = theta
        d.ctrl[:] = np.asarray(theta)[self.actuated]
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.model, d)

    def hand_touches_object(self, position, quat, theta) -> bool:
        """Whether the hand posed so (kinematics only, nothing else changes) touches the object."""
        d = self.data
        d.qpos[self.root_qpos:self.root_qpos + 3] = position
        d.qpos[self.root_qpos + 3:self.root_qpos + 7] = quat
        d.qpos[self.joint_qpos] = theta
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        return len(self.hand_object_contacts()[0]) > 0

    def hand_object_contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """(hand geom id, signed distance) of every active hand-object contact."""
        n = self.data.ncon
        if n == 0:
            return np.zeros(0, dtype=int), np.zeros(0)
        geoms = self.data.contact.geom[:n]
        dist = self.data.contact.dist[:n]
        first_hand = self._is_hand_geom[geoms[:, 0]] & self._is_object_geom[geoms[:, 1]]
        second_hand = self._is_object_geom[geoms[:, 0]] & self._is_hand_geom[geoms[:, 1]]
        keep = first_hand | second_hand
        hand_geom = np.where(first_hand, geoms[:, 0], geoms[:, 1])
        return hand_geom[keep], dist[keep]

    def geom_link(self, geom: int) -> str:
        """The URDF link (MuJoCo body) a geom belongs to."""
        return self.model.body(int(self.model.geom_bodyid[geom])).name

    def object_pose_in_hand(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, 3x3 rotation) of the object body in the root-link frame."""
        d = self.data
        r_hand = d.xmat[self.root_body].reshape(3, 3)
        r_obj = d.xmat[self.object_body].reshape(3, 3)
        position = r_hand.T @ (d.xpos[self.object_body] - d.xpos[self.root_body])
        return position, r_hand.T @ r_obj


def build_scene(hand, obj, config: SimConfig | None = None) -> GraspScene:
    """Compile the scene of `hand` (a Hand, HandSpec or name) grasping `obj`."""
    from nicag.hand import load_hand

    hand = load_hand(hand)
    config = config or SimConfig()
    spec = hand_spec(hand, config)
    add_object(spec, obj, config)
    model = spec.compile()
    spec_hand = hand.spec
    joints = [model.joint(name) for name in spec_hand.joint_names]
    followers = {c.follower for c in spec_hand.couplings}
    actuated = np.array([k for k, j in enumerate(spec_hand.joint_names) if j not in followers], dtype=int)
    if [int(model.actuator_trnid[a, 0]) for a in range(model.nu)] != [joints[k].id for k in actuated]:
        raise RuntimeError("MuJoCo reordered the hand's servos")  # ctrl is written in free-joint order
    object_body = model.body(OBJECT_BODY).id
    mocap_body = model.body(WRIST_TARGET).id
    hand_bodies = np.array([b for b in range(1, model.nbody) if b not in (object_body, mocap_body)], dtype=int)
    geom_body = model.geom_bodyid
    return GraspScene(
        hand=hand,
        config=config,
        model=model,
        data=mujoco.MjData(model),
        root_link=hand.urdf_info.root_link,
        joint_qpos=np.array([int(j.qposadr[0]) for j in joints], dtype=int),
        joint_dof=np.array([int(j.dofadr[0]) for j in joints], dtype=int),
        actuated=actuated,
        hand_bodies=hand_bodies,
        hand_geoms=np.flatnonzero(np.isin(geom_body, hand_bodies)),
        object_geoms=np.flatnonzero(geom_body == object_body),
    )
