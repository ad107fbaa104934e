"""Grasp objects: watertight meshes in metres, the object sets that make them, and their
convex parts for simulation.

    from nicag.objects import load_object_set, as_object
    mugs = [o for o in load_object_set("household") if "mug" in o.name]
    obj = as_object(trimesh.load("my.stl"), name="mine")

Object sets are plugins in the `nicag.object_sets` group (`nicag.plugins.OBJECT_SETS`):
built in are `household`, `adversarial` and `folder`.
"""

from __future__ import annotations

from pathlib import Path

from nicag.errors import InputError, ObjectError, PluginError
from nicag.objects.convex import convex_parts, default_cache_dir
from nicag.objects.core import DEFAULT_DENSITY, GraspObject, ObjectSet, as_object
from nicag.objects.repair import check_watertight, make_watertight
from nicag.objects.size import ObjectSizeError

__all__ = [
    "DEFAULT_DENSITY",
    "GraspObject",
    "ObjectSet",
    "ObjectSizeError",
    "as_object",
    "check_watertight",
    "convex_parts",
    "default_cache_dir",
    "grasp_frame_origin",
    "is_mesh_file",
    "load_object",
    "load_object_set",
    "make_watertight",
    "object_set_names",
]


def object_set_names() -> list[str]:
    """Names of the registered object sets."""
    from nicag import plugins

    return plugins.names(plugins.OBJECT_SETS)


def load_object_set(name: str, **params) -> ObjectSet:
    """The object set registered as `name`, made with keyword `params` (e.g. n=8, seed=1).

    Unknown names raise UnknownPluginError listing the available sets; parameters the
    set does not take raise InputError.
    """
    import inspect

    from nicag import plugins

    factory = plugins.load(plugins.OBJECT_SETS, name)
    try:
        inspect.signature(factory).bind(**params)
    except TypeError as exc:
        raise InputError(f"object set {name!r} takes {_signature(factory)}: {exc}") from None
    except ValueError:  # no signature to inspect (a C callable): let the call decide
        pass
    objects = factory(**params)
    if not isinstance(objects, ObjectSet):
        raise PluginError(f"object-set plugin {name!r} returned {type(objects).__name__}, not a nicag ObjectSet")
    return objects


def is_mesh_file(name) -> bool:
    """Whether `load_object(name)` reads `name` as a mesh file (rather than an object name)."""
    from nicag.objects.folder import MESH_SUFFIXES

    path = Path(name)
    return path.suffix.lower() in MESH_SUFFIXES or path.is_file()


def grasp_frame_origin(name, obj: GraspObject):
    """(3,) where `obj`'s centre of mass lies in the frame grasps for `name` are given in.

    Grasps for a mesh are in that mesh's own frame: for a mesh file, the file's origin and
    axes in metres (`obj.origin`, the offset `load_object` removed when it centred the
    mesh); for an object name, the object's canonical frame, centred at its centre of
    mass (zero). `obj` is `load_object(name)`; subtract the result from grasps' wrist
    positions to move them into `obj`'s centred frame, add it to move them back.
    """
    import numpy as np

    return np.array(obj.origin, dtype=np.float64) if is_mesh_file(name) else np.zeros(3)


def load_object(name: str, **params) -> GraspObject:
    """One object by full name ('household/mug_03'), by mesh file path, or from a folder.

    A name's first part is the object set, made with `params`. A procedural set whose
    factory has a `size_for(name, **params)` attribute (household, adversarial) is made
    just large enough to hold the name when `params` give no `n`, so every name of a set
    of any size resolves (its objects do not change as `n` grows). With `path=DIR` in
    `params` the object is looked up in `folder(DIR, ...)` by full or short name. A
    path to an .obj, .stl, .ply or .off file is read like the `folder` set reads it.

    The object is centred at its centre of mass; `obj.origin` is where that centre lies
    in the frame of the mesh file (metres), zero for a procedural object.
    """
    from nicag.objects.folder import load_mesh_file

    if "path" in params:
        return load_object_set("folder", **params)[name]
    if is_mesh_file(name):
        return load_mesh_file(Path(name), **params)
    set_name, _, short = name.partition("/")
    if not short:
        raise ObjectError(
            f"{name!r} is neither a mesh file nor an object name like 'household/mug_03'; "
            f"object sets: {', '.join(object_set_names())}"
        )
    if "n" not in params:
        from nicag import plugins

        size_for = getattr(plugins.load(plugins.OBJECT_SETS, set_name), "size_for", None)
        size = size_for(name, **params) if callable(size_for) else None
        if size is not None:
            params = {**params, "n": int(size)}
    return load_object_set(set_name, **params)[name]


def _signature(factory) -> str:
    import inspect

    try:
        return str(inspect.signature(factory))
    except (TypeError, ValueError):
        return "(...)"
