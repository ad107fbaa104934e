"""The application layer's verdict on grasps: success in simulation, penetration depth and
volume, per object, for generated grasps and for the baselines they are compared with."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import torch

from nicag.grasp import Grasp
from nicag.rotations import axis_angle_to_matrix, matrix_to_quat


@dataclass
class GraspQuality:
    """Metrics of n grasps on one object: success rate, mean penetration depth (cm) and
    volume (cm^3) as the paper reports them, and why the failures failed.

    success_rate follows the paper's protocol, where a grasp pose that overlaps the object
    is simulated like any other and the physics pushes the hand out; strict_success_rate
    also counts as failed every grasp that starts deeper in the object than the
    simulation config's `max_initial_penetration` (1 cm by default), the rule of the
    synthesized data. Both come from the same simulation runs.
    """

    object_name: str
    n: int
    success_rate: float
    penetration_depth_cm: float
    penetration_volume_cm3: float
    strict_success_rate: float
    reasons: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def evaluate_grasps(hand, obj, grasps: Grasp, sim_config=None, pitch: float = 0.005) -> GraspQuality:
    """Simulate `grasps` of `hand` on `obj` and measure their penetration."""
    from nicag.contact import ContactEvaluator
    from nicag.objects import as_object
    from nicag.sim import GraspSimulator, SimConfig

    obj = as_object(obj)
    sim_config = sim_config or SimConfig()
    limit = sim_config.max_initial_penetration
    flat = Grasp(*(x.reshape(-1, x.shape[-1]).double() for x in (grasps.t, grasps.q, grasps.theta)))
    results = GraspSimulator(hand, obj, sim_config.replace(max_initial_penetration=None)).evaluate(flat)
    contact = ContactEvaluator(hand, obj, pitch=pitch)
    depth = contact.penetration_depth(flat)
    volume = contact.penetration_volume(flat)
    successes = np.array([r.success for r in results], dtype=bool)
    shallow = np.array([limit is None or r.initial_penetration <= limit for r in results], dtype=bool)
    return GraspQuality(
        object_name=obj.name,
        n=len(results),
        success_rate=float(successes.mean()) if results else 0.0,
        penetration_depth_cm=float(np.mean(depth) * 100),
        penetration_volume_cm3=float(np.mean(volume) * 1e6),
        strict_success_rate=float((successes & shallow).mean()) if results else 0.0,
        reasons=dict(Counter(r.reason for r in results if not r.success)),
    )


def random_wrist_grasps(hand, obj, n: int, seed: int = 0, standoff: float = 0.02) -> Grasp:
    """The baseline: n grasps at random wrist poses around the object, each facing it.

    The wrist comes from a direction uniform on the sphere, rolled uniformly about it,
    the palm's approach axis pointing at the object's centre and the palm point (the
    hand's `grasp_frame` link when its metadata names one, else the base origin) a random
    0 to `standoff` metres outside the object's surface on that line; the joints lie a
    random fraction of the way from the open to the closed configuration.
    """
    from nicag.objects import as_object
    from nicag.sim.protocol import approach_direction

    obj = as_object(obj)
    rng = np.random.default_rng(seed)
    kin = hand.kinematics(dtype=torch.float64)
    palm_link = hand.spec.metadata.get("grasp_frame")
    with torch.no_grad():
        palm = kin.link_poses(torch.tensor(hand.spec.pregrasp))[palm_link][:3, 3].numpy() if palm_link else np.zeros(3)
    approach = approach_direction(hand)
    centre = np.asarray(obj.mesh.center_mass, dtype=np.float64)
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    # the surface point on each line: the farthest ray hit from the centre outward
    hits, rays, _ = obj.mesh.ray.intersects_location(np.repeat(centre[None], n, 0), directions)
    reach = np.full(n, float(np.linalg.norm(obj.extents)) / 2)
    for ray in range(n):
        mine = hits[rays == ray]
        if len(mine):
            reach[ray] = np.linalg.norm(mine - centre, axis=1).max()
    rotations = np.stack([_facing(approach, -d, roll) for d, roll in zip(directions, rng.uniform(0, 2 * np.pi, n))])
    palm_world = centre + directions * (reach + rng.uniform(0, standoff, n))[:, None]
    t = palm_world - np.einsum("nij,j->ni", rotations, palm)
    fraction = rng.uniform(0, 1, (n, 1))
    theta = hand.spec.couple(hand.spec.pregrasp + fraction * (hand.spec.closed - hand.spec.pregrasp))
    return Grasp(torch.tensor(t), matrix_to_quat(torch.tensor(rotations)), torch.tensor(theta))


def _facing(approach: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """The rotation taking `approach` onto `target`, then turned by `roll` about `target`."""
    axis = np.cross(approach, target)
    angle = np.arctan2(np.linalg.norm(axis), approach @ target)
    axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-9 else np.array([1.0, 0.0, 0.0])
    align = axis_angle_to_matrix(torch.tensor(axis), torch.tensor(angle)).numpy()
    return axis_angle_to_matrix(torch.tensor(target), torch.tensor(roll)).numpy() @ align


def summarize(qualities: list[GraspQuality]) -> dict:
    """Means over objects (each object weighs the same, as in the paper's tables)."""
    if not qualities:
        return {"objects": 0}
    return {
        "objects": len(qualities),
        "grasps": int(sum(q.n for q in qualities)),
        "success_rate": float(np.mean([q.success_rate for q in qualities])),
        "strict_success_rate": float(np.mean([q.strict_success_rate for q in qualities])),
        "penetration_depth_cm": float(np.mean([q.penetration_depth_cm for q in qualities])),
        "penetration_volume_cm3": float(np.mean([q.penetration_volume_cm3 for q in qualities])),
        "reasons": dict(sum((Counter(q.reasons) for q in qualities), Counter())),
    }
