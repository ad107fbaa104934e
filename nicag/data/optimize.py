"""Grasp synthesis by energy optimization (the `optimize` synthesizer).

One batch of candidates is made in four steps:

1. initialization: per pose an approach direction d (uniform on the sphere) and a roll
   about it, of `direction_draws` such draws the first where the object is no wider
   along the open aperture's axis (from the opposing fingertip to the others,
   `nicag.hand_aperture`) than the aperture (else the narrowest); the palm normal along
   d, the grasp centre on the line through a point near the object's centre
   (`aim_spread` of its extents); then either the object's face toward the hand
   `standoff` before the mean pad of the open fingers (the opposing finger's pads then
   lie beyond the object, so that closing wraps the hand around it) or, for a share
   `centred_share` of the poses, the aperture's centre on that point, moved `standoff`
   back along d; the
   fingers at the pre-grasp blended toward closed by `preshape`, each free joint moved by
   up to `joint_noise` of its range; `contacts` pads chosen per pose, the opposing
   finger's (the thumb's) last pad and `contacts - 1` pads of other fingers at random;
2. annealing (nicag.data.anneal) of the grasp energy (nicag.energy.grasp_energy) over the
   wrist translation, rotation and free joints of the whole batch, `steps` steps; at each
   step a share `switch_contacts` of the poses is also offered one other pad in place of
   one of its own (not the opposing finger's), accepted with the step by the same rule;
3. the cheap rejection: a pose is simulated only when every pad is within
   `max_pad_distance` of the surface, no hand point is deeper than `max_field_depth` in
   the object's distance field and the fingers overlap each other by less than
   `max_self_penetration`; the rest are rejected with their reason;
4. the grasp (joints clamped to their limits, couplings applied) is kept when its hand
   penetrates the object less than `max_penetration_depth` (nicag.contact), it succeeds
   in simulation and `min_fingers` fingers touch the object at the end.

Once grasps exist, a share `local_fraction` of every batch starts from a grasp already
found instead (a found pose turned by up to `perturb_rotation` about the object's centre,
moved by `perturb_translation`, its joints by `perturb_joints`, its contacts kept) and is
annealed only `local_steps` steps at `local_step` of the step sizes, at the final
temperature: near a grasp that holds, most poses hold too, for a tenth of the annealing.

Batches go on until `n_grasps` grasps are kept, `max_attempts` poses are spent, or from
`give_up_after` poses on the grasps still required are out of reach even at
`reach_optimism` times the acceptance so far (judged, once any grasp is found, only after
a batch has refined some: an object that gave nothing stops as soon as before). Every random draw comes from the seed (one
generator per batch) and torch runs on one thread here, so a seed gives the same grasps.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from nicag.data.synthesis import Synthesizer, SynthesisResult, SynthesizerConfig, _grasps, _metrics, budget_spent, judge_candidate
from nicag.errors import InputError

_COUNTS = ("batch_size", "direction_draws", "steps", "contacts", "pad_links", "max_attempts", "give_up_after", "min_fingers",
           "field_samples", "local_steps")
_NON_NEGATIVE = ("local_fraction", "switch_contacts", "centred_share", "aim_spread", "joint_noise", "reach_optimism", "w_dis", "w_pen", "w_spen", "w_joints",
                 "noise", "perturb_translation", "perturb_rotation", "perturb_joints", "max_pad_distance", "max_field_depth", "max_self_penetration", "max_penetration_depth")
_POSITIVE = ("local_step", "step_translation", "step_rotation", "step_joints", "final_step", "rms_decay", "field_pitch",
             "field_margin", "penetration_pitch")


@dataclass(frozen=True)
class OptimizeConfig(SynthesizerConfig):
    """Every number of optimization synthesis. Lengths in metres, angles in radians.

    `sim` holds SimConfig fields that differ from the defaults; the stored grasps
    re-simulate under exactly that configuration. See the module docstring for the rest.
    """

    batch_size: int = 128  # poses optimized together
    steps: int = 300  # annealing steps per batch
    contacts: int = 3  # pads pulled onto the object per pose (the thumb's and two more; the default is capped at the hand's)
    # share of poses offered another pad at each annealing step (DexGraspNet's contact
    # switching): a public LEAP hand kept 50 grasps of a cylinder with it, none without;
    # 0 is how every dataset before 2026-12-25 was made
    switch_contacts: float = 0.5
    pad_links: int = 2  # last links of each finger that carry a pad
    mesh_cover: str = "inside"  # mesh links' spheres: "inside" the mesh, or "box" (a grid in its bounding box)
    # initialization
    aim_spread: float = 0.1  # std of the aim point, as a fraction of the object's extents
    direction_draws: int = 8  # hand orientations drawn per pose; the first the open hand spans is kept
    centred_share: float = 0.5  # poses with the open hand's cavity centred on the aim point, not the fingers at the face
    standoff: tuple = (-0.01, 0.01)  # gap between the open fingers' pads and the object's face
    preshape: tuple = (0.0, 0.3)  # blend from the pre-grasp toward the closed configuration
    joint_noise: float = 0.1  # each free joint moved by up to this fraction of its range
    # energy
    w_dis: float = 100.0
    w_pen: float = 100.0
    w_spen: float = 10.0
    w_joints: float = 10.0  # stiff: the simulation clamps every joint to its limits
    field_pitch: float = 0.003  # voxel size of the object's distance field
    field_margin: float = 0.04  # the field's reach beyond the object's bounds
    field_samples: int = 30000  # surface samples the distances are measured to
    # annealing
    step_translation: float = 0.004  # m per step at the start (RMSProp-scaled)
    step_rotation: float = 0.03  # per step, on the rotation's two columns
    step_joints: float = 0.05  # rad per step
    final_step: float = 0.05  # share of the step left at the end
    temperature: tuple = (1.0, 0.01)  # Metropolis temperature at the start and the end
    noise: float = 0.3  # proposal noise, as a share of the step
    rms_decay: float = 0.95
    # local refinement of grasps already found
    local_fraction: float = 0.5  # share of a batch started from found grasps, once there are any
    local_steps: int = 40  # annealing steps of those poses
    local_step: float = 0.3  # their step sizes, as a share of the steps above
    perturb_translation: float = 0.004  # std of the wrist's shift (m)
    perturb_rotation: float = 0.15  # std of the turn about the object's centre (rad)
    perturb_joints: float = 0.05  # std of each free joint's change (rad)
    # rejection and budget
    max_pad_distance: float = 0.005
    max_field_depth: float = 0.004
    max_self_penetration: float = 0.002
    max_attempts: int = 4096  # poses optimized at most
    give_up_after: int = 512  # poses before the reach of the goal is judged
    reach_optimism: float = 2.0
    min_fingers: int = 2  # fingers (not the palm) touching the object at the end
    max_penetration_depth: float = 0.005  # kept grasps penetrate the object less than this
    penetration_pitch: float = 0.005  # voxel size of the recorded penetration volume
    sim: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        for name in _COUNTS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise InputError(f"OptimizeConfig.{name} must be a non-negative integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("batch_size", "direction_draws", "contacts", "pad_links", "field_samples"):
            if getattr(self, name) < 1:
                raise InputError(f"OptimizeConfig.{name} must be at least 1, got {getattr(self, name)!r}")
        for name in _NON_NEGATIVE + _POSITIVE:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"OptimizeConfig.{name} must be a finite number, got {value!r}")
            if value < 0 or (name in _POSITIVE and value == 0):
                raise InputError(f"OptimizeConfig.{name} must be {'positive' if name in _POSITIVE else 'non-negative'}"
                                 f", got {value!r}")
        from nicag.energy.hand_spheres import MESH_COVERS

        if self.mesh_cover not in MESH_COVERS:
            raise InputError(f"OptimizeConfig.mesh_cover must be one of {', '.join(MESH_COVERS)}, got {self.mesh_cover!r}")
        for name in ("local_fraction", "switch_contacts", "centred_share"):
            if not 0 <= getattr(self, name) <= 1:
                raise InputError(f"OptimizeConfig.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if not self.final_step <= 1 or not self.rms_decay < 1:
            raise InputError("OptimizeConfig.final_step must be in (0, 1] and rms_decay in (0, 1)")
        for name in ("standoff", "preshape", "temperature"):
            try:
                low, high = (float(v) for v in getattr(self, name))
            except (TypeError, ValueError):
                raise InputError(f"OptimizeConfig.{name} must be a pair of numbers") from None
            object.__setattr__(self, name, (low, high))
        if not self.standoff[0] <= self.standoff[1]:
            raise InputError(f"OptimizeConfig.standoff must satisfy low <= high, got {self.standoff!r}")
        if not 0 <= self.preshape[0] <= self.preshape[1] <= 1:
            raise InputError(f"OptimizeConfig.preshape must satisfy 0 <= low <= high <= 1, got {self.preshape!r}")
        if not self.temperature[0] >= self.temperature[1] > 0:
            raise InputError(f"OptimizeConfig.temperature must be (start, end) with start >= end > 0, "
                             f"got {self.temperature!r}")
        object.__setattr__(self, "sim", dict(self.sim))
        self.sim_config()  # unknown or bad SimConfig fields fail here, not in a worker


@contextmanager
def _one_thread():
    """torch on one thread: the same sums in the same order whichever process runs them."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


class GraspOptimizer(Synthesizer):
    """Optimization grasp synthesis (the `optimize` synthesizer; see the module docstring
    for the algorithm), configured by an OptimizeConfig."""

    config_class = OptimizeConfig

    def __init__(self, hand, config: OptimizeConfig | Mapping | None = None):
        from nicag.energy.hand_spheres import hand_spheres

        super().__init__(hand, config)
        config = self.config
        self.spheres = hand_spheres(self.hand, self.frames, config.pad_links, config.mesh_cover)
        others = np.flatnonzero(self.spheres.pad_finger != self.spheres.opposing)
        if not len(others):
            raise InputError(f"hand {self.hand.spec.name!r} has no contact pads outside its opposing finger: "
                             f"optimization needs two fingers with geometry")
        default = OptimizeConfig.__dataclass_fields__["contacts"].default
        if config.contacts - 1 > len(others) and config.contacts != default:
            raise InputError(f"OptimizeConfig.contacts is {config.contacts}, but hand {self.hand.spec.name!r} has "
                             f"only {len(others)} pads outside its opposing finger")
        # under the default, a hand with fewer pads (a two-finger gripper) pulls all it has onto the object
        self._contacts = min(config.contacts, 1 + len(others))
        own = np.flatnonzero((self.spheres.pad_finger == self.spheres.opposing) & self.spheres.pad_distal)
        self._anchor, self._others = int(own[-1]), others
        self._finger_pads = _pad_centre(self.hand, self.spheres, others)
        # the open hand's largest cavity between the opposing finger and the others: the
        # object is met across its axis, centred on it
        from nicag.hand_aperture import open_aperture

        self.aperture = open_aperture(self.hand)
        # joint steps are in radians; a prismatic joint moves by that share of its range
        # instead (0.05 m a step would cross a gripper's whole stroke)
        spec = self.hand.spec
        info = self.hand.urdf_info
        span = np.where(np.isfinite(spec.upper - spec.lower), spec.upper - spec.lower, 1.0)
        self._joint_unit = np.array([span[spec.index(n)] if info.joint(n).type == "prismatic" else 1.0
                                     for n in spec.free_joints])

    def energy(self, obj, seed: int = 0, dtype=None):
        """The GraspEnergy of `obj` under this config (float32 unless dtype is given)."""
        import torch

        from nicag.energy.grasp_energy import GraspEnergy, Weights
        from nicag.energy.object_field import ObjectField
        from nicag.objects import as_object

        c = self.config
        dtype = dtype or torch.float32
        field_ = ObjectField(as_object(obj).mesh, pitch=c.field_pitch, margin=c.field_margin,
                             samples=c.field_samples, seed=seed, dtype=dtype)
        return GraspEnergy(self.hand, self.spheres, field_, Weights(c.w_dis, c.w_pen, c.w_spen, c.w_joints), dtype)

    # ---- one batch -------------------------------------------------------------------------
    def initial_poses(self, obj, batch: int, generator) -> tuple:
        """(t, r6, free, contacts) of `batch` poses facing `obj` (see the module docstring)."""
        import torch

        from nicag.rotations import matrix_to_rot6d

        c, spec = self.config, self.hand.spec
        dtype = torch.float64

        def uniform(*shape):
            return torch.rand(shape, generator=generator, dtype=dtype)

        vertices = torch.tensor(np.asarray(obj.mesh.vertices), dtype=dtype)
        d, rotation = self._orientations(vertices, batch, generator)
        extents = torch.tensor(np.asarray(obj.extents), dtype=dtype)
        aim = torch.randn(batch, 3, generator=generator, dtype=dtype) * c.aim_spread * extents
        face = ((aim[:, None] - vertices[None]) * d[:, None]).sum(-1).amax(-1)  # object's extent toward the hand
        standoff = c.standoff[0] + (c.standoff[1] - c.standoff[0]) * uniform(batch)
        # the object's face `standoff` before the fingers' pads, the aim point on their line,
        at_face = aim - rotation @ torch.tensor(self._finger_pads, dtype=dtype) - (face + standoff)[:, None] * d
        # or the open hand's cavity centred on the aim point: a box as wide as the opening
        # needs the opposing finger as near its face as the others are to theirs
        centred = aim - rotation @ torch.tensor(self.aperture.centre, dtype=dtype) - standoff[:, None] * d
        t = torch.where((uniform(batch) < c.centred_share)[:, None], centred, at_face)
        free = torch.tensor([spec.index(n) for n in spec.free_joints])
        span = torch.tensor(np.where(np.isfinite(spec.upper - spec.lower), spec.upper - spec.lower, math.pi))[free]
        lower, upper = torch.tensor(spec.lower)[free], torch.tensor(spec.upper)[free]
        pregrasp, closed = torch.tensor(spec.pregrasp)[free], torch.tensor(spec.closed)[free]
        blend = c.preshape[0] + (c.preshape[1] - c.preshape[0]) * uniform(batch, 1)
        theta = pregrasp + blend * (closed - pregrasp) + (2 * uniform(batch, len(free)) - 1) * c.joint_noise * span
        theta = torch.minimum(torch.maximum(theta, lower), upper)
        return t, matrix_to_rot6d(rotation), theta, self.contact_picks(batch, generator)

    def _orientations(self, vertices, batch: int, generator) -> tuple:
        """(d (batch, 3), rotation (batch, 3, 3)): approach directions uniform on the sphere
        with a uniform roll about them; of `direction_draws` draws per pose the first that
        the open hand spans (the object's width along the aperture's axis at most the
        aperture) is kept, else the one where the object is narrowest. One draw is the plain
        uniform start; more draws spare a box or a can the poses that meet its wide side."""
        import torch

        from nicag.rotations import axis_angle_to_matrix

        dtype, draws = vertices.dtype, self.config.direction_draws
        d = torch.randn(batch * draws, 3, generator=generator, dtype=dtype)
        d = d / d.norm(dim=-1, keepdim=True)
        roll = torch.rand(batch * draws, generator=generator, dtype=dtype) * 2 * math.pi
        approach = torch.tensor(self.frames.approach, dtype=dtype)
        rotation = axis_angle_to_matrix(d, roll) @ _rotation_between(approach.expand(len(d), 3), d)
        if draws == 1:
            return d, rotation
        axis = rotation @ torch.tensor(self.aperture.axis, dtype=dtype)
        along = vertices @ axis.T  # (V, batch * draws)
        width = (along.amax(0) - along.amin(0)).reshape(batch, draws)
        fits = width <= self.aperture.diameter
        # the first fitting draw (draws are independent, so the first is a uniform pick among them)
        pick = torch.where(fits.any(-1), fits.double().argmax(-1), width.argmin(-1))
        index = torch.arange(batch) * draws + pick
        return d[index], rotation[index]

    def contact_picks(self, batch: int, generator):
        """(batch, contacts) pad indices a pose pulls onto the object: the opposing finger's
        last pad and `contacts - 1` pads of other fingers at random."""
        import torch

        draws = torch.rand((batch, len(self._others)), generator=generator, dtype=torch.float64)
        others = torch.as_tensor(self._others)[torch.argsort(draws, dim=-1)[:, :self._contacts - 1]]
        return torch.cat([torch.full((batch, 1), self._anchor, dtype=torch.long), others], dim=-1)

    def _switch(self, contacts, generator):
        """A proposal for the annealing: in a share `switch_contacts` of the poses one pad
        other than the opposing finger's is swapped for another finger pad the pose does
        not pull yet (DexGraspNet's contact switching): a pose whose random pads cannot all
        reach the object trades the one that cannot for one that can."""
        import torch

        batch, count = contacts.shape
        others = torch.as_tensor(self._others)
        swap = torch.rand(batch, generator=generator, dtype=torch.float64) < self.config.switch_contacts
        slot = 1 + torch.randint(count - 1, (batch,), generator=generator)
        fresh = others[torch.randint(len(others), (batch,), generator=generator)]
        swap &= ~(contacts == fresh[:, None]).any(-1)
        out = contacts.clone()
        rows = torch.nonzero(swap).squeeze(-1)
        out[rows, slot[rows]] = fresh[rows]
        return out

    def local_poses(self, found: list, batch: int, generator) -> tuple:
        """(t, r6, free, contacts) of `batch` poses near found ones: found is a list of
        (t (3,), r6 (6,), free (F,), contacts (C,)) tensors; parents drawn uniformly."""
        import torch

        from nicag.rotations import axis_angle_to_matrix, matrix_to_rot6d, rot6d_to_matrix

        c = self.config
        dtype = torch.float64
        parent = torch.randint(len(found), (batch,), generator=generator)
        t, r6, free, contacts = (torch.stack([found[int(k)][i] for k in parent]) for i in range(4))
        axis = torch.randn(batch, 3, generator=generator, dtype=dtype)
        axis = axis / axis.norm(dim=-1, keepdim=True)
        angle = torch.randn(batch, generator=generator, dtype=dtype) * c.perturb_rotation
        turn = axis_angle_to_matrix(axis, angle)
        # turned about the object's centre: the hand keeps its hold, at another place on the object
        t = (turn @ t[..., None]).squeeze(-1) + torch.randn(batch, 3, generator=generator, dtype=dtype) * \
            c.perturb_translation
        r6 = matrix_to_rot6d(turn @ rot6d_to_matrix(r6))
        free = free + torch.randn(free.shape, generator=generator, dtype=dtype) * self._joint_step(c.perturb_joints, dtype)
        return t, r6, free, contacts

    def _joint_step(self, radians: float, dtype):
        """A joint step of `radians` for each free joint: the number itself when every
        joint is revolute, else (F,) with prismatic joints scaled to their ranges."""
        import torch

        if (self._joint_unit == 1.0).all():
            return radians
        return torch.tensor(radians * self._joint_unit, dtype=dtype)

    def optimize(self, energy, obj, batch: int, generator, start: tuple | None = None) -> dict:
        """One annealed batch: {t, r6, free, contacts, energy, terms} (float64 tensors).

        start: (t, r6, free, contacts) to refine (`local_steps` at `local_step` of the step
        sizes and the final temperature) instead of `batch` fresh poses."""
        import torch

        from nicag.data.anneal import Schedule, anneal

        c = self.config
        steps = (c.step_translation, c.step_rotation, self._joint_step(c.step_joints, energy.dtype))
        if start is None:
            t, r6, free, contacts = self.initial_poses(obj, batch, generator)
            schedule = Schedule(c.steps, steps, c.final_step, c.temperature, c.noise, c.rms_decay)
        else:
            t, r6, free, contacts = start
            schedule = Schedule(c.local_steps, tuple(c.local_step * x for x in steps), c.final_step,
                                (c.temperature[1], c.temperature[1]), c.noise, c.rms_decay)
        dtype = energy.dtype

        def total(t_, r6_, free_, contacts_=contacts):
            return energy.total(energy.terms(t_, r6_, free_, contacts_))

        if start is None and c.switch_contacts > 0 and contacts.shape[1] > 1:
            params, contacts, value = anneal(total, [x.to(dtype) for x in (t, r6, free)], schedule, generator,
                                             choice=contacts, propose=self._switch)
        else:
            params, value = anneal(total, [x.to(dtype) for x in (t, r6, free)], schedule, generator)
        with torch.no_grad():
            terms = energy.terms(*params, contacts)
            pads = energy.field.distance(energy.pads(*params, contacts))
            depth = torch.relu(-energy.field.distance(energy.hand_points(*params))).amax(-1)
        return {"t": params[0].double(), "r6": params[1].double(), "free": params[2].double(), "contacts": contacts,
                "energy": value.double(), "pad_distance": pads.abs().amax(-1).double(), "field_depth": depth.double(),
                "spen": terms["spen"].double()}

    # ---- the loop ----------------------------------------------------------------------------
    def synthesize(self, obj, n_grasps: int, seed: int = 0, progress: bool = True,
                   callback: Callable[[int, int], None] | None = None, required: int | None = None) -> SynthesisResult:
        """Find up to `n_grasps` grasps of `obj` (a GraspObject or trimesh.Trimesh).

        Stops early at the config's attempt budget, or once `required` grasps (default 1)
        are out of reach within it. `callback(found, attempts)` is called after every pose
        judged (progress reporting from worker processes).
        """
        if isinstance(n_grasps, bool) or not isinstance(n_grasps, (int, np.integer)) or n_grasps < 0:
            raise InputError(f"n_grasps must be a non-negative integer, got {n_grasps!r}")
        with _one_thread():
            return self._synthesize(obj, int(n_grasps), int(seed), progress, callback, required)

    def _synthesize(self, obj, n_grasps, seed, progress, callback, required) -> SynthesisResult:
        import torch
        from tqdm.auto import tqdm

        from nicag.contact import ContactEvaluator
        from nicag.grasp import Grasp
        from nicag.objects import as_object
        from nicag.rotations import matrix_to_quat, rot6d_to_matrix
        from nicag.sim import GraspSimulator

        obj = as_object(obj)
        c, frames, spec = self.config, self.frames, self.hand.spec
        start = time.perf_counter()
        energy = self.energy(obj, seed=seed)
        contact = ContactEvaluator(self.hand, obj, pitch=c.penetration_pitch)
        simulator = GraspSimulator(self.hand, obj, c.sim_config(), contact=contact)
        lower, upper = spec.lower, spec.upper
        rows: list[tuple] = []
        found: list[tuple] = []  # the optimizer's parameters of every kept grasp, for local refinement
        rejections: dict[str, int] = {}
        attempts = simulated = local_judged = 0
        required = 1 if required is None else max(1, min(int(required), n_grasps))

        def reject(reason: str) -> None:
            rejections[reason] = rejections.get(reason, 0) + 1

        bar = tqdm(total=n_grasps, desc=obj.name, unit="grasp", disable=not progress, dynamic_ncols=True, leave=False)
        stopped, batch_index = "enough grasps", 0
        try:
            while len(rows) < n_grasps:
                over = budget_spent(c, attempts, len(rows), required)
                # grasps found but none refined yet: local refinement multiplies the
                # acceptance (a box: 5 of 128 fresh poses, then 100 in 396), so the reach
                # is judged once it has had one batch
                if over == "out of reach" and found and not local_judged and c.local_fraction > 0:
                    over = ""
                if over:
                    stopped = over
                    break
                generator = torch.Generator().manual_seed(int(seed) * 100003 + batch_index)
                batch_index += 1
                size = min(c.batch_size, c.max_attempts - attempts)
                local = int(round(c.local_fraction * size)) if found else 0
                parts = [self.optimize(energy, obj, size - local, generator)] if size > local else []
                if local:
                    start_poses = self.local_poses(found, local, generator)
                    parts.append(self.optimize(energy, obj, local, generator, start=start_poses))
                result = {key: torch.cat([part[key] for part in parts]) for key in parts[0]}
                refined = np.arange(size) >= size - local
                rotation = rot6d_to_matrix(result["r6"])
                quats = matrix_to_quat(rotation).numpy()
                free = result["free"].numpy()
                thetas = np.zeros((size, spec.dof))
                thetas[:, [spec.index(n) for n in spec.free_joints]] = free
                thetas = spec.couple(np.clip(thetas, lower, upper))
                ts = result["t"].numpy()
                order = np.argsort(result["energy"].numpy(), kind="stable")  # the most promising first
                for k in order:
                    if len(rows) >= n_grasps:
                        break
                    attempts += 1
                    local_judged += int(refined[k])
                    if float(result["pad_distance"][k]) > c.max_pad_distance:
                        reject("contacts off the surface")
                    elif float(result["field_depth"][k]) > c.max_field_depth:
                        reject("penetration (field)")
                    elif float(result["spen"][k]) > c.max_self_penetration:
                        reject("fingers overlap")
                    else:
                        position, quat, theta = ts[k], quats[k], thetas[k]
                        grasp = Grasp(torch.tensor(position[None]), torch.tensor(quat[None]), torch.tensor(theta[None]))
                        depth = float(contact.penetration_depth(grasp)[0])
                        if depth >= c.max_penetration_depth:
                            reject("penetration")
                        else:
                            simulated += 1
                            outcome, fingers, why = judge_candidate(simulator, frames, c.min_fingers,
                                                                    position, quat, theta)
                            if why:
                                reject(why)
                            else:
                                volume = float(contact.penetration_volume(grasp)[0])
                                rows.append((position, quat, theta, outcome, fingers, depth, volume, bool(refined[k])))
                                found.append(tuple(result[key][k] for key in ("t", "r6", "free", "contacts")))
                                bar.update(1)
                    if callback is not None:
                        callback(len(rows), attempts)
                # poses a stop left unjudged do not count as attempts
        finally:
            bar.close()
        metrics = _metrics(rows)
        return SynthesisResult(
            object_name=obj.name, grasps=_grasps(rows, spec.dof), metrics=metrics, attempts=attempts,
            simulated=simulated, rejections=dict(sorted(rejections.items())), seconds=time.perf_counter() - start,
            seed=int(seed), stopped=stopped,
        )


def _rotation_between(a, b):
    """(B, 3, 3) smallest rotations taking unit vectors a to b (half a turn when opposite)."""
    import torch

    v = torch.cross(a, b, dim=-1)
    cos = (a * b).sum(-1)
    k = torch.zeros(a.shape[:-1] + (3, 3), dtype=a.dtype)
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k = k - k.transpose(-1, -2)
    out = torch.eye(3, dtype=a.dtype) + k + k @ k / (1 + cos).clamp_min(1e-9)[..., None, None]
    opposite = cos < -1 + 1e-9
    if opposite.any():
        helper = torch.where(a[..., :1].abs() < 0.9, torch.tensor([1.0, 0, 0], dtype=a.dtype),
                             torch.tensor([0, 1.0, 0], dtype=a.dtype))
        axis = torch.cross(a, helper, dim=-1)
        axis = axis / axis.norm(dim=-1, keepdim=True)
        flip = 2 * axis[..., :, None] * axis[..., None, :] - torch.eye(3, dtype=a.dtype)
        out = torch.where(opposite[..., None, None], flip, out)
    return out


def _pad_centre(hand, spheres, pads) -> np.ndarray:
    """(3,) the mean position of the given pads with the hand open, in its base frame."""
    import torch

    kin = hand.kinematics(dtype=torch.float64)
    with torch.no_grad():
        poses = kin.link_poses_tensor(torch.tensor(hand.spec.pregrasp)).numpy()
    chosen = poses[spheres.pad_link[pads]]
    return (np.einsum("kij,kj->ki", chosen[:, :3, :3], spheres.pad_point[pads]) + chosen[:, :3, 3]).mean(0)
