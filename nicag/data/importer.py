"""Grasps brought by the user (the paper's data, another planner's output) into the dataset format.

Per object: a mesh and three arrays in the mesh's frame, in metres after `scale`:

    t      (M, 3)    wrist (hand base frame) position
    q      (M, 4)    wrist orientation, unit quaternion w, x, y, z
    theta  (M, dof)  joint angles in the hand's joint order (`hand.spec.joint_names`), radians

`import_grasps` adds one object; `import_folder` reads a folder holding, per object, an
`.npz` with those arrays (and optionally more (M,) arrays, kept as metrics) beside a mesh
file of the same stem (.obj, .stl, .ply or .off). With `center` (the default) the object
is moved to its centre of mass, as nicag's own objects are, and the grasps with it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from nicag.data.errors import DatasetError
from nicag.data.experience import DEFAULT_POINTS, SPLITS, GraspExperience, object_seed, split_labels
from nicag.errors import InputError
from nicag.folder_lock import folder_contents, holds_folder

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off")
GRASP_ARRAYS = ("t", "q", "theta")


def _object(mesh, name: str | None, scale: float, center: bool, density: float | None):
    import trimesh

    from nicag.objects import GraspObject, as_object
    from nicag.objects.core import DEFAULT_DENSITY

    if isinstance(mesh, (str, Path)):
        path = Path(mesh)
        if not path.is_file():
            raise InputError(f"mesh file {str(path)!r} does not exist")
        loaded = trimesh.load(str(path), force="mesh", process=False)
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise InputError(f"{path}: holds no triangle mesh")
        mesh = trimesh.Trimesh(np.asarray(loaded.vertices, dtype=np.float64) * float(scale), np.asarray(loaded.faces),
                               process=False)
        obj = GraspObject(name or path.stem, mesh, scale=float(scale), source=str(path), center=center,
                          density=DEFAULT_DENSITY if density is None else density)
        from nicag.objects.size import check_size

        check_size(obj.name, path, float(obj.extents.max()), obj.mass, float(scale))  # a file in other units
        return obj
    if isinstance(mesh, trimesh.Trimesh):
        scaled = mesh.copy()
        scaled.apply_scale(float(scale))
        return GraspObject(name or mesh.metadata.get("name") or "mesh", scaled, scale=float(scale),
                           source="<trimesh>", center=center, density=DEFAULT_DENSITY if density is None else density)
    if float(scale) != 1.0:
        raise InputError("a GraspObject is used as it is (its frame is the grasps' frame); leave scale at 1")
    return as_object(mesh, name, density=density)


def _shift(mesh, obj) -> np.ndarray:
    """How far the grasps' frame moved: the centring done here (none for a GraspObject)."""
    from nicag.objects import GraspObject

    return np.zeros(3) if isinstance(mesh, GraspObject) else np.asarray(obj.origin, dtype=np.float64)


def _grasp_arrays(t, q, theta, dof: int, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    arrays = []
    for key, value, width in (("t", t, 3), ("q", q, 4), ("theta", theta, dof)):
        value = np.asarray(value.detach().cpu() if hasattr(value, "detach") else value, dtype=np.float64)
        if value.ndim != 2 or value.shape[1] != width:
            what = f"{dof} joint angles for the hand" if key == "theta" else f"{width} columns"
            raise InputError(f"{name}: {key} must have shape (M, {width}) ({what}), got {value.shape}")
        if not np.isfinite(value).all():
            raise InputError(f"{name}: {key} contains NaN or inf")
        arrays.append(value)
    if not len(arrays[0]) == len(arrays[1]) == len(arrays[2]):
        raise InputError(f"{name}: t, q and theta must have one row per grasp, got {', '.join(str(len(a)) for a in arrays)}")
    norms = np.linalg.norm(arrays[1], axis=1, keepdims=True)
    if (norms < 1e-8).any():
        raise InputError(f"{name}: q contains zero quaternions")
    q = arrays[1] / norms
    q = np.where(q[:, :1] < 0, -q, q)  # q and -q are one rotation; keep w >= 0
    return arrays[0], q, arrays[2]


@holds_folder("out")
def import_grasps(out: str | Path, hand, mesh, t, q, theta, *, name: str | None = None, scale: float = 1.0,
                  center: bool = True, metrics: Mapping[str, np.ndarray] | None = None, points: int = DEFAULT_POINTS,
                  seed: int = 0, fix_couplings: bool = False, evaluate: bool = False, density: float | None = None,
                  replace: bool = False):
    """Add one object's grasps to the dataset in folder `out` (made if absent); returns it.

    mesh: a mesh file path, a trimesh.Trimesh or a GraspObject (used as it is, frame and
    all); t, q, theta as in the
    module docstring, in the mesh's frame (metres after multiplying the mesh by `scale`).
    Couplings that do not hold raise InputError unless `fix_couplings` sets the coupled
    joints from their sources. metrics: extra (M,) arrays kept with the grasps. evaluate:
    also record penetration depth and volume. replace: overwrite an object of that name.
    """
    import torch

    from nicag.grasp import Grasp
    from nicag.hand import load_hand

    hand = load_hand(hand)
    spec = hand.spec
    obj = _object(mesh, name, scale, center, density)
    origin = _shift(mesh, obj)
    t, q, theta = _grasp_arrays(t, q, theta, spec.dof, obj.name)
    t = t - origin  # the object moved by -origin when centred here; its grasps move with it
    coupled = spec.couple(theta)
    error = np.abs(coupled - theta).max(initial=0.0)
    if error > 1e-6:
        if not fix_couplings:
            raise InputError(f"{obj.name}: theta breaks the hand's couplings by up to {error:.3g} rad; "
                             "pass fix_couplings=True to set coupled joints from their sources")
        theta = coupled
    extra = {}
    for key, value in dict(metrics or {}).items():
        value = np.asarray(value)
        if value.shape != (len(t),):
            raise InputError(f"{obj.name}: metric {key!r} must have shape ({len(t)},), got {value.shape}")
        extra[str(key)] = value
    grasps = Grasp(torch.from_numpy(t), torch.from_numpy(q), torch.from_numpy(theta))
    if evaluate and len(grasps):
        from nicag.contact import ContactEvaluator

        evaluator = ContactEvaluator(hand, obj)
        extra["penetration_depth"] = evaluator.penetration_depth(grasps)
        extra["penetration_volume"] = evaluator.penetration_volume(grasps)
    seed_ = object_seed(obj.name, seed)
    experience = GraspExperience(
        name=obj.name, points=obj.sample_surface(int(points), seed=seed_).astype(np.float32), grasps=grasps,
        split=split_labels(len(grasps), seed_), metrics=extra, seed=seed_,
        mesh_vertices=np.asarray(obj.mesh.vertices, dtype=np.float64), mesh_faces=np.asarray(obj.mesh.faces, dtype=np.int64),
        density=float(obj.density),
    )
    return _add(out, hand, experience, int(points), replace, origin=origin, source=obj.source)


def _add(out, hand, experience: GraspExperience, points: int, replace: bool, origin, source: str):
    from nicag.data.storage import (GraspDataset, MANIFEST, OBJECTS_DIR, experience_file_name, hand_record,
                                    new_manifest, read_manifest, write_experience, write_manifest)
    from nicag.data.synthesis import _jsonable

    out = Path(out)
    if (out / MANIFEST).is_file():
        manifest = read_manifest(out)
        if manifest["hand"] != _jsonable(hand_record(hand)):
            raise DatasetError(f"{out}: holds grasps of hand {manifest['hand'].get('name')!r}, not {hand.spec.name!r}")
        if int(manifest.get("points", points)) != points:
            raise DatasetError(f"{out}: clouds have {manifest.get('points')} points, not {points}")
    else:
        if out.exists() and folder_contents(out):
            raise DatasetError(f"{out}: exists and is not a nicag dataset; choose an empty or new folder")
        manifest = new_manifest(hand, "nicag.data.import_grasps", {"imported": True}, {}, points)
    names = [e["name"] for e in manifest["experiences"]]
    if experience.name in names:
        if not replace:
            raise DatasetError(f"{out}: already holds {experience.name!r}; pass replace=True to overwrite it")
        old = manifest["experiences"].pop(names.index(experience.name))
        file = old["file"]
    else:
        taken = {e["file"].split("/", 1)[-1] for e in manifest["experiences"]}
        file = f"{OBJECTS_DIR}/{experience_file_name(experience.name, taken)}"
    digest, size = write_experience(out / file, experience)
    counts = {s: int((experience.split == k).sum()) for k, s in enumerate(SPLITS)}
    manifest["experiences"].append({"name": experience.name, "file": file, "sha256": digest, "bytes": size,
                                    "grasps": len(experience), "splits": counts, "seed": experience.seed,
                                    "source": source, "origin": [float(v) for v in origin]})
    manifest["order"] = [e["name"] for e in manifest["experiences"]]
    manifest["complete"] = True
    write_manifest(out, manifest)
    return GraspDataset(out)


@holds_folder("out")
def import_folder(out: str | Path, hand, folder: str | Path, *, scale: float = 1.0, center: bool = True,
                  points: int = DEFAULT_POINTS, seed: int = 0, fix_couplings: bool = False, evaluate: bool = False,
                  replace: bool = False):
    """Import every `<stem>.npz` of `folder` with the mesh `<stem>.obj|.stl|.ply|.off` beside
    it (see the module docstring); objects are named `<folder name>/<stem>`. Returns the dataset."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise InputError(f"{folder}: no .npz grasp files")
    dataset = None
    for file in files:
        meshes = [file.with_suffix(s) for s in MESH_SUFFIXES if file.with_suffix(s).is_file()]
        if not meshes:
            raise InputError(f"{file}: no mesh {file.stem}{'|'.join(MESH_SUFFIXES)} beside it")
        try:
            with np.load(file, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except Exception as exc:  # numpy raises several types for bad files
            raise InputError(f"{file}: not a readable .npz: {type(exc).__name__}: {exc}") from None
        missing = [k for k in GRASP_ARRAYS if k not in arrays]
        if missing:
            raise InputError(f"{file}: missing arrays {', '.join(missing)} (needs t, q, theta)")
        m = len(arrays["t"])
        metrics = {k: v for k, v in arrays.items() if k not in GRASP_ARRAYS and v.shape == (m,)}
        dataset = import_grasps(out, hand, meshes[0], arrays["t"], arrays["q"], arrays["theta"],
                                name=f"{folder.resolve().name}/{file.stem}", scale=scale, center=center,
                                metrics=metrics, points=points, seed=seed, fix_couplings=fix_couplings,
                                evaluate=evaluate, replace=replace)
    return dataset
