"""Make meshes watertight when that is safe, and refuse them clearly when it is not.

Penetration depth and volume, inside tests and mass properties all need a closed
surface. The repairs here only join what is already meant to be joined (coincident
vertices, duplicate or zero-area faces, flipped triangles), drop dangling triangles that
enclose nothing (a "fin": a face hanging off an edge of the surface by that one edge, its
other two edges open, as scans often carry) and close holes of three or four edges;
anything larger is refused, because guessing a surface would change the shape.
"""

from __future__ import annotations

import numpy as np
import trimesh

from nicag.errors import ObjectError

# below this fraction of its bounding box a mesh has no real volume (a flat sheet)
MIN_VOLUME_FRACTION = 1e-6


def make_watertight(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """A watertight, consistently wound, outward-facing copy of `mesh`, or ObjectError.

    Steps: drop textures and normals, merge coincident vertices, remove degenerate and
    duplicate faces, dangling faces (fins) and unused vertices, fill holes of at most four edges, fix winding
    and orientation. What changed the surface is listed, one phrase per repair, in the
    result's `metadata["repairs"]` (empty when the mesh was sound). Raises ObjectError naming `name` and the problem if the vertices are
    not finite, the mesh stays open, its winding is inconsistent, or it encloses no volume.
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise ObjectError(f"{name}: expected a trimesh.Trimesh, got {type(mesh).__name__}")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    _check_arrays(vertices, faces, name)
    # geometry only: UV seams would otherwise keep coincident vertices apart
    repaired = trimesh.Trimesh(vertices=vertices.copy(), faces=faces.copy(), process=False)
    repaired.merge_vertices(merge_tex=True, merge_norm=True)  # not a repair: files store vertices per face
    repairs = []
    for keep, what in ((repaired.nondegenerate_faces, "zero-area"), (repaired.unique_faces, "duplicate")):
        before = len(repaired.faces)
        repaired.update_faces(keep())
        if len(repaired.faces) < before:
            repairs.append(f"removed {_count(before - len(repaired.faces), what + ' face')}")
    fins = _drop_fins(repaired)
    if fins:
        repairs.append(f"removed {_count(fins, 'dangling face')}")
    repaired.remove_unreferenced_vertices()
    if len(repaired.faces) == 0:
        raise ObjectError(f"{name}: every face is degenerate (zero area)")
    if not repaired.is_watertight:
        before = len(repaired.faces)
        trimesh.repair.fill_holes(repaired)  # trimesh closes only 3- and 4-edge holes
        if len(repaired.faces) > before:
            repairs.append(f"closed holes with {_count(len(repaired.faces) - before, 'new face')}")
    wound = np.asarray(repaired.faces).copy()
    trimesh.repair.fix_winding(repaired)
    trimesh.repair.fix_inversion(repaired, multibody=True)
    if len(wound) == len(repaired.faces):
        turned = int((np.sort(wound, axis=1) == np.sort(repaired.faces, axis=1)).all(axis=1).sum()
                     - (wound == repaired.faces).all(axis=1).sum())
        if turned:
            repairs.append(f"turned {_count(turned, 'face')} to face outward")
    repaired.metadata["repairs"] = repairs
    return check_watertight(repaired, name)


def _drop_fins(mesh: trimesh.Trimesh) -> int:
    """Remove faces with two open edges whose third edge three or more faces share (a
    triangle hanging off the surface); repeated, since removing one can expose another.
    Returns how many were removed."""
    removed = 0
    while len(mesh.faces):
        _, index, uses = np.unique(mesh.edges_sorted, axis=0, return_inverse=True, return_counts=True)
        per_face = uses[index.reshape(-1)].reshape(-1, 3)
        fin = ((per_face == 1).sum(1) == 2) & ((per_face > 2).sum(1) == 1)
        if not fin.any():
            break
        removed += int(fin.sum())
        mesh.update_faces(~fin)
    return removed


def _count(n: int, what: str) -> str:
    return f"{n} {what}{'' if n == 1 else 's'}"


def check_watertight(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """Return `mesh` unchanged if it is a usable closed solid; otherwise raise ObjectError."""
    _check_arrays(np.asarray(mesh.vertices), np.asarray(mesh.faces), name)
    if not mesh.is_watertight:
        _, uses = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
        problems = []
        if (uses == 1).any():
            problems.append(f"{int((uses == 1).sum())} open edges (holes wider than four edges are not filled)")
        if (uses > 2).any():
            problems.append(f"{int((uses > 2).sum())} edges shared by more than two faces")
        raise ObjectError(f"{name}: mesh is not watertight after repair: {'; '.join(problems) or 'open surface'}")
    if not mesh.is_winding_consistent:
        raise ObjectError(f"{name}: faces cannot be wound consistently (the surface is non-orientable or self-overlapping)")
    volume = float(mesh.volume)
    box = float(np.prod(np.maximum(mesh.extents, 1e-12)))
    if not np.isfinite(volume) or volume <= MIN_VOLUME_FRACTION * box:
        raise ObjectError(f"{name}: mesh encloses no volume ({volume:.3g} m^3 in a {box:.3g} m^3 bounding box)")
    return mesh


def _check_arrays(vertices: np.ndarray, faces: np.ndarray, name: str) -> None:
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4:
        raise ObjectError(f"{name}: needs at least 4 vertices of 3 coordinates, got shape {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) < 4:
        raise ObjectError(f"{name}: needs at least 4 triangles, got faces of shape {faces.shape}")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise ObjectError(f"{name}: {int(bad.sum())} vertices have NaN or infinite coordinates")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ObjectError(f"{name}: faces index vertices that do not exist")
