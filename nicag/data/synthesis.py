"""Grasp synthesis by sample and close: approach, slide to contact, close the fingers, simulate.

One candidate grasp of an object is made in five steps:

1. an approach direction d (uniform on the sphere), a roll about it, and a line along d
   aimed at a point near the object (Gaussian offsets, `aim_spread` of its extents);
2. a pre-shape: the hand's pre-grasp blended toward its closed configuration by up to
   `preshape`, each free joint moved by up to `joint_noise` of its range (thumb
   abduction and finger spread included), couplings applied;
3. the hand, palm normal along d and its grasp centre on the line, slides along d until
   it first touches the object (MuJoCo collision of the simulated geometry), and backs
   off by a gap drawn from `gap`: a candidate whose pre-shape collides anywhere on the way
   is never made, so no candidate starts in penetration (the cheap rejection);
4. every finger closes toward its joint limits, alone, until it would touch the object;
   it stops at its last clear pose (bisected to 1/8 of a closing step). A candidate with
   fewer than `min_fingers` fingers on the object is dropped before simulation;
5. the grasp (wrist t, q in the object frame, theta of step 4) is simulated with the
   success protocol; it is kept when it succeeds, `min_fingers` fingers still touch the
   object at the end, and the hand's penetration depth is below `max_penetration_depth`.

A share `local_fraction` of the candidates perturbs a grasp already found instead of
drawing a new one: grasps near a good grasp are often good, so the acceptance rises
several fold once the first grasp is found. Everything is drawn from one seeded
generator and the simulation is deterministic, so a seed gives the same grasps.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from nicag._fields import replace_checked
from nicag.errors import InputError

# result fields of nicag.sim that are stored with each grasp (wall_time is not: it varies)
SIM_METRICS = ("object_displacement", "contacts", "initial_penetration", "backoff", "opening", "sim_time")


class SynthesizerConfig:
    """What every synthesizer's frozen config dataclass shares: the SimConfig its grasps are
    judged with (the defaults changed by its `sim` field), checked copies, and JSON."""

    def sim_config(self):
        """The SimConfig the grasps are judged with: the defaults, changed by `sim`."""
        from nicag.sim import SimConfig

        return SimConfig().replace(**_sim_fields(self.sim))

    def replace(self, **changes):
        """A copy with some fields changed (unknown names are refused)."""
        return replace_checked(self, **changes)

    def to_dict(self) -> dict:
        """Plain JSON-ready values (tuples become lists)."""
        return _jsonable(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]):
        """The config written by `to_dict` (unknown keys are refused)."""
        return cls().replace(**dict(values))

    @classmethod
    def coerce(cls, config):
        """`config` as this class: None gives the defaults, a dict its fields."""
        if config is None:
            return cls()
        if isinstance(config, Mapping):
            return cls.from_dict(config)
        if not isinstance(config, cls):
            raise InputError(f"config must be a {cls.__name__} or a dict, got {type(config).__name__}")
        return config


@dataclass(frozen=True)
class SynthesisConfig(SynthesizerConfig):
    """Every number of sample-and-close synthesis. Lengths in metres, angles in radians.

    Budget: stop after `max_attempts` candidates; from `give_up_after` candidates on, stop
    as soon as the grasps still wanted are out of reach within that budget even at
    `reach_optimism` times the acceptance so far (which rises as found grasps are refined);
    with no grasp at all, the object is out of the hand's reach. `sim` holds
    SimConfig fields that differ from the defaults; the stored grasps re-simulate under
    exactly that configuration.
    """

    max_attempts: int = 20000
    give_up_after: int = 1500  # candidates before the reach of the goal is judged
    reach_optimism: float = 2.0
    local_fraction: float = 0.5  # share of candidates that perturb a grasp already found
    aim_spread: float = 0.2  # std of the aim point, as a fraction of the object's extents
    palm_shift: float = 0.03  # the grasp centre moved up to this far in the palm plane
    gap: tuple = (0.0, 0.015)  # palm clearance after the slide, drawn uniformly
    preshape: tuple = (0.0, 0.3)  # blend from the pre-grasp toward the closed configuration
    joint_noise: float = 0.1  # each free joint moved by up to this fraction of its range
    slide_step: float = 0.004  # contact search step of the slide along the approach
    closing_steps: int = 24  # steps from the pre-shape to the joint limits
    refine_steps: int = 3  # bisections of the slide and of each finger's stop
    min_fingers: int = 2  # fingers (not the palm) touching the object, before and after
    max_penetration_depth: float = 0.005  # kept grasps penetrate the object less than this
    penetration_pitch: float = 0.005  # voxel size of the recorded penetration volume
    perturb_direction: float = 0.15  # std of a local perturbation of the approach (radians)
    perturb_roll: float = 0.2
    perturb_aim: float = 0.01
    perturb_palm: float = 0.005
    perturb_joints: float = 0.3  # std, in units of joint_noise
    sim: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        for name in ("max_attempts", "give_up_after", "closing_steps", "refine_steps", "min_fingers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise InputError(f"SynthesisConfig.{name} must be a non-negative integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.closing_steps < 1:
            raise InputError("SynthesisConfig.closing_steps must be at least 1")
        for name in ("aim_spread", "palm_shift", "joint_noise", "reach_optimism", "max_penetration_depth", "perturb_direction",
                     "perturb_roll", "perturb_aim", "perturb_palm", "perturb_joints"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < 0:
                raise InputError(f"SynthesisConfig.{name} must be a non-negative number, got {value!r}")
        for name in ("slide_step", "penetration_pitch"):
            if not getattr(self, name) > 0:
                raise InputError(f"SynthesisConfig.{name} must be positive, got {getattr(self, name)!r}")
        if not 0 <= self.local_fraction <= 1:
            raise InputError(f"SynthesisConfig.local_fraction must be in [0, 1], got {self.local_fraction!r}")
        for name in ("gap", "preshape"):
            try:
                low, high = (float(v) for v in getattr(self, name))
            except (TypeError, ValueError):
                raise InputError(f"SynthesisConfig.{name} must be a (low, high) pair") from None
            if not 0 <= low <= high:
                raise InputError(f"SynthesisConfig.{name} must satisfy 0 <= low <= high, got {getattr(self, name)!r}")
            object.__setattr__(self, name, (low, high))
        if not 0 <= self.preshape[1] <= 1:
            raise InputError("SynthesisConfig.preshape must lie in [0, 1]")
        object.__setattr__(self, "sim", dict(self.sim))
        self.sim_config()  # unknown or bad SimConfig fields fail here, not in a worker


def budget_spent(config, attempts: int, kept: int, required: int) -> str:
    """Why a search with `config`'s budget (max_attempts, give_up_after, reach_optimism)
    stops now, or "" to go on: "attempt budget spent", or "out of reach" once the grasps
    still required are out of reach even at reach_optimism times the acceptance so far."""
    if attempts >= config.max_attempts:
        return "attempt budget spent"
    if attempts >= config.give_up_after:
        rate = config.reach_optimism * kept / attempts
        if kept + rate * (config.max_attempts - attempts) < required:
            return "out of reach"
    return ""


def judge_candidate(simulator, frames, min_fingers: int, position, quat, theta) -> tuple:
    """(GraspResult, fingers touching at the end, "" if kept else why not) of one candidate,
    simulated up to its first failed gravity direction (the same verdict, sooner)."""
    result = simulator.evaluate_one(position, quat, theta, stop_at_failure=True)
    fingers = len(frames.fingers_of(result.touching_links))
    if not result.success:
        return result, fingers, result.reason or "failed"
    if fingers < min_fingers:
        return result, fingers, "held by too few fingers"
    return result, fingers, ""


def _sim_fields(values: Mapping[str, Any]) -> dict:
    """SimConfig keyword values from JSON (lists back to the tuples SimConfig holds)."""
    return {k: tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
            for k, v in dict(values).items()}


def _jsonable(value):
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclass
class SynthesisResult:
    """The grasps found on one object, with per-grasp metrics and what it took.

    grasps: nicag.Grasp (M,) float64, wrist pose in the object frame. metrics: {name: (M,)
    array}: the simulation's `SIM_METRICS`, `touching_fingers` (fingers on the object at
    the end), `penetration_depth` (m) and `penetration_volume` (m^3) at the grasp pose, and
    `refined` (1 if found by perturbing an earlier grasp). attempts: candidates drawn;
    simulated: candidates simulated; rejections: {reason: count} of the rest. stopped:
    why the search ended ("enough grasps", "attempt budget spent", "out of reach").
    """

    object_name: str
    grasps: Any
    metrics: dict
    attempts: int
    simulated: int
    rejections: dict
    seconds: float
    seed: int
    stopped: str = ""

    def __len__(self) -> int:
        return len(self.grasps)

    @property
    def acceptance(self) -> float:
        """Kept grasps per candidate drawn."""
        return len(self) / self.attempts if self.attempts else 0.0

    @property
    def simulated_acceptance(self) -> float:
        """Kept grasps per candidate simulated."""
        return len(self) / self.simulated if self.simulated else 0.0


# ---- small rotation helpers (numpy, one rotation at a time) -------------------------------
def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a to unit vector b."""
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:  # opposite: half a turn about any axis normal to a
        axis = np.cross(a, (1.0, 0.0, 0.0) if abs(a[0]) < 0.9 else (0.0, 1.0, 0.0))
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = _skew(v)
    return np.eye(3) + k + k @ k / (1 + c)


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = _skew(axis)
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _quaternion(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix."""
    import torch

    from nicag.rotations import matrix_to_quat

    return matrix_to_quat(torch.as_tensor(m, dtype=torch.float64)).numpy()


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@dataclass
class _Candidate:
    """The random choices behind one candidate, kept to perturb it later."""

    direction: np.ndarray
    roll: float
    aim: np.ndarray
    palm: np.ndarray  # shift of the grasp centre in the palm plane (2,)
    gap: float
    blend: float
    noise: np.ndarray  # (dof,) in [-1, 1]


class Synthesizer:
    """What a synthesizer plugin is built from: `Synthesizer(hand, config)` with hand a
    Hand, HandSpec or registered name and config a `config_class`, a dict of its fields,
    or None for the defaults; `synthesize(obj, n_grasps, seed, ...)` -> SynthesisResult."""

    config_class: type = SynthesizerConfig

    def __init__(self, hand, config=None):
        from nicag.data.hand_frames import hand_frames
        from nicag.hand import load_hand

        self.hand = load_hand(hand)
        self.config = self.config_class.coerce(config)
        self.frames = hand_frames(self.hand)


class SampleAndClose(Synthesizer):
    """Sample-and-close grasp synthesis (the `sample_and_close` synthesizer; see the module
    docstring for the algorithm), configured by a SynthesisConfig."""

    config_class = SynthesisConfig

    def __init__(self, hand, config: SynthesisConfig | Mapping | None = None):
        super().__init__(hand, config)
        spec = self.hand.spec
        self._span = np.where(np.isfinite(spec.upper - spec.lower), spec.upper - spec.lower, math.pi)
        # closing ends at the limit each joint closes toward; spread joints keep their pre-shape
        self._limit = np.where(self.frames.closing > 0, spec.upper, np.where(self.frames.closing < 0, spec.lower, np.nan))
        basis = np.linalg.svd(self.frames.approach[None])[2]
        self._palm_plane = basis[1:3]  # two unit vectors normal to the approach

    # ---- candidates ------------------------------------------------------------------------
    def _draw(self, rng: np.random.Generator, extents: np.ndarray) -> _Candidate:
        c = self.config
        return _Candidate(
            direction=_unit(rng.normal(size=3)),
            roll=float(rng.uniform(0, 2 * math.pi)),
            aim=rng.normal(size=3) * c.aim_spread * extents,
            palm=rng.uniform(-1, 1, 2) * c.palm_shift,
            gap=float(rng.uniform(*c.gap)),
            blend=float(rng.uniform(*c.preshape)),
            noise=rng.uniform(-1, 1, self.hand.spec.dof),
        )

    def _perturb(self, rng: np.random.Generator, base: _Candidate) -> _Candidate:
        c = self.config
        return _Candidate(
            direction=_unit(base.direction + rng.normal(size=3) * c.perturb_direction),
            roll=float(base.roll + rng.normal() * c.perturb_roll),
            aim=base.aim + rng.normal(size=3) * c.perturb_aim,
            palm=base.palm + rng.normal(size=2) * c.perturb_palm,
            gap=float(rng.uniform(*c.gap)),
            blend=float(rng.uniform(*c.preshape)),
            noise=np.clip(base.noise + rng.normal(size=base.noise.shape) * c.perturb_joints, -1, 1),
        )

    def _preshape(self, cand: _Candidate) -> np.ndarray:
        spec = self.hand.spec
        theta = spec.pregrasp + cand.blend * (spec.closed - spec.pregrasp) + cand.noise * self.config.joint_noise * self._span
        return spec.couple(np.clip(theta, spec.lower, spec.upper))

    def _place(self, scene, cand: _Candidate, radius: float):
        """(position, quaternion, pre-shape) of the hand slid onto the object, or None."""
        c, frames = self.config, self.frames
        d = cand.direction
        rotation = _axis_rotation(d, cand.roll) @ _rotation_between(frames.approach, d)
        quat = _quaternion(rotation)
        aim = cand.aim - (cand.aim @ d) * d
        centre = rotation @ (frames.centre + cand.palm @ self._palm_plane)
        preshape = self._preshape(cand)

        def position(s: float) -> np.ndarray:
            return aim + s * d - centre

        far = radius + frames.reach + c.slide_step
        s = -far
        if scene.hand_touches_object(position(s), quat, preshape):
            return None
        while not scene.hand_touches_object(position(s + c.slide_step), quat, preshape):
            s += c.slide_step
            if s > far:
                return None  # the line misses the object
        low, high = s, s + c.slide_step
        for _ in range(c.refine_steps):
            mid = (low + high) / 2
            if scene.hand_touches_object(position(mid), quat, preshape):
                high = mid
            else:
                low = mid
        return position(low - cand.gap), quat, preshape

    def _close(self, scene, position, quat, preshape) -> tuple[np.ndarray, int]:
        """(theta, fingers on the object): every finger closed alone to its last clear pose."""
        spec, frames, c = self.hand.spec, self.frames, self.config
        target = np.where(np.isnan(self._limit), preshape, self._limit)
        finger = frames.finger_index()
        names = list(frames.fingers)
        n = len(names)

        def theta_at(progress: np.ndarray) -> np.ndarray:
            return spec.couple(preshape + progress[finger] * (target - preshape))

        def touching(progress: np.ndarray) -> np.ndarray:
            scene.hand_touches_object(position, quat, theta_at(progress))
            geoms, _ = scene.hand_object_contacts()
            hit = frames.fingers_of(scene.geom_link(g) for g in geoms)
            return np.array([name in hit for name in names])

        low, high = np.zeros(n), np.ones(n)
        stopped = np.zeros(n, dtype=bool)
        steps = c.closing_steps
        for k in range(1, steps + 1):
            hit = touching(np.where(stopped, low, k / steps))
            new = hit & ~stopped
            high[new] = k / steps
            low[~stopped & ~hit] = k / steps
            stopped |= new
            if stopped.all():
                break
        for _ in range(c.refine_steps):
            mid = (low + high) / 2
            hit = touching(np.where(stopped, mid, low))
            high = np.where(stopped & hit, mid, high)
            low = np.where(stopped & ~hit, mid, low)
        return theta_at(low), int(stopped.sum())

    # ---- the loop ----------------------------------------------------------------------------
    def synthesize(self, obj, n_grasps: int, seed: int = 0, progress: bool = True,
                   callback: Callable[[int, int], None] | None = None, required: int | None = None) -> SynthesisResult:
        """Find up to `n_grasps` grasps of `obj` (a GraspObject or trimesh.Trimesh).

        Stops early at the config's attempt budget, or once `required` grasps (default 1)
        are out of reach within it (see SynthesisConfig). `callback(found, attempts)` is
        called after every candidate (progress reporting from worker processes).
        """
        import torch

        from nicag.contact import ContactEvaluator
        from nicag.grasp import Grasp
        from nicag.objects import as_object
        from nicag.sim import GraspSimulator

        if isinstance(n_grasps, bool) or not isinstance(n_grasps, (int, np.integer)) or n_grasps < 0:
            raise InputError(f"n_grasps must be a non-negative integer, got {n_grasps!r}")
        obj = as_object(obj)
        c, frames = self.config, self.frames
        start = time.perf_counter()
        rng = np.random.default_rng(int(seed))
        contact = ContactEvaluator(self.hand, obj, pitch=c.penetration_pitch)
        simulator = GraspSimulator(self.hand, obj, c.sim_config(), contact=contact)
        scene = simulator.scene
        radius = float(np.linalg.norm(obj.mesh.vertices, axis=1).max())
        extents = np.asarray(obj.extents, dtype=np.float64)

        found: list[_Candidate] = []
        rows: list[tuple] = []
        rejections: dict[str, int] = {}
        attempts = simulated = 0

        def reject(reason: str) -> None:
            rejections[reason] = rejections.get(reason, 0) + 1

        from tqdm.auto import tqdm

        required = 1 if required is None else max(1, min(int(required), int(n_grasps)))

        bar = tqdm(total=int(n_grasps), desc=obj.name, unit="grasp", disable=not progress, dynamic_ncols=True, leave=False)
        try:
            stopped = "enough grasps"
            while len(rows) < n_grasps:
                if over := budget_spent(c, attempts, len(rows), required):
                    stopped = over
                    break
                attempts += 1
                refined = bool(found) and rng.uniform() < c.local_fraction
                cand = self._perturb(rng, found[rng.integers(len(found))]) if refined else self._draw(rng, extents)
                scene.reset()  # the object back at the origin after the last simulation
                placed = self._place(scene, cand, radius)
                if placed is None:
                    reject("no clear approach")
                else:
                    position, quat, preshape = placed
                    theta, on_object = self._close(scene, position, quat, preshape)
                    if on_object < c.min_fingers:
                        reject("too few fingers close on the object")
                    else:
                        simulated += 1
                        result, fingers, why = judge_candidate(simulator, frames, c.min_fingers, position, quat, theta)
                        if why:
                            reject(why)
                        else:
                            grasp = Grasp(torch.tensor(position[None]), torch.tensor(quat[None]), torch.tensor(theta[None]))
                            depth = float(contact.penetration_depth(grasp)[0])
                            if depth >= c.max_penetration_depth:
                                reject("penetration")
                            else:
                                volume = float(contact.penetration_volume(grasp)[0])
                                found.append(cand)
                                rows.append((position, quat, theta, result, fingers, depth, volume, refined))
                                bar.update(1)
                if progress and attempts % 20 == 0:
                    elapsed = max(time.perf_counter() - start, 1e-9)
                    bar.set_postfix(rate=f"{len(rows) / elapsed:.2f}/s", accept=f"{len(rows) / attempts:.1%}")
                if callback is not None:
                    callback(len(rows), attempts)
        finally:
            bar.close()
        return SynthesisResult(
            object_name=obj.name,
            grasps=_grasps(rows, self.hand.spec.dof),
            metrics=_metrics(rows),
            attempts=attempts,
            simulated=simulated,
            rejections=dict(sorted(rejections.items())),
            seconds=time.perf_counter() - start,
            seed=int(seed),
            stopped=stopped,
        )


def _grasps(rows, dof: int):
    import torch

    from nicag.grasp import Grasp

    if not rows:
        return Grasp(*(torch.zeros(0, n, dtype=torch.float64) for n in (3, 4, dof)))
    t, q, theta = (torch.tensor(np.array([r[k] for r in rows]), dtype=torch.float64) for k in range(3))
    return Grasp(t, q, theta)


def _metrics(rows) -> dict:
    metrics = {name: np.array([float(getattr(r[3], name, math.nan)) for r in rows], dtype=np.float64)
               for name in SIM_METRICS}
    metrics["contacts"] = metrics["contacts"].astype(np.int64)
    metrics["touching_fingers"] = np.array([r[4] for r in rows], dtype=np.int64)
    metrics["penetration_depth"] = np.array([r[5] for r in rows], dtype=np.float64)
    metrics["penetration_volume"] = np.array([r[6] for r in rows], dtype=np.float64)
    metrics["refined"] = np.array([r[7] for r in rows], dtype=np.int8)
    return metrics
