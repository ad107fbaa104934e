"""Training terms beyond reconstruction: grasps the model makes should not start inside
the object, should touch it with the fingers, and should not cross their own fingers.

A reconstruction loss alone teaches the decoder where grasps are on average; a code
drawn from the prior then decodes to a blend of grasps, often a centimetre or more inside
the object. These terms score the posed hand against the object, differentiably through
the torch kinematics, on the reconstructions **and** on grasps decoded from prior codes of
the same objects (what `generate` draws is what is trained). They are the grasp energy's
terms (nicag.energy.terms), in metres, each with its own weight:

- hand_in_object: sum over the hand's spheres of how far each reaches into the object
  (its radius minus the signed distance of its centre, from the object's field);
- object_in_hand: sum over object surface points of how deep each lies inside the hand;
- contact: sum over fingers of the distance of the finger's nearest pad to the object;
- self_penetration: overlap of spheres of different fingers;
- joint_limits: free joints beyond their limits (zero for GraspCVAE, whose decoder keeps
  every joint within its limits; kept for decoders that do not).

They are training terms: the evaluation loss (L of the paper's tables, learnability,
distillation) stays the reconstruction loss of nicag.losses.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from nicag.energy import terms as energy_terms
from nicag.errors import InputError
from nicag.grasp import Grasp

TERMS = ("hand_in_object", "object_in_hand", "contact", "self_penetration", "joint_limits")
# not a term: the deepest reach of any hand sphere into the object (m), from its field
DEEPEST = "deepest_overlap"
# a draw whose deepest sphere reaches further in than this would fail the start check
# (5 mm on the real meshes, SimConfig.max_initial_depth); a millimetre of margin for the
# spheres' approximation of the hand
START_OVERLAP_LIMIT = 0.004


@dataclass(frozen=True)
class PhysicsWeights:
    """Weights of the training terms (per metre; 0 turns a term off) and what they see.

    prior_draws: grasps decoded from prior codes per training grasp (0: the terms score
    reconstructions only). cloud_points: object points that the object-in-hand term
    checks (an even subset of each cloud). The defaults come from a sweep on the quick
    stream in the paper's units (docs/model.md, "Training terms"): a tenth of the weights
    set from the terms' sizes (30 / 3 / 6 / 30 / 3) kept the model's own grasps holding
    69.2% / 32.5% (seen / unseen) against 34.2% / 12.5% with those and 63.3% / 35.0%
    with no term, at the lowest validation L of the three.
    """

    hand_in_object: float = 3.0
    object_in_hand: float = 0.3
    contact: float = 0.6
    self_penetration: float = 3.0
    joint_limits: float = 0.3
    prior_draws: int = 1
    cloud_points: int = 256

    def __post_init__(self):
        for name in TERMS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise InputError(f"PhysicsWeights.{name} must be a non-negative number, got {value!r}")
        for name in ("prior_draws", "cloud_points"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "prior_draws" else 1):
                raise InputError(f"PhysicsWeights.{name} must be a {'non-negative' if name == 'prior_draws' else 'positive'} "
                                 f"integer, got {value!r}")

    @property
    def active_terms(self) -> tuple[str, ...]:
        """The terms with a positive weight, in TERMS order."""
        return tuple(name for name in TERMS if getattr(self, name) > 0)

    @property
    def active(self) -> bool:
        return bool(self.active_terms)

    def to_dict(self) -> dict:
        return asdict(self)


OFF = PhysicsWeights(**{name: 0.0 for name in TERMS}, prior_draws=0)
# what `GraspCVAE.generate` ranks its draws by: the same terms. Penetration weighs most (a
# grasp that starts inside the object fails the headline test whatever else it does), and
# contact half as much: on the quick stream's seen objects, contact 10, 50 and 200 kept
# grasps that held 34%, 49% and 48% (benchmarks/README.md, "Training terms")
GENERATION_WEIGHTS = PhysicsWeights(hand_in_object=100.0, object_in_hand=100.0, contact=50.0, self_penetration=100.0,
                                    joint_limits=10.0, cloud_points=512)


_BODIES: dict = {}


def hand_body(hand):
    """The hand's HandBody (spheres and pads), made once per hand description."""
    from nicag.data.hand_frames import hand_frames
    from nicag.energy.hand_body import HandBody
    from nicag.energy.hand_spheres import hand_spheres

    spec = hand.spec
    # everything the spheres and pads follow from: two specs of one URDF that differ in
    # fingertips, pre-grasp, closed pose or metadata (a palm normal) get bodies of their own
    key = (spec.name, str(spec.urdf), tuple(spec.joint_names), tuple(spec.geometry_links),
           tuple(spec.fingertip_links), np.asarray(spec.pregrasp).tobytes(), np.asarray(spec.closed).tobytes(),
           repr(sorted((str(k), repr(v)) for k, v in spec.metadata.items())))
    if key not in _BODIES:
        _BODIES[key] = HandBody(hand_spheres(hand, hand_frames(hand)))
    return _BODIES[key]


def _even_subset(points: torch.Tensor, count: int) -> torch.Tensor:
    """(O, count, 3): every k-th point of each cloud (all of them when it has no more)."""
    n = points.shape[1]
    if n <= count:
        return points
    return points[:, torch.linspace(0, n - 1, count).round().long()]


def grasp_terms(kinematics, body, grasps: Grasp, free: torch.Tensor, lower, upper, clouds: torch.Tensor,
                cloud_index: torch.Tensor, fields=None, which=TERMS) -> dict[str, torch.Tensor]:
    """{term: (R,)} unweighted, for grasps (R,) in their objects' frames.

    clouds (O, N, 3) with cloud_index (R,); fields a FieldStack aligned with clouds (the
    hand-in-object term needs it and is left out without one); free (R, F) the free joints.
    With DEEPEST in `which` (and fields), also the deepest sphere overlap of each grasp.
    """
    poses = kinematics.link_poses_tensor(grasps.theta, wrist=grasps)  # in the object frame
    centres = body.sphere_centres(poses)
    radius = body.sphere_radius.to(centres.dtype)
    out = {}
    if fields is not None and ("hand_in_object" in which or DEEPEST in which):
        distance = fields.distance(centres, cloud_index)
        if "hand_in_object" in which:
            out["hand_in_object"] = energy_terms.sphere_overlap(radius, distance)
        if DEEPEST in which:
            out[DEEPEST] = (radius - distance).clamp(min=0).amax(dim=-1)
    if "object_in_hand" in which:
        out["object_in_hand"] = energy_terms.points_inside_spheres(clouds, centres, radius, cloud_index)
    if "contact" in which:
        pad_distance = energy_terms.cloud_distance(body.pads(poses), clouds, cloud_index)
        out["contact"] = energy_terms.finger_contact(pad_distance, body.pad_finger, body.fingers)
    if "self_penetration" in which:
        out["self_penetration"] = body.self_overlap(poses, centres)
    if "joint_limits" in which:
        out["joint_limits"] = energy_terms.beyond_limits(free, lower, upper)
    return out


def _model_terms(model, kinematics, grasps: Grasp, clouds, cloud_index, fields, which) -> dict[str, torch.Tensor]:
    """grasp_terms for a GraspCVAE's grasps, with its hand, free joints and limits."""
    grasps = grasps.to(dtype=kinematics.dtype)
    free = grasps.theta.index_select(-1, model.free_index)
    lower, upper = model.lower[model.free_index], model.upper[model.free_index]
    return grasp_terms(kinematics, hand_body(model.hand), grasps, free, lower, upper, clouds, cloud_index,
                       None if fields is None else fields.to(kinematics.dtype), which)


def physics_losses(model, kinematics, batch, weights: PhysicsWeights, sample: bool = True) -> dict[str, torch.Tensor]:
    """{term: weighted mean} over the batch's reconstructions and `weights.prior_draws`
    prior grasps per row, for every term with a positive weight (see the module docstring).

    The reconstructions draw z from q(z | P, g) when `sample` (as training does), else
    decode its mean. One pass of the point encoder serves both.
    """
    which = weights.active_terms
    if not which:
        return {}
    recon, prior = model.reconstruct_and_draw(batch.points, batch.grasps, batch.object_index, weights.prior_draws,
                                              sample=sample)
    grasps = recon if prior is None else Grasp.cat([recon, prior])
    index = batch.object_index if prior is None else torch.cat(
        [batch.object_index, batch.object_index.repeat_interleave(weights.prior_draws)])
    clouds = _even_subset(batch.points.to(kinematics.dtype), weights.cloud_points)
    values = _model_terms(model, kinematics, grasps, clouds, index, getattr(batch, "fields", None), which)
    return {name: getattr(weights, name) * value.mean() for name, value in values.items()}


@torch.no_grad()
def evaluate_physics(model, kinematics, samples, weights: PhysicsWeights, batch_size: int = 512,
                     seed: int = 0) -> dict[str, float]:
    """{term: weighted mean} over a sample set (validation): reconstructions from the mean
    of q and prior draws seeded by `seed` (the same draws every epoch, so epochs compare)."""
    if not weights.active or len(samples) == 0:
        return {}
    was_training = model.training
    model.eval()
    state = torch.get_rng_state()
    torch.manual_seed(seed)
    totals, seen = {}, 0
    try:
        for batch in samples.batches(batch_size, shuffle=False):
            for name, value in physics_losses(model, kinematics, batch, weights, sample=False).items():
                totals[name] = totals.get(name, 0.0) + float(value) * len(batch)
            seen += len(batch)
    finally:
        torch.set_rng_state(state)
        model.train(was_training)
    return {name: value / seen for name, value in totals.items()}


@torch.no_grad()
def grasp_energy(model, grasps: Grasp, clouds: torch.Tensor, fields=None,
                 weights: PhysicsWeights = GENERATION_WEIGHTS, chunk: int = 256) -> torch.Tensor:
    """(B, K) the weighted sum of the terms for grasps (B, K) on clouds (B, N, 3), with
    their fields (a FieldStack of B) when known."""
    return draw_scores(model, grasps, clouds, fields, weights, chunk)[0]


def rank_draws(energy: torch.Tensor, deepest: torch.Tensor | None, limit: float = START_OVERLAP_LIMIT) -> torch.Tensor:
    """(B, K) the order `generate` keeps draws in, best first, along the last axis: the
    draws whose deepest sphere overlap is at most `limit` by their energy, then the others
    by their overlap (shallowest first). A draw that would fail the start check never
    outranks one that passes it, however well its fingers touch. Without overlaps (no
    field), by energy alone."""
    if deepest is None:
        return energy.argsort(dim=-1, stable=True)
    over = deepest > limit
    # every passing draw before every failing one; within each group its own order
    key = torch.where(over, deepest.to(torch.float64), energy.to(torch.float64))
    span = key.abs().amax() + 1.0
    return (key + over.to(torch.float64) * 2 * span).argsort(dim=-1, stable=True)


@torch.no_grad()
def draw_scores(model, grasps: Grasp, clouds: torch.Tensor, fields=None, weights: PhysicsWeights = GENERATION_WEIGHTS,
                chunk: int = 256) -> tuple[torch.Tensor, torch.Tensor | None]:
    """(energy, deepest): (B, K) the weighted sum of the terms for grasps (B, K) on clouds
    (B, N, 3), and (B, K) the deepest sphere overlap of each (None without `fields`, a
    FieldStack of B): what `generate` ranks its draws by (`rank_draws`)."""
    count, draws = grasps.batch_shape
    kinematics = model.hand.kinematics(dtype=torch.float32, device=clouds.device)
    flat = Grasp(grasps.t.reshape(-1, 3), grasps.q.reshape(-1, 4), grasps.theta.reshape(count * draws, -1))
    index = torch.arange(count, device=clouds.device).repeat_interleave(draws)
    subset = _even_subset(clouds.to(torch.float32), weights.cloud_points)
    parts, deepest = [], []
    which = weights.active_terms + ((DEEPEST,) if fields is not None else ())
    for start in range(0, len(index), chunk):
        rows = slice(start, start + chunk)
        values = _model_terms(model, kinematics, flat[rows], subset, index[rows], fields, which)
        parts.append(sum(getattr(weights, name) * values[name] for name in weights.active_terms if name in values))
        if DEEPEST in values:
            deepest.append(values[DEEPEST])
    energy = torch.cat(parts).reshape(count, draws)
    return energy, torch.cat(deepest).reshape(count, draws) if deepest else None
