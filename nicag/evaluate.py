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

    success_rate: the headline success test (`SimConfig()`, or the `sim_config` given:
    held in six gravity directions after a 2 g shake, by two fingers, with the initial
    overlap bounded on the real meshes). paper_success_rate: the same grasps under the
    paper's protocol read literally (`paper_reading(sim_config)`: gravity along -z only,
    any contact, no initial-penetration check), the lenient figure, reported beside the
    headline and never instead. directions_held: the mean number of gravity directions
    held (of `directions`). reasons: failure counts under the headline test.
    success_test: `sim_config.success_test()`, which figures may be compared with.
    """

    object_name: str
    n: int
    success_rate: float
    paper_success_rate: float
    directions_held: float
    directions: int
    penetration_depth_cm: float
    penetration_volume_cm3: float
    reasons: dict = field(default_factory=dict)
    success_test: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def evaluate_grasps(hand, obj, grasps: Grasp, sim_config=None, pitch: float = 0.005) -> GraspQuality:
    """Simulate `grasps` of `hand` on `obj` under the headline test and the paper's reading,
    and measure their penetration (the deepest overlap of the two solids; object voxels at
    `pitch` inside the hand)."""
    from nicag.contact import ContactEvaluator
    from nicag.objects import as_object
    from nicag.sim import GraspSimulator, SimConfig, paper_reading, success_rate

    obj = as_object(obj)
    sim_config = SimConfig.preset(sim_config) if isinstance(sim_config, str) else sim_config or SimConfig()
    flat = Grasp(*(x.reshape(-1, x.shape[-1]).double() for x in (grasps.t, grasps.q, grasps.theta)))
    contact = ContactEvaluator(hand, obj, pitch=pitch)  # one object setup for the metrics and the start check
    results = GraspSimulator(hand, obj, sim_config, contact=contact).evaluate(flat)
    paper = GraspSimulator(hand, obj, paper_reading(sim_config)).evaluate(flat)
    depth = contact.penetration_depth(flat) if len(results) else np.zeros(0)
    volume = contact.penetration_volume(flat) if len(results) else np.zeros(0)
    return GraspQuality(
        object_name=obj.name,
        n=len(results),
        success_rate=success_rate(results),
        paper_success_rate=success_rate(paper),
        directions_held=float(np.mean([r.directions_held for r in results])) if results else 0.0,
        directions=len(sim_config.gravity_directions),
        penetration_depth_cm=float(np.mean(depth) * 100) if len(results) else 0.0,
        penetration_volume_cm3=float(np.mean(volume) * 1e6) if len(results) else 0.0,
        reasons=dict(Counter(r.reason for r in results if not r.success)),
        success_test=sim_config.success_test(),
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
    from nicag.sim import check_same_success_test

    for q in qualities[1:]:
        check_same_success_test(qualities[0].success_test, q.success_test, qualities[0].object_name, q.object_name)
    return {
        "objects": len(qualities),
        "grasps": int(sum(q.n for q in qualities)),
        "success_rate": float(np.mean([q.success_rate for q in qualities])),
        "paper_success_rate": float(np.mean([q.paper_success_rate for q in qualities])),
        "directions_held": float(np.mean([q.directions_held for q in qualities])),
        "penetration_depth_cm": float(np.mean([q.penetration_depth_cm for q in qualities])),
        "penetration_volume_cm3": float(np.mean([q.penetration_volume_cm3 for q in qualities])),
        "reasons": dict(sum((Counter(q.reasons) for q in qualities), Counter())),
        "success_test": qualities[0].success_test,
    }
