"""GraspSimulator: judge grasps of one hand on one object in MuJoCo."""

from __future__ import annotations

import numpy as np

from nicag.errors import InputError
from nicag.sim.config import SimConfig
from nicag.sim.protocol import Protocol, quiet_mujoco
from nicag.sim.result import GraspResult
from nicag.sim.scene import build_scene


def grasp_arrays(grasps, dof: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (N, 3), q (N, 4), theta (N, dof)) float64 arrays from a Grasp of any batch shape."""
    from nicag.grasp import Grasp

    if not isinstance(grasps, Grasp):
        raise InputError(f"expected a nicag.Grasp, got {type(grasps).__name__}")
    if grasps.dof != dof:
        raise InputError(f"the grasps have {grasps.dof} joint angles but the hand has {dof}")
    t, q, theta = (x.detach().cpu().double().reshape(-1, x.shape[-1]).numpy()
                   for x in (grasps.t, grasps.q, grasps.theta))
    return t, q, theta


class GraspSimulator:
    """The paper's success test for grasps of `hand` on `obj`.

    hand: a Hand, HandSpec or registered name. obj: a trimesh.Trimesh or anything with
    `.mesh` (a nicag GraspObject, whose convex parts become its collision geometry).
    Grasps are in the object's frame. The scene is compiled once here and reset for
    every grasp.
    """

    def __init__(self, hand, obj, config: SimConfig | None = None):
        from nicag.hand import load_hand

        self.hand = load_hand(hand)
        self.object = obj
        self.config = config or SimConfig()
        if not isinstance(self.config, SimConfig):
            raise InputError(f"config must be a SimConfig, got {type(self.config).__name__}")
        self.scene = build_scene(self.hand, obj, self.config)
        self._protocol = Protocol(self.scene)

    def evaluate(self, grasps, progress: bool = False) -> list[GraspResult]:
        """One GraspResult per grasp (a single grasp gives a list of one), in order.

        progress: show a progress bar with rate and ETA.
        """
        t, q, theta = grasp_arrays(grasps, self.hand.spec.dof)
        indices = range(len(t))
        if progress:
            from tqdm import tqdm

            indices = tqdm(indices, total=len(t), unit="grasp", desc="simulating")
        with quiet_mujoco():
            return [self._protocol.run(t[k], q[k], theta[k]) for k in indices]

    def evaluate_one(self, t, q, theta) -> GraspResult:
        """The result for one grasp given as arrays: t (3,), q (4,) w-x-y-z, theta (dof,)."""
        theta = self.hand.check_theta(theta)
        t, q = np.asarray(t, dtype=np.float64), np.asarray(q, dtype=np.float64)
        if t.shape != (3,) or q.shape != (4,) or theta.shape != (self.hand.spec.dof,):
            raise InputError("evaluate_one needs t (3,), q (4,) and theta (dof,)")
        if not (np.isfinite(t).all() and np.isfinite(q).all()) or np.linalg.norm(q) < 1e-8:
            raise InputError("t and q must be finite and q non-zero")
        with quiet_mujoco():
            return self._protocol.run(t, q, theta)
