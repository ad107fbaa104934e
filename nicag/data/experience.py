"""GraspExperience: one object's point cloud and grasps, split 6:2:2 into train, val and test."""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from nicag.errors import InputError

SPLITS = ("train", "val", "test")
SPLIT_RATIOS = (0.6, 0.2, 0.2)
DEFAULT_POINTS = 1024


def object_seed(name: str, base_seed: int = 0) -> int:
    """A seed for one object: stable across runs, machines and Python versions (sha256 of
    the base seed and the name), so adding objects never changes another object's data."""
    digest = hashlib.sha256(f"{int(base_seed)}:{name}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


def split_labels(n: int, seed: int, ratios: tuple = SPLIT_RATIOS) -> np.ndarray:
    """(n,) int8 labels 0 train, 1 val, 2 test, in proportions `ratios`, randomly placed.

    Counts are round(n * ratio) for train and val (the rest is test), so every split of
    a set of 5 or more grasps is non-empty. The same (n, seed) gives the same labels.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise InputError(f"split_labels needs a non-negative count, got {n!r}")
    ratios = tuple(float(r) for r in ratios)
    if len(ratios) != 3 or min(ratios) < 0 or abs(sum(ratios) - 1) > 1e-9:
        raise InputError(f"split ratios must be three non-negative numbers summing to 1, got {ratios}")
    n_train = int(round(n * ratios[0]))
    n_val = min(int(round(n * ratios[1])), n - n_train)
    labels = np.full(int(n), 2, dtype=np.int8)
    order = np.random.default_rng([int(seed), 1]).permutation(int(n))
    labels[order[:n_train]] = 0
    labels[order[n_train:n_train + n_val]] = 1
    return labels


def split_code(split: str) -> int:
    """0, 1 or 2 for 'train', 'val' or 'test'; InputError for anything else."""
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}; splits: {', '.join(SPLITS)}")
    return SPLITS.index(split)


@dataclass
class GraspExperience:
    """One object's experience: what the learner sees while that object is current.

    name: the object's name. points (N, 3) float32: points on the object's surface, in the
    object frame (the frame of the grasps). grasps: nicag.Grasp (M,) float64. metrics:
    {name: (M,) array} from synthesis (or import). split (M,) int8: 0 train, 1 val, 2 test.
    seed: the object's seed (its splits and cloud are drawn from it). mesh_vertices (V, 3)
    and mesh_faces (F, 3), density (kg/m^3): the object itself, for simulation and pictures.
    """

    name: str
    points: np.ndarray
    grasps: object
    split: np.ndarray
    metrics: dict = field(default_factory=dict)
    seed: int = 0
    mesh_vertices: np.ndarray | None = None
    mesh_faces: np.ndarray | None = None
    density: float | None = None

    def __post_init__(self):
        from nicag.grasp import Grasp

        if not isinstance(self.grasps, Grasp) or len(self.grasps.batch_shape) != 1:
            raise InputError(f"experience {self.name!r}: grasps must be a nicag.Grasp of shape (M,)")
        self.points = np.asarray(self.points)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise InputError(f"experience {self.name!r}: points must be (N, 3), got {self.points.shape}")
        self.split = np.asarray(self.split, dtype=np.int8)
        if self.split.shape != (len(self.grasps),):
            raise InputError(f"experience {self.name!r}: split must have one label per grasp")
        if len(self.split) and not np.isin(self.split, (0, 1, 2)).all():
            raise InputError(f"experience {self.name!r}: split labels must be 0, 1 or 2")
        for key, value in self.metrics.items():
            if np.shape(value) != (len(self.grasps),):
                raise InputError(f"experience {self.name!r}: metric {key!r} must have one value per grasp")

    @classmethod
    def from_synthesis(cls, obj, result, points: int = DEFAULT_POINTS, seed: int | None = None) -> "GraspExperience":
        """The experience of a GraspObject and the SynthesisResult of its grasps.

        The cloud (`points` points, evenly spread on the surface) and the splits are drawn
        from `seed` (default: the result's seed).
        """
        seed = result.seed if seed is None else int(seed)
        cloud = obj.sample_surface(int(points), seed=int(seed)).astype(np.float32)
        return cls(
            name=obj.name, points=cloud, grasps=result.grasps, split=split_labels(len(result.grasps), seed),
            metrics=dict(result.metrics), seed=seed, mesh_vertices=np.asarray(obj.mesh.vertices, dtype=np.float64),
            mesh_faces=np.asarray(obj.mesh.faces, dtype=np.int64), density=float(obj.density),
        )

    def __len__(self) -> int:
        return len(self.grasps)

    def __repr__(self) -> str:
        counts = ", ".join(f"{s} {int((self.split == k).sum())}" for k, s in enumerate(SPLITS))
        return f"GraspExperience({self.name!r}, {len(self)} grasps: {counts}; {len(self.points)} points)"

    def with_points(self, count: int) -> "GraspExperience":
        """A copy whose cloud is `count` of this cloud's points, a random subset fixed by the
        experience's seed (an even sample of the surface stays an even sample); the same
        experience when it has that many or fewer."""
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise InputError(f"experience {self.name!r}: a cloud needs a positive number of points, got {count!r}")
        if count >= len(self.points):
            return self
        keep = np.sort(np.random.default_rng([int(self.seed), 2]).permutation(len(self.points))[:int(count)])
        return dataclasses.replace(self, points=self.points[keep])

    def indices(self, split: str) -> np.ndarray:
        """Indices of the grasps in a split ('train', 'val' or 'test'), ascending."""
        return np.flatnonzero(self.split == split_code(split))

    def grasps_of(self, split: str):
        """The grasps (nicag.Grasp) of one split."""
        import torch

        return self.grasps[torch.as_tensor(self.indices(split))]

    def samples(self, split: str, dtype=None):
        """The split as a nicag.data.SampleSet: this one cloud and its grasps (float32 by default)."""
        import torch

        from nicag.data.samples import SampleSet

        dtype = dtype or torch.float32
        grasps = self.grasps_of(split).to(dtype=dtype)
        fields = None if self.mesh_vertices is None or self.mesh_faces is None else self.field().to(dtype)
        return SampleSet(torch.as_tensor(self.points, dtype=dtype)[None], torch.zeros(len(grasps), dtype=torch.long), grasps,
                         fields)

    def field(self):
        """The object's signed distance field (a one-object FieldStack), made once per mesh."""
        return object_field(self.mesh_vertices, self.mesh_faces)

    def object(self):
        """The object as a GraspObject (from the stored mesh, in the grasps' frame)."""
        import trimesh

        from nicag.objects import GraspObject

        if self.mesh_vertices is None or self.mesh_faces is None:
            raise InputError(f"experience {self.name!r} holds no mesh")
        mesh = trimesh.Trimesh(np.asarray(self.mesh_vertices, dtype=np.float64), np.asarray(self.mesh_faces), process=False)
        kwargs = {} if self.density is None else {"density": float(self.density)}
        return GraspObject(self.name, mesh, center=False, repair=False, source="dataset", **kwargs)

    def metric_summary(self) -> Mapping[str, float]:
        """{metric: mean over the grasps} (NaN-free metrics only)."""
        return {k: float(np.mean(v)) for k, v in self.metrics.items() if len(v) and np.isfinite(v).all()}


_FIELDS: dict = {}


def object_field(vertices: np.ndarray, faces: np.ndarray):
    """The FieldStack of one closed mesh, cached by the mesh's bytes (an experience is read
    again at every phase of a stream; its field is made once)."""
    import trimesh

    from nicag.energy.object_field import FieldStack

    vertices, faces = np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int64)
    key = hashlib.sha256(vertices.tobytes() + faces.tobytes()).hexdigest()
    if key not in _FIELDS:
        if len(_FIELDS) >= 512:
            _FIELDS.clear()
        _FIELDS[key] = FieldStack.from_mesh(trimesh.Trimesh(vertices, faces, process=False))
    return _FIELDS[key]
