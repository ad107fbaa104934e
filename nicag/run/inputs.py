"""What `nicag run` learns and judges: objects named the ways a user names them, checked
before anything is written."""

from __future__ import annotations

from pathlib import Path

from nicag.errors import InputError, ObjectError

UNSEEN_SEED = 1  # the adversarial set the unseen objects come from (as nicag bench's)


def resolve_objects(given, default_set: str, count: int, what: str, set_params: dict | None = None,
                    candidates: bool = False, mesh_params: dict | None = None):
    """GraspObjects from `given`: None (`default_set`), a registered object-set name, a
    folder of meshes (all of them), a mesh file, an object name ('household/mug_03'), a
    GraspObject or trimesh.Trimesh, or a list of these. `what` names the option in errors.

    A set stands for its first `count` objects; with `candidates`, for all of them, and
    the result is (objects, count): the stream takes the first `count` that give enough
    grasps, as `nicag data make` does. Anything else is used whole ((objects, None)).
    `mesh_params` ({"scale": ..., "units": ...}) say how folders and mesh files are read."""
    from nicag.objects import as_object

    if given is None or (isinstance(given, str) and _is_set_name(given)):
        name = default_set if given is None else given
        params = set_params or ({"seed": UNSEEN_SEED} if name == "adversarial" else {})
        if candidates:
            return _from_set(name, None, params), count
        return _from_set(name, count, params)
    items = [given] if isinstance(given, (str, Path)) or not _is_sequence(given) else list(given)
    if not items:
        raise InputError(f"{what}: no objects given")
    out = []
    for item in items:
        if isinstance(item, (str, Path)):
            out.extend(_from_text(str(item), count, what, mesh_params or {}))
        else:  # centred: the stream's objects sit at their centre of mass, as every set's do
            out.append(item if hasattr(item, "sample_surface") else as_object(item, center=True))
    names = [o.name for o in out]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise InputError(f"{what}: each object once; repeated: {', '.join(repeated)}")
    return (out, None) if candidates else out


def _is_set_name(text: str) -> bool:
    from nicag.objects import object_set_names

    return not Path(text).expanduser().exists() and text in object_set_names()


def _is_sequence(value) -> bool:
    return isinstance(value, (list, tuple))


def _from_set(name: str, count: int | None, params: dict) -> list:
    from nicag.objects import load_object_set

    objects = load_object_set(name, **params)
    return [objects[n] for n in objects.names()[:count]]


def _from_text(text: str, count: int, what: str, mesh_params: dict) -> list:
    from nicag.objects import is_mesh_file, load_object, load_object_set

    path = Path(text).expanduser()
    try:
        if path.is_dir():
            objects = load_object_set("folder", path=str(path), **mesh_params)
            return [objects[n] for n in objects.names()]
        if is_mesh_file(text) and not path.is_file():
            raise ObjectError(f"mesh file {text!r} does not exist")
        return [load_object(text, **(mesh_params if is_mesh_file(text) else {}))]
    except ObjectError as exc:
        raise ObjectError(f"{what}: {exc}") from None


def objects_digest(objects) -> str:
    """The sha256 of the meshes (vertices and faces, in order): what a run's job records."""
    from nicag.checksum import sha256_bytes

    return sha256_bytes(b"".join(o.name.encode() + o.mesh.vertices.tobytes() + o.mesh.faces.tobytes()
                                 for o in objects))
