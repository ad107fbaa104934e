"""Convex decomposition (CoACD) with an on-disk cache.

MuJoCo collides a mesh geom as its convex hull, so a mug would be a solid drum; its
convex parts, one geom each, keep the handle's hole and the cavity. CoACD takes seconds
to minutes per mesh, so results are cached under a key made from the mesh and options.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import trimesh

from nicag.errors import InputError
from nicag.io import atomic_path

DEFAULT_MAX_PARTS = 32
DEFAULT_THRESHOLD = 0.05  # CoACD's concavity threshold: lower = more, tighter parts
DEFAULT_RESOLUTION = 2000  # CoACD's surface samples for the Hausdorff concavity measure
_CACHE_FORMAT = 1


def default_cache_dir() -> Path:
    """$NICAG_CACHE/convex if NICAG_CACHE is set, else ~/.cache/nicag/convex."""
    root = os.environ.get("NICAG_CACHE")
    return Path(root) / "convex" if root else Path.home() / ".cache" / "nicag" / "convex"


def convex_parts(
    mesh,
    cache_dir: str | Path | None = None,
    *,
    max_parts: int = DEFAULT_MAX_PARTS,
    threshold: float = DEFAULT_THRESHOLD,
    resolution: int = DEFAULT_RESOLUTION,
    mcts_iterations: int = 150,
    seed: int = 0,
) -> list[trimesh.Trimesh]:
    """Convex meshes whose union approximates `mesh` (a Trimesh or a GraspObject).

    A convex mesh gives [its convex hull] without running CoACD. Otherwise CoACD runs with
    at most `max_parts` parts (-1: no limit) and concavity `threshold`; `resolution` and
    `mcts_iterations` trade speed for quality. Results are cached in `cache_dir` (default
    `default_cache_dir()`) as one .npz per mesh and options, written atomically; a cache
    file that cannot be read is recomputed and replaced.
    """
    if not isinstance(mesh, trimesh.Trimesh):  # a GraspObject (its mesh); not imported: nicag.objects.core calls this
        mesh = getattr(mesh, "mesh", mesh)
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError(f"convex_parts needs a trimesh.Trimesh or GraspObject, got {type(mesh).__name__}")
    if max_parts == 0 or max_parts < -1:
        raise InputError(f"max_parts must be a positive number of parts or -1 (no limit), got {max_parts}")
    if not 0 < threshold <= 1:
        raise InputError(f"threshold must be in (0, 1], got {threshold}")
    if mesh.is_convex:
        return [mesh.convex_hull]
    options = dict(
        max_parts=int(max_parts), threshold=float(threshold), resolution=int(resolution),
        mcts_iterations=int(mcts_iterations), seed=int(seed),
    )
    path = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = path / f"{cache_key(mesh, options)}.npz"
    parts = _read_cache(path)
    if parts is None:
        parts = _run_coacd(mesh, **options)
        _write_cache(path, parts)
    return parts


def cache_key(mesh: trimesh.Trimesh, options: dict) -> str:
    """Hex digest of the mesh's vertices and faces, the options and the CoACD version."""
    import coacd

    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    meta = {"options": options, "coacd": getattr(coacd, "__version__", "?"), "format": _CACHE_FORMAT}
    digest.update(json.dumps(meta, sort_keys=True).encode())
    return digest.hexdigest()[:32]


def _run_coacd(mesh: trimesh.Trimesh, *, max_parts, threshold, resolution, mcts_iterations, seed) -> list[trimesh.Trimesh]:
    import coacd

    coacd.set_log_level("error")
    result = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32)),
        threshold=threshold,
        max_convex_hull=max_parts,
        resolution=resolution,
        mcts_iterations=mcts_iterations,
        seed=seed,
    )
    parts = []
    for vertices, faces in result:
        part = trimesh.Trimesh(vertices=np.asarray(vertices), faces=np.asarray(faces), process=True)
        if len(part.vertices) >= 4:
            parts.append(part.convex_hull)  # CoACD's hulls are convex already; this fixes winding
    if not parts:  # nothing usable came back: the hull is still a valid (coarse) collider
        parts = [mesh.convex_hull]
    return parts


def _read_cache(path: Path) -> list[trimesh.Trimesh] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            count = int(data["count"])
            parts = []
            for k in range(count):
                vertices, faces = data[f"v{k}"], data[f"f{k}"]
                if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
                    return None
                if not np.isfinite(vertices).all() or len(faces) == 0 or faces.max() >= len(vertices):
                    return None
                parts.append(trimesh.Trimesh(vertices=vertices, faces=faces, process=False))
    except Exception:  # a truncated or foreign file: recompute rather than fail
        return None
    return parts or None


def _write_cache(path: Path, parts: list[trimesh.Trimesh]) -> None:
    arrays = {"count": np.array(len(parts))}
    for k, part in enumerate(parts):
        arrays[f"v{k}"] = np.asarray(part.vertices, dtype=np.float64)
        arrays[f"f{k}"] = np.asarray(part.faces, dtype=np.int64)
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as handle:
            np.savez(handle, **arrays)
    except OSError:  # a read-only cache must not stop the caller; it just costs a recompute
        pass
