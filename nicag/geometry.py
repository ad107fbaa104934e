"""Link geometry as triangle meshes, and the fixed surface samples of a hand."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from nicag.errors import URDFError
from nicag.urdf import Geometry

# a hand's surface points come in chunks of this many points that share one link
SURFACE_CHUNK = 16
CYLINDER_SECTIONS = 24
SPHERE_SUBDIVISIONS = 2


CLOSED_BY = "nicag_closed_by"  # metadata key of a link mesh that the file left open


@lru_cache(maxsize=64)
def _load_mesh_file(path: Path):
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise URDFError(f"mesh file {path} could not be read: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise URDFError(f"mesh file {path} holds no triangles")
    if not np.isfinite(mesh.vertices).all():
        raise URDFError(f"mesh file {path} has NaN or inf vertex coordinates")
    if not mesh.is_watertight:
        # an open shell has no inside for the contact checks; MuJoCo collides a mesh as its
        # convex hull anyway, so the hull is the solid the simulation already uses
        hull = mesh.convex_hull
        hull.metadata[CLOSED_BY] = "convex hull"
        return hull
    return mesh


def is_closed_by_hull(mesh) -> bool:
    """True for a link mesh read from an open file and taken as its convex hull."""
    return mesh.metadata.get(CLOSED_BY) == "convex hull"


def geometry_mesh(geometry: Geometry):
    """A trimesh.Trimesh of one collision shape, in its link's frame."""
    import trimesh

    if geometry.kind == "box":
        mesh = trimesh.creation.box(extents=geometry.size)
    elif geometry.kind == "cylinder":
        radius, length = geometry.size
        mesh = trimesh.creation.cylinder(radius=radius, height=length, sections=CYLINDER_SECTIONS)
    elif geometry.kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=geometry.size[0])
    elif geometry.kind == "mesh":
        mesh = _load_mesh_file(geometry.mesh_path).copy()  # the copy keeps the metadata
        mesh.apply_scale(geometry.scale)
    else:  # read_urdf only produces the kinds above
        raise URDFError(f"unsupported geometry kind {geometry.kind!r}")
    mesh.apply_transform(geometry.origin)
    return mesh


def link_mesh(geometries: tuple[Geometry, ...]):
    """All shapes of one link merged into one mesh (shapes may overlap)."""
    import trimesh

    return trimesh.util.concatenate([geometry_mesh(g) for g in geometries])


def sample_link_surfaces(
    link_geometry: dict[str, tuple[Geometry, ...]], total: int, chunk: int, seed: int
) -> tuple[list[str], list[np.ndarray]]:
    """Sample about `total` surface points over the links, in each link's frame.

    Each link gets a share proportional to its surface area, rounded to a multiple of
    `chunk` (at least one chunk), so the points of a link fill whole chunks. The draw is
    seeded, so a hand always has the same points.
    """
    links = [name for name, geoms in link_geometry.items() if geoms]
    meshes = [link_mesh(link_geometry[name]) for name in links]
    areas = np.array([m.area for m in meshes])
    shares = np.maximum(1, np.round(areas / areas.sum() * total / chunk)).astype(int) * chunk
    rng = np.random.default_rng(seed)
    points = []
    for mesh, count in zip(meshes, shares):
        # area-weighted triangle choice, then uniform barycentric coordinates
        face = rng.choice(len(mesh.faces), size=count, p=mesh.area_faces / mesh.area)
        u, v = rng.random(count), rng.random(count)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        tri = mesh.triangles[face]
        points.append(tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0]))
    return links, points
