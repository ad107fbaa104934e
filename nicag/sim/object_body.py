"""The object in the MuJoCo scene: a free body of convex mesh parts with its own mass."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from nicag.errors import InputError
from nicag.sim.config import SimConfig
from nicag.sim.contact_model import contact_properties

OBJECT_BODY = "nicag_object"
OBJECT_HOLD = "nicag_object_hold"
OBJECT_RGBA = (0.85, 0.45, 0.2, 1.0)


def object_mesh(obj):
    """The trimesh.Trimesh of an object: a Trimesh itself, or anything with `.mesh`."""
    import trimesh

    mesh = obj if isinstance(obj, trimesh.Trimesh) else getattr(obj, "mesh", None)
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError(f"the object must be a trimesh.Trimesh or have a .mesh, got {type(obj).__name__}")
    if len(mesh.vertices) < 4 or not np.isfinite(mesh.vertices).all():
        raise InputError("the object mesh needs at least 4 finite vertices")
    return mesh


def object_convex_parts(obj, collision: str = "parts") -> list:
    """Convex trimesh parts of an object for MuJoCo, which collides meshes as their hulls.

    collision="parts": the object's own `convex_parts()` (a nicag GraspObject), else
    nicag.objects' CoACD decomposition of the mesh (cached on disk; a convex mesh is
    its own hull at once). collision="hull": one convex hull, fast and coarse.
    """
    if collision == "hull":
        return [object_mesh(obj).convex_hull]
    if callable(getattr(obj, "convex_parts", None)):
        parts = list(obj.convex_parts())
    else:
        from nicag.objects.convex import convex_parts

        parts = convex_parts(object_mesh(obj))
    return parts or [object_mesh(obj).convex_hull]


def object_mass(obj, config: SimConfig) -> float:
    """kg: config.object_mass, else the object's own `.mass`, else density times volume."""
    import trimesh

    if config.object_mass is not None:
        return float(config.object_mass)
    # a bare Trimesh's .mass is its volume at unit density, not a mass
    mass = None if isinstance(obj, trimesh.Trimesh) else getattr(obj, "mass", None)
    if mass is not None and not callable(mass) and math.isfinite(float(mass)) and float(mass) > 0:
        return float(mass)
    return config.density * _solid(object_mesh(obj)).volume


def _solid(mesh):
    """The mesh if it encloses a volume, else its convex hull (inertia needs a volume)."""
    return mesh if mesh.is_watertight and mesh.volume > 1e-12 else mesh.convex_hull


def add_object(spec: mujoco.MjSpec, obj, config: SimConfig) -> None:
    """Add the object at the origin: one mesh geom per convex part, the mesh's mass
    properties, and a weld to the world that holds it still until switched off."""
    mesh = object_mesh(obj)
    body = spec.worldbody.add_body(name=OBJECT_BODY)
    body.add_freejoint(name="nicag_object_free")
    for k, part in enumerate(object_convex_parts(obj, config.collision)):
        vertices = np.asarray(part.vertices, dtype=np.float64)
        if len(vertices) < 4:
            continue
        name = f"nicag_object_part{k}"
        spec.add_mesh(name=name, uservert=vertices.reshape(-1).tolist())
        geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, name=name)
        contact_properties(geom, config)
        geom.rgba = OBJECT_RGBA
    if not body.geoms:
        raise InputError("the object has no convex part with volume")
    solid = _solid(mesh)
    mass = object_mass(obj, config)
    inertia = np.asarray(solid.moment_inertia, dtype=np.float64) * (mass / solid.mass)  # trimesh: unit density
    body.explicitinertial = True
    body.mass = mass
    body.ipos = np.asarray(solid.center_mass, dtype=np.float64)
    body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]

    hold = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                             name1=OBJECT_BODY, name2="world", name=OBJECT_HOLD)
    data = np.zeros(len(hold.data))
    data[6] = data[10] = 1.0  # identity relative pose (quaternion at 6:10); torquescale 1
    hold.data = data
    hold.solref = [2 * config.timestep, 1.0]  # as stiff as the timestep allows
