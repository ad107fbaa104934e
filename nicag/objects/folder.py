"""Object sets read from a directory of mesh files (.obj, .stl, .ply, .off).

Layouts understood:

- flat or nested files: `mug.stl`, `shapes/A0.obj` -> objects `<set>/mug`, `<set>/shapes/A0`
  (EGAD!'s `egad_train_set/processed_meshes/*.obj` reads this way);
- the published YCB layout, one folder per object with meshes of several qualities:
  `003_cracker_box/google_16k/textured.obj`, `003_cracker_box/poisson/textured.ply`, ...
  -> one object `<set>/003_cracker_box`, read from the best mesh there
  (google_16k, then google_64k, poisson, google_512k, tsdf).

Units (`scale`, `units`; see `nicag.objects.size`): the numbers of a file are metres
unless `scale` (metres per mesh unit: 0.001 for millimetres) or `units` ("m", "cm", "mm")
says otherwise; nothing is guessed. `scale="fit"` instead scales each mesh so that its
longest side is `size` metres (default 0.1). Every object read is then size-checked
(`check_size`): one under 1 cm or over 40 cm across, or under 1 g, is refused with an
ObjectSizeError naming the file, its size and the `--scale` that makes it plausible.

A mesh that is not watertight is repaired when that is safe (see `make_watertight`);
otherwise making that object raises ObjectError naming the file.
"""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path

import numpy as np
import trimesh

from nicag.errors import InputError, ObjectError
from nicag.objects.core import DEFAULT_DENSITY, GraspObject, ObjectSet
from nicag.objects.size import ObjectSizeError, check_size, mesh_scale, size_message, size_problem

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off")
DEFAULT_FIT_SIZE = 0.1  # metres, for scale="fit"
# YCB mesh folders and files, best first
YCB_FOLDERS = ("google_16k", "google_64k", "poisson", "google_512k", "tsdf")
YCB_FILES = ("textured.obj", "nontextured.ply", "textured.ply", "nontextured.stl")


def folder(
    path: str | Path,
    scale: float | str | None = None,
    pattern: str = "**/*",
    size: float = DEFAULT_FIT_SIZE,
    name: str | None = None,
    density: float = DEFAULT_DENSITY,
    units: str | None = None,
) -> ObjectSet:
    """The object set of the mesh files under `path` (see the module doc for layouts).

    `pattern` is a glob relative to `path` (default: every file, recursively); only
    files ending in .obj, .stl, .ply or .off are used. `scale` is metres per mesh unit
    (default 1.0) or "fit" (with `size`, metres); `units` ("m", "cm", "mm") is another way
    to give the scale. The set is named `name` or the directory's name.
    """
    root = Path(path).expanduser()
    if not root.is_dir():
        raise ObjectError(f"object folder {str(root)!r} is not a directory")
    scale = _resolve_scale(scale, units, size)
    set_name = name or root.resolve().name or "folder"
    chosen = _mesh_files(root, pattern)
    if not chosen:
        raise ObjectError(f"no {'/'.join(MESH_SUFFIXES)} files match {pattern!r} under {str(root)!r}")
    makers = []
    for object_id, file in sorted(chosen.items()):
        full = f"{set_name}/{object_id}"
        makers.append((full, partial(load_mesh_file, file, scale=scale, size=size, name=full, density=density)))
    params = {"path": str(root), "scale": scale, "pattern": pattern, "size": float(size), "name": set_name}
    if units is not None:
        params["units"] = units
    return ObjectSet(set_name, makers, params=params)


def check_folder_sizes(
    path: str | Path,
    scale: float | str | None = None,
    pattern: str = "**/*",
    size: float = DEFAULT_FIT_SIZE,
    name: str | None = None,
    density: float = DEFAULT_DENSITY,
    units: str | None = None,
) -> None:
    """Read every mesh `folder(...)` with these arguments would use and raise one
    ObjectSizeError naming each whose largest extent is not plausible (1-40 cm) at that
    scale, before any object is made (its mass is checked when it is made)."""
    objects = folder(path, scale=scale, pattern=pattern, size=size, name=name, density=density, units=units)
    root = Path(path).expanduser()
    factor_rule = objects.params["scale"]
    refused = []
    for object_id, file in sorted(_mesh_files(root, pattern).items()):
        mesh = _read(file, f"{objects.name}/{object_id}")
        longest = float(np.ptp(mesh.vertices, axis=0).max())
        factor = rescale_factor(longest, factor_rule, size)
        if size_problem(longest * factor, math.inf):
            scaled = abs(float(mesh.volume)) * factor ** 3 * density
            refused.append(size_message(f"{objects.name}/{object_id}", file, longest * factor, scaled, factor))
    if refused:
        raise ObjectSizeError(f"{len(refused)} of {len(objects)} meshes under {str(root)!r} are not a plausible "
                              f"size: " + "; ".join(refused))


def _read(path: Path, name: str) -> trimesh.Trimesh:
    """The triangle mesh of a file, its vertices checked finite (ObjectError naming `name`)."""
    try:
        options = {"skip_materials": True} if path.suffix.lower() == ".obj" else {}  # geometry is all we use
        mesh = trimesh.load(str(path), force="mesh", process=False, **options)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ObjectError(f"{name}: cannot read {str(path)!r}: {type(exc).__name__}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ObjectError(f"{name}: {str(path)!r} holds no triangle mesh")
    if not np.isfinite(np.asarray(mesh.vertices, dtype=np.float64)).all():
        raise ObjectError(f"{name} ({path}): some vertices have NaN or infinite coordinates")
    return mesh


def load_mesh_file(
    path: str | Path,
    scale: float | str | None = None,
    size: float = DEFAULT_FIT_SIZE,
    name: str | None = None,
    density: float = DEFAULT_DENSITY,
    units: str | None = None,
) -> GraspObject:
    """One mesh file as a centred GraspObject, scaled by `scale` or `units` (metres by
    default; "fit": longest side `size` metres) and size-checked (see module doc)."""
    path = Path(path)
    scale = _resolve_scale(scale, units, size)
    name = name or path.stem
    if not path.is_file():
        raise ObjectError(f"{name}: mesh file {str(path)!r} does not exist")
    mesh = _read(path, name)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    longest = float(np.ptp(vertices, axis=0).max())
    factor = rescale_factor(longest, scale, size)
    mesh = trimesh.Trimesh(vertices=vertices * factor, faces=np.asarray(mesh.faces), process=False)
    # a mesh in other units is refused by its size before any repair is tried on it
    if size_problem(longest * factor, math.inf):  # (its mass is exact only once it is watertight)
        check_size(name, path, longest * factor, abs(float(mesh.volume)) * density, factor)
    params = {"file": str(path), "scale": scale, "size": float(size)}
    try:
        obj = GraspObject(name, mesh, scale=factor, source=str(path), params=params, density=density)
    except ObjectError as exc:
        raise ObjectError(f"{exc} (file {path})") from None
    check_size(name, path, float(obj.extents.max()), obj.mass, factor)
    return obj


def rescale_factor(longest_side: float, scale: float | str = 1.0, size: float = DEFAULT_FIT_SIZE) -> float:
    """The factor applied to a mesh whose longest side is `longest_side` file units."""
    scale = _resolve_scale(scale, None, size)
    if scale == "fit":
        if longest_side <= 0:
            raise ObjectError("a mesh with no extent cannot be fitted to a size")
        return float(size) / longest_side
    return float(scale)


def _resolve_scale(scale, units, size) -> float | str:
    """"fit", or metres per mesh unit from `scale` and `units` (InputError naming a bad one)."""
    if not isinstance(size, (int, float, np.floating, np.integer)) or not np.isfinite(size) or size <= 0:
        raise InputError(f"size must be a positive number of metres, got {size!r}")
    if scale == "fit":
        if units is not None:
            raise InputError(f"scale 'fit' sets the size itself; units {units!r} cannot be given with it")
        return "fit"
    if isinstance(scale, str):
        raise InputError(f"scale must be a positive number of metres per mesh unit or 'fit', got {scale!r} "
                         f"(units: give units='mm', 'cm' or 'm')")
    return mesh_scale(scale, units)


def _mesh_files(root: Path, pattern: str) -> dict[str, Path]:
    """Object id -> file of the mesh files matching `pattern` under `root`."""
    files = sorted(p for p in root.glob(pattern) if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
    return _choose_files(root, files)


def _choose_files(root: Path, files: list[Path]) -> dict[str, Path]:
    """Object id -> file: one per YCB object folder (its best mesh), one per other file."""
    chosen: dict[str, tuple[tuple[int, int], Path]] = {}
    for file in files:
        relative = file.relative_to(root)
        if file.parent.name in YCB_FOLDERS and len(relative.parts) >= 3:
            object_id = relative.parent.parent.as_posix()
            rank = (YCB_FOLDERS.index(file.parent.name),
                    YCB_FILES.index(file.name) if file.name in YCB_FILES else len(YCB_FILES))
        elif file.parent.name in YCB_FOLDERS and len(relative.parts) == 2:
            object_id = root.resolve().name  # `path` is one YCB object's own folder
            rank = (YCB_FOLDERS.index(file.parent.name),
                    YCB_FILES.index(file.name) if file.name in YCB_FILES else len(YCB_FILES))
        else:
            object_id = relative.with_suffix("").as_posix()
            rank = (0, 0)
        if object_id in chosen and chosen[object_id][0] <= rank:
            if chosen[object_id][0] == rank and rank == (0, 0):  # mug.obj beside mug.stl
                object_id = relative.as_posix()
            else:
                continue
        chosen[object_id] = (rank, file)
    return {object_id: file for object_id, (_, file) in chosen.items()}
