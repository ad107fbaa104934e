"""Object sets read from a directory of mesh files (.obj, .stl, .ply, .off).

Layouts understood:

- flat or nested files: `mug.stl`, `shapes/A0.obj` -> objects `<set>/mug`, `<set>/shapes/A0`
  (EGAD!'s `egad_train_set/processed_meshes/*.obj` reads this way);
- the published YCB layout, one folder per object with meshes of several qualities:
  `003_cracker_box/google_16k/textured.obj`, `003_cracker_box/poisson/textured.ply`, ...
  -> one object `<set>/003_cracker_box`, read from the best mesh there
  (google_16k, then google_64k, poisson, google_512k, tsdf).

Rescaling (`scale`):

- a number: every mesh is multiplied by it (0.001 for files in millimetres);
- "auto" (default): units are guessed per file from its longest side: up to
  `AUTO_METRE_LIMIT` (1.5) units it is taken as metres and kept, above it as millimetres
  and multiplied by 0.001. YCB (metres) is kept; EGAD! (millimetres) is scaled down;
- "fit": each mesh is scaled so that its longest side is `size` metres (default 0.1).

A mesh that is not watertight is repaired when that is safe (see `make_watertight`);
otherwise making that object raises ObjectError naming the file.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np
import trimesh

from nicag.errors import InputError, ObjectError
from nicag.objects.core import DEFAULT_DENSITY, GraspObject, ObjectSet

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off")
AUTO_METRE_LIMIT = 1.5  # longest side, in file units, above which "auto" reads millimetres
DEFAULT_FIT_SIZE = 0.1  # metres, for scale="fit"
# YCB mesh folders and files, best first
YCB_FOLDERS = ("google_16k", "google_64k", "poisson", "google_512k", "tsdf")
YCB_FILES = ("textured.obj", "nontextured.ply", "textured.ply", "nontextured.stl")


def folder(
    path: str | Path,
    scale: float | str = "auto",
    pattern: str = "**/*",
    size: float = DEFAULT_FIT_SIZE,
    name: str | None = None,
    density: float = DEFAULT_DENSITY,
) -> ObjectSet:
    """The object set of the mesh files under `path` (see the module doc for layouts).

    `pattern` is a glob relative to `path` (default: every file, recursively); only
    files ending in .obj, .stl, .ply or .off are used. `scale` is a number, "auto" or
    "fit" (with `size`, metres). The set is named `name` or the directory's name.
    """
    root = Path(path).expanduser()
    if not root.is_dir():
        raise ObjectError(f"object folder {str(root)!r} is not a directory")
    _check_scale(scale, size)
    set_name = name or root.resolve().name or "folder"
    files = sorted(p for p in root.glob(pattern) if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
    chosen = _choose_files(root, files)
    if not chosen:
        raise ObjectError(f"no {'/'.join(MESH_SUFFIXES)} files match {pattern!r} under {str(root)!r}")
    makers = []
    for object_id, file in sorted(chosen.items()):
        full = f"{set_name}/{object_id}"
        makers.append((full, partial(load_mesh_file, file, scale=scale, size=size, name=full, density=density)))
    params = {"path": str(root), "scale": scale, "pattern": pattern, "size": float(size), "name": set_name}
    return ObjectSet(set_name, makers, params=params)


def load_mesh_file(
    path: str | Path,
    scale: float | str = "auto",
    size: float = DEFAULT_FIT_SIZE,
    name: str | None = None,
    density: float = DEFAULT_DENSITY,
) -> GraspObject:
    """One mesh file as a centred GraspObject, rescaled by the rule `scale` (see module doc)."""
    path = Path(path)
    _check_scale(scale, size)
    name = name or path.stem
    if not path.is_file():
        raise ObjectError(f"{name}: mesh file {str(path)!r} does not exist")
    try:
        options = {"skip_materials": True} if path.suffix.lower() == ".obj" else {}  # geometry is all we use
        mesh = trimesh.load(str(path), force="mesh", process=False, **options)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ObjectError(f"{name}: cannot read {str(path)!r}: {type(exc).__name__}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ObjectError(f"{name}: {str(path)!r} holds no triangle mesh")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.isfinite(vertices).all():
        raise ObjectError(f"{name} ({path}): some vertices have NaN or infinite coordinates")
    longest = float(np.ptp(vertices, axis=0).max())
    factor = rescale_factor(longest, scale, size)
    mesh = trimesh.Trimesh(vertices=vertices * factor, faces=np.asarray(mesh.faces), process=False)
    try:
        return GraspObject(name, mesh, scale=factor, source=str(path),
                           params={"file": str(path), "scale": scale, "size": float(size)}, density=density)
    except ObjectError as exc:
        raise ObjectError(f"{exc} (file {path})") from None


def rescale_factor(longest_side: float, scale: float | str = "auto", size: float = DEFAULT_FIT_SIZE) -> float:
    """The factor applied to a mesh whose longest side is `longest_side` file units."""
    _check_scale(scale, size)
    if scale == "auto":
        return 1.0 if longest_side <= AUTO_METRE_LIMIT else 0.001
    if scale == "fit":
        if longest_side <= 0:
            raise ObjectError("a mesh with no extent cannot be fitted to a size")
        return float(size) / longest_side
    return float(scale)


def _check_scale(scale, size) -> None:
    if isinstance(scale, str):
        if scale not in ("auto", "fit"):
            raise InputError(f"scale must be a positive number, 'auto' or 'fit', got {scale!r}")
    elif isinstance(scale, bool) or not isinstance(scale, (int, float, np.floating, np.integer)) or not np.isfinite(scale) or scale <= 0:
        raise InputError(f"scale must be a positive number, 'auto' or 'fit', got {scale!r}")
    if not isinstance(size, (int, float, np.floating, np.integer)) or not np.isfinite(size) or size <= 0:
        raise InputError(f"size must be a positive number of metres, got {size!r}")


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
