"""GraspObject (one object the hand grasps) and ObjectSet (a named, lazily made collection)."""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np
import trimesh

from nicag.errors import InputError, ObjectError

DEFAULT_DENSITY = 500.0  # kg/m^3: between wood and water, like most household objects


class GraspObject:
    """A watertight object mesh in metres, with where it came from and how heavy it is.

    The mesh is in the object's canonical frame: centred at its centre of mass (when
    `center` is true, the default), axes as the mesh was made. `origin` is where that
    centre lay in the frame of the mesh that was passed in, so
    `given_mesh.vertices == obj.mesh.vertices + obj.origin`.

    `scale` is the factor already applied to the source (1.0 for procedural shapes, 0.001
    for a file read as millimetres); `source` says where the mesh came from (a file path or
    the procedure's name) and `params` how it was made, enough to make it again.
    """

    def __init__(
        self,
        name: str,
        mesh: trimesh.Trimesh,
        *,
        scale: float = 1.0,
        source: str = "",
        params: Mapping[str, Any] | None = None,
        density: float = DEFAULT_DENSITY,
        center: bool = True,
        repair: bool = True,
    ):
        from nicag.objects.repair import check_watertight, make_watertight

        if not isinstance(name, str) or not name:
            raise InputError("a grasp object needs a non-empty name")
        if not isinstance(mesh, trimesh.Trimesh):
            raise InputError(f"object {name!r}: mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
        density = float(density)
        if not np.isfinite(density) or density <= 0:
            raise InputError(f"object {name!r}: density must be a positive number of kg/m^3, got {density}")
        mesh = make_watertight(mesh, name) if repair else check_watertight(mesh.copy(), name)
        origin = np.zeros(3)
        if center:
            origin = np.asarray(mesh.center_mass, dtype=np.float64)
            mesh.apply_translation(-origin)
        self.name = name
        self.mesh = mesh
        self.origin = origin
        self.scale = float(scale)
        self.source = str(source)
        self.params = dict(params or {})
        self.density = density
        # how the mesh was repaired, one phrase each (see make_watertight); empty when sound
        self.repairs = list(mesh.metadata.get("repairs", [])) if repair else []
        self._convex: dict[tuple, list[trimesh.Trimesh]] = {}

    @property
    def volume(self) -> float:
        """Enclosed volume in m^3."""
        return float(self.mesh.volume)

    @property
    def mass(self) -> float:
        """Mass in kg: volume times density."""
        return self.volume * self.density

    @property
    def extents(self) -> np.ndarray:
        """Side lengths (x, y, z) of the axis-aligned bounding box, in metres."""
        return np.asarray(self.mesh.extents, dtype=np.float64)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) lower and upper corners of the axis-aligned bounding box, in metres."""
        return np.asarray(self.mesh.bounds, dtype=np.float64)

    @property
    def center_mass(self) -> np.ndarray:
        """Centre of mass in the object frame (zero for a centred object)."""
        return np.asarray(self.mesh.center_mass, dtype=np.float64)

    @property
    def inertia(self) -> np.ndarray:
        """(3, 3) inertia tensor about the centre of mass, object axes, kg m^2."""
        return np.asarray(self.mesh.moment_inertia, dtype=np.float64) * self.density

    @property
    def is_watertight(self) -> bool:
        """Always true for a constructed object; kept for listings."""
        return bool(self.mesh.is_watertight)

    def convex_parts(self, cache_dir=None, **options) -> list[trimesh.Trimesh]:
        """Convex pieces whose union approximates the mesh (for MuJoCo collision).

        A convex mesh gives [its hull]; otherwise CoACD runs once per mesh and options and
        is cached on disk (see `nicag.objects.convex.convex_parts` for the options).
        """
        from nicag.objects.convex import convex_parts

        key = (str(cache_dir), tuple(sorted(options.items())))
        if key not in self._convex:
            self._convex[key] = convex_parts(self.mesh, cache_dir=cache_dir, **options)
        return [part.copy() for part in self._convex[key]]

    def sample_surface(self, count: int, seed: int = 0) -> np.ndarray:
        """(count, 3) points spread evenly over the surface, reproducible for a seed."""
        sampler_log = logging.getLogger("trimesh")
        level = sampler_log.level
        sampler_log.setLevel(logging.ERROR)  # its "only got k/n samples" is handled just below
        try:
            points, _ = trimesh.sample.sample_surface_even(self.mesh, int(count), seed=seed)
        finally:
            sampler_log.setLevel(level)
        if len(points) < count:  # even sampling may reject some; top up uniformly
            extra, _ = trimesh.sample.sample_surface(self.mesh, int(count) - len(points), seed=seed)
            points = np.concatenate([points, extra])
        return np.asarray(points, dtype=np.float64)

    def copy(self) -> "GraspObject":
        """An independent copy (the mesh is copied too)."""
        other = object.__new__(GraspObject)
        other.__dict__.update(self.__dict__)
        other.mesh = self.mesh.copy()
        other.origin = self.origin.copy()
        other.params = dict(self.params)
        other._convex = {}
        return other

    def __repr__(self) -> str:
        cm = " x ".join(f"{e * 100:.1f}" for e in self.extents)
        return f"GraspObject({self.name!r}, {cm} cm, {self.mass * 1000:.0f} g, {len(self.mesh.faces)} faces)"


def as_object(mesh_or_object, name: str | None = None, *, center: bool = False, density: float | None = None) -> GraspObject:
    """A GraspObject from a GraspObject (returned as is) or a trimesh.Trimesh.

    A Trimesh keeps its own frame unless `center` is true, because grasps handed in
    beside a user's mesh are expressed in that mesh's frame. It is repaired if that is
    safe and refused with ObjectError otherwise (see `make_watertight`).
    """
    if isinstance(mesh_or_object, GraspObject):
        if density is not None and float(density) != mesh_or_object.density:
            other = mesh_or_object.copy()
            other.density = float(density)
            return other
        return mesh_or_object
    if isinstance(mesh_or_object, trimesh.Trimesh):
        name = name or mesh_or_object.metadata.get("name") or mesh_or_object.metadata.get("file_name") or "mesh"
        return GraspObject(
            str(name),
            mesh_or_object,
            source=str(mesh_or_object.metadata.get("file_path", "<trimesh>")),
            density=DEFAULT_DENSITY if density is None else density,
            center=center,
        )
    raise InputError(f"expected a trimesh.Trimesh or a nicag GraspObject, got {type(mesh_or_object).__name__}")


class ObjectSet:
    """A named sequence of GraspObjects, each made on first access and then kept.

    Index by position (`objects[3]`) or by name (`objects["household/mug_03"]`, or the
    part after the set's name, `objects["mug_03"]`).
    """

    def __init__(self, name: str, makers: Sequence[tuple[str, Callable[[], GraspObject]]], params: Mapping[str, Any] | None = None):
        self.name = name
        self.params = dict(params or {})
        self._names = [n for n, _ in makers]
        self._makers = [m for _, m in makers]
        counts = Counter(self._names)  # linear: a name may ask for a set of thousands
        repeated = sorted(n for n, c in counts.items() if c > 1)
        if repeated:
            raise ObjectError(f"object set {name!r} has repeated names: {', '.join(repeated[:5])}")
        self._index = {n: k for k, n in enumerate(self._names)}
        self._made: dict[int, GraspObject] = {}

    def names(self) -> list[str]:
        """Object names in order, without making any object."""
        return list(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __iter__(self) -> Iterator[GraspObject]:
        for k in range(len(self)):
            yield self[k]

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._position(name) is not None

    def _position(self, name: str) -> int | None:
        if name in self._index:
            return self._index[name]
        return self._index.get(f"{self.name}/{name}")

    def __getitem__(self, key: int | str) -> GraspObject:
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            k = int(key)
            if not -len(self) <= k < len(self):
                raise IndexError(f"object set {self.name!r} has {len(self)} objects; no index {k}")
            k %= len(self)
        elif isinstance(key, str):
            position = self._position(key)
            if position is None:
                import difflib

                close = difflib.get_close_matches(key, self._names, n=3)
                hint = f"; did you mean {', '.join(close)}?" if close else ""
                shown = ", ".join(self._names[:8]) + (" ..." if len(self) > 8 else "")
                raise ObjectError(f"no object {key!r} in object set {self.name!r} ({shown}){hint}")
            k = position
        else:
            raise InputError(f"object sets are indexed by position or name, not {type(key).__name__}")
        if k not in self._made:
            self._made[k] = self._makers[k]()
        return self._made[k]

    def __repr__(self) -> str:
        return f"ObjectSet({self.name!r}, {len(self)} objects)"
