"""Procedural household objects the size of YCB items a hand can pick up.

Nine kinds, taken in turn: boxes, cylinders, spheres, ellipsoids, capsules, cones,
bottles (a revolved profile with shoulder, neck and cap), mugs (a hollow body with a
ring handle, joined by a manifold boolean) and bowls. Every side of every object lies
between 4 and 25 cm. Object i is kind `KINDS[i % 9]`, number `i // 9` of its kind,
named `household/<kind>_<number:02d>`, and drawn from its own random stream seeded by
(seed, kind, number), so growing `n` never changes the objects already in the set.
"""

from __future__ import annotations

import re
from functools import partial

import numpy as np
import trimesh

from nicag.errors import InputError
from nicag.objects.core import GraspObject, ObjectSet

KINDS = ("box", "cylinder", "sphere", "ellipsoid", "capsule", "cone", "bottle", "mug", "bowl")
DEFAULT_COUNT = 36  # four of each kind: the set the quick data preset draws its stream from
MIN_SIDE, MAX_SIDE = 0.04, 0.25  # metres
SECTIONS = 48  # facets around revolved and round shapes: smooth enough, few faces for CoACD


def household(n: int | None = None, seed: int = 0) -> ObjectSet:
    """The `household` object set: `n` objects (default 36, four per kind) for `seed`."""
    n = DEFAULT_COUNT if n is None else n
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise InputError(f"household: n must be a positive integer, got {n!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise InputError(f"household: seed must be a non-negative integer, got {seed!r}")
    makers = []
    for i in range(int(n)):
        kind, number = KINDS[i % len(KINDS)], i // len(KINDS)
        name = f"household/{kind}_{number:02d}"
        makers.append((name, partial(make_household_object, kind, number, int(seed), name)))
    return ObjectSet("household", makers, params={"n": int(n), "seed": int(seed)})


def household_size_for(name: str, **params) -> int | None:
    """The smallest `n` whose household set holds `name` ('household/mug_03' or 'mug_03'),
    None if no set does. Objects do not change as `n` grows, so any larger set holds the
    same object: this lets a name resolve whatever size the set it came from had."""
    match = re.fullmatch(r"(?:household/)?([a-z]+)_(\d+)", name)
    if not match or match[1] not in KINDS:
        return None
    kind, number = match[1], int(match[2])
    if f"{kind}_{number:02d}" != f"{match[1]}_{match[2]}":  # 'mug_3' or 'mug_003' names nothing
        return None
    return number * len(KINDS) + KINDS.index(kind) + 1


household.size_for = household_size_for  # read by nicag.objects.load_object


def make_household_object(kind: str, number: int, seed: int = 0, name: str | None = None) -> GraspObject:
    """Object `number` of `kind` (one of KINDS) for `seed`, centred at its centre of mass."""
    if kind not in KINDS:
        raise InputError(f"household: unknown kind {kind!r}; kinds: {', '.join(KINDS)}")
    rng = np.random.default_rng([int(seed), KINDS.index(kind), int(number)])
    mesh, params = _BUILDERS[kind](rng)
    params = {"kind": kind, "number": int(number), "seed": int(seed), **{k: round(float(v), 6) for k, v in params.items()}}
    return GraspObject(name or f"household/{kind}_{number:02d}", mesh, source=f"household:{kind}", params=params)


def _box(rng):
    thin = rng.uniform(0.045, 0.09)
    mid = rng.uniform(thin, 0.15)
    long = rng.uniform(max(mid, 0.08), 0.24)
    return trimesh.creation.box((thin, mid, long)), {"x": thin, "y": mid, "z": long}


def _cylinder(rng):
    radius, height = rng.uniform(0.022, 0.05), rng.uniform(0.06, 0.22)
    return trimesh.creation.cylinder(radius, height, sections=SECTIONS), {"radius": radius, "height": height}


def _sphere(rng):
    radius = rng.uniform(0.022, 0.06)
    return trimesh.creation.icosphere(3, radius=radius), {"radius": radius}


def _ellipsoid(rng):
    axes = np.sort([rng.uniform(0.022, 0.05), rng.uniform(0.025, 0.07), rng.uniform(0.035, 0.1)])
    mesh = trimesh.creation.icosphere(3)
    mesh.apply_scale(axes)
    return mesh, {"a": axes[0], "b": axes[1], "c": axes[2]}


def _capsule(rng):
    radius, length = rng.uniform(0.022, 0.04), rng.uniform(0.04, 0.15)
    return trimesh.creation.capsule(height=length, radius=radius, count=(32, 16)), {"radius": radius, "length": length}


def _cone(rng):
    radius, height = rng.uniform(0.03, 0.06), rng.uniform(0.06, 0.18)
    return trimesh.creation.cone(radius, height, sections=SECTIONS), {"radius": radius, "height": height}


def _bottle(rng):
    radius, height = rng.uniform(0.025, 0.045), rng.uniform(0.15, 0.24)
    neck = rng.uniform(0.010, 0.016)
    shoulder = height * rng.uniform(0.55, 0.7)
    neck_start = shoulder + height * rng.uniform(0.1, 0.15)
    cap = height * 0.06
    s = np.linspace(0, 1, 9)[1:-1]
    curve = [(radius + (neck - radius) * (3 * t**2 - 2 * t**3), shoulder + (neck_start - shoulder) * t) for t in s]
    profile = [
        (0, 0), (0.9 * radius, 0), (radius, 0.1 * radius), (radius, shoulder), *curve, (neck, neck_start),
        (neck, height - cap), (1.15 * neck, height - cap), (1.15 * neck, height), (0, height),
    ]
    mesh = trimesh.creation.revolve(np.array(profile), sections=SECTIONS)
    return mesh, {"radius": radius, "height": height, "neck_radius": neck, "shoulder": shoulder, "neck_start": neck_start}


def _mug(rng):
    radius, height = rng.uniform(0.035, 0.05), rng.uniform(0.08, 0.12)
    wall, bottom = rng.uniform(0.004, 0.007), 0.008
    ring = rng.uniform(0.025, 0.35 * height)  # handle loop radius, leaves room below the rim
    tube = rng.uniform(0.005, 0.008)
    body = trimesh.creation.cylinder(radius, height, sections=SECTIONS)
    body.apply_translation((0, 0, height / 2))
    handle = trimesh.creation.torus(ring, tube, major_sections=32, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))  # loop in the xz plane
    handle.apply_translation((radius + 0.25 * ring, 0, height / 2))
    # the cavity is cut after the union, so the part of the ring inside the body goes too
    cavity = trimesh.creation.cylinder(radius - wall, height, sections=SECTIONS)
    cavity.apply_translation((0, 0, bottom + height / 2))
    solid = trimesh.boolean.union([body, handle], engine="manifold")
    mesh = trimesh.boolean.difference([solid, cavity], engine="manifold")
    return mesh, {"radius": radius, "height": height, "wall": wall, "bottom": bottom, "handle_radius": ring, "handle_tube": tube}


def _bowl(rng):
    rim, height = rng.uniform(0.06, 0.09), rng.uniform(0.045, 0.08)
    foot = rim * rng.uniform(0.45, 0.6)
    wall = rng.uniform(0.004, 0.006)
    t = np.linspace(0, 1, 12)
    outer = np.stack([foot + (rim - foot) * t**0.8, height * t], axis=1)
    tangent = np.gradient(outer, axis=0)
    inward = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)  # tangent turned left: towards the axis
    inner = outer + wall * inward / np.linalg.norm(inward, axis=1, keepdims=True)
    # the floor at height `wall` replaces the lowest offsets; it meets the inner wall where
    # the offset curve crosses that height
    above = int(np.argmax(inner[:, 1] > wall))
    (r0, z0), (r1, z1) = inner[above - 1], inner[above]
    floor = r0 + (r1 - r0) * (wall - z0) / (z1 - z0)
    profile = [(0, 0), *outer, *inner[above:][::-1], (floor, wall), (0, wall)]
    mesh = trimesh.creation.revolve(np.array(profile), sections=SECTIONS)
    return mesh, {"rim_radius": rim, "height": height, "foot_radius": foot, "wall": wall}


_BUILDERS = {
    "box": _box, "cylinder": _cylinder, "sphere": _sphere, "ellipsoid": _ellipsoid, "capsule": _capsule,
    "cone": _cone, "bottle": _bottle, "mug": _mug, "bowl": _bowl,
}
