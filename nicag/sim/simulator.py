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
    """The success test for grasps of `hand` on `obj`.

    hand: a Hand, HandSpec or registered name. obj: a trimesh.Trimesh or anything with
    `.mesh` (a nicag GraspObject, whose convex parts become its collision geometry).
    config: a SimConfig (default: the headline test) or a preset name ("headline",
    "paper"). Grasps are in the object's frame. The scene is compiled once here and reset
    for every grasp. When the config bounds the initial overlap on the real meshes, the
    object must be closed (checked here); contact: a ContactEvaluator of the same hand and
    object to measure it with (one is built when first needed otherwise).
    """

    def __init__(self, hand, obj, config: SimConfig | None = None, contact=None):
        from nicag.hand import load_hand

        self.hand = load_hand(hand)
        self.object = obj
        self.config = SimConfig.preset(config) if isinstance(config, str) else config or SimConfig()
        if not isinstance(self.config, SimConfig):
            raise InputError(f"config must be a SimConfig or a preset name, got {type(self.config).__name__}")
        self.scene = build_scene(self.hand, obj, self.config)
        self._protocol = Protocol(self.scene)
        self._contact = contact
        if self.config.needs_overlap and contact is None:
            from nicag.contact import surface_of
            from nicag.sim.object_body import object_mesh

            surface_of(object_mesh(obj), "object mesh")  # an open mesh is refused now, not mid-run
        self._overlap = self._measure_overlap if self.config.needs_overlap else None

    def _measure_overlap(self, position, quat, theta) -> tuple[float, float]:
        """(depth, volume) of the hand's overlap with the real object mesh, for one grasp.

        The ContactEvaluator (the one given, or one built on the first overlapping start:
        most starts do not overlap at all) measures it at the config's `overlap_pitch`.
        """
        import torch

        from nicag.grasp import Grasp

        if self._contact is None:
            from nicag.contact import ContactEvaluator
            from nicag.sim.object_body import object_mesh

            self._contact = ContactEvaluator(self.hand, object_mesh(self.object))
        grasp = Grasp(*(torch.as_tensor(np.array(x, dtype=np.float64)[None]) for x in (position, quat, theta)))
        depth, volume = self._contact.overlap(grasp, pitch=self.config.overlap_pitch)
        return float(depth[0]), float(volume[0])

    def evaluate(self, grasps, progress: bool = False, stop_at_failure: bool = False, workers: int | None = 1,
                 execution=None, chunk_size: int | None = None) -> list[GraspResult]:
        """One GraspResult per grasp (a single grasp gives a list of one), in order.

        progress: show a progress bar with rate and ETA. stop_at_failure: stop each grasp
        at the first gravity direction that fails (same verdicts, fewer directions tried:
        `directions_held` then counts only those). workers, execution: judge the grasps
        in chunks of `chunk_size` (default 16) on that many worker processes, or on Ray
        (nicag.execution; workers None: every core or Ray CPU), with the same results.
        """
        t, q, theta = grasp_arrays(grasps, self.hand.spec.dof)
        from nicag.execution import execution_config

        if execution_config(execution).backend != "local" or workers != 1:
            from nicag.sim.parallel import DEFAULT_CHUNK, evaluate_chunks

            return evaluate_chunks(self, t, q, theta, workers, execution, chunk_size or DEFAULT_CHUNK, progress,
                                   stop_at_failure)
        return self.evaluate_arrays(t, q, theta, progress, stop_at_failure)

    def evaluate_arrays(self, t: np.ndarray, q: np.ndarray, theta: np.ndarray, progress: bool = False,
                        stop_at_failure: bool = False) -> list[GraspResult]:
        """evaluate() of grasps given as grasp_arrays' float64 arrays, here, one after another."""
        indices = range(len(t))
        if progress:
            from tqdm import tqdm

            indices = tqdm(indices, total=len(t), unit="grasp", desc="simulating")
        with quiet_mujoco():
            return [self._protocol.run(t[k], q[k], theta[k], self._overlap, stop_at_failure) for k in indices]

    def evaluate_one(self, t, q, theta, stop_at_failure: bool = False) -> GraspResult:
        """The result for one grasp given as arrays: t (3,), q (4,) w-x-y-z, theta (dof,)."""
        theta = self.hand.check_theta(theta)
        t, q = np.asarray(t, dtype=np.float64), np.asarray(q, dtype=np.float64)
        if t.shape != (3,) or q.shape != (4,) or theta.shape != (self.hand.spec.dof,):
            raise InputError("evaluate_one needs t (3,), q (4,) and theta (dof,)")
        if not (np.isfinite(t).all() and np.isfinite(q).all()) or np.linalg.norm(q) < 1e-8:
            raise InputError("t and q must be finite and q non-zero")
        with quiet_mujoco():
            return self._protocol.run(t, q, theta, self._overlap, stop_at_failure)
