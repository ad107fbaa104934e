"""Procedural shapes of graded complexity and grasp difficulty, in the spirit of EGAD!.

EGAD! spans a grid of shape complexity by grasp difficulty with evolved shapes. Here
each cell is a star-convex blob: a sphere whose radius along every direction u is

    r(u) = 1 + sum of lobes + sum of smooth bumps and dents        (clipped at 0.3)

then stretched by an aspect ratio and scaled so its longest side is 5 to 15 cm.

- complexity c (0 .. levels-1): more lobes (0, 2, 4, ...), more and narrower bumps, so
  the surface has more distinct parts and concavities;
- difficulty d (0 .. levels-1): flatter and more elongated and with deeper dents, so
  there are fewer stable ways to hold it; at the hardest grade the middle axis is 2.6x
  and the short axis 4.2x shorter than the long one.

A radial map of a closed sphere mesh is closed and never folds over itself, so every
shape is watertight by construction. Cell (c, d) is named `adversarial/c<c>_d<d>`;
asking for more objects than cells adds variants `adversarial/c<c>_d<d>_v<k>`.
"""

from __future__ import annotations

import re
from functools import partial

import numpy as np
import trimesh

from nicag.errors import InputError
from nicag.objects.core import GraspObject, ObjectSet

DEFAULT_LEVELS = 5
MIN_SIZE, MAX_SIZE = 0.05, 0.15  # longest side, metres
SUBDIVISIONS = 4  # icosphere level: 5120 faces, fine enough for the narrowest bump


def adversarial(
    n: int | None = None,
    seed: int = 0,
    complexity_levels: int = DEFAULT_LEVELS,
    difficulty_levels: int = DEFAULT_LEVELS,
    subdivisions: int = SUBDIVISIONS,
) -> ObjectSet:
    """The `adversarial` object set: the complexity x difficulty grid, cell by cell.

    `n` defaults to one object per cell; fewer takes the first cells (complexity first,
    then difficulty), more adds variants. `subdivisions` sets the mesh resolution.
    """
    for key, value, low in (("seed", seed, 0), ("complexity_levels", complexity_levels, 1),
                            ("difficulty_levels", difficulty_levels, 1), ("subdivisions", subdivisions, 1)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
            raise InputError(f"adversarial: {key} must be an integer >= {low}, got {value!r}")
    cells = [(c, d) for c in range(complexity_levels) for d in range(difficulty_levels)]
    n = len(cells) if n is None else n
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise InputError(f"adversarial: n must be a positive integer, got {n!r}")
    makers = []
    for i in range(int(n)):
        (c, d), variant = cells[i % len(cells)], i // len(cells)
        name = f"adversarial/c{c}_d{d}" + (f"_v{variant}" if variant else "")
        makers.append((name, partial(
            make_adversarial_object, c, d, variant, int(seed), name,
            complexity_levels=int(complexity_levels), difficulty_levels=int(difficulty_levels),
            subdivisions=int(subdivisions),
        )))
    params = {"n": int(n), "seed": int(seed), "complexity_levels": int(complexity_levels),
              "difficulty_levels": int(difficulty_levels), "subdivisions": int(subdivisions)}
    return ObjectSet("adversarial", makers, params=params)


def adversarial_size_for(name: str, complexity_levels: int = DEFAULT_LEVELS,
                         difficulty_levels: int = DEFAULT_LEVELS, **params) -> int | None:
    """The smallest `n` whose adversarial set (with these grid sizes) holds `name`
    ('adversarial/c1_d2', 'c1_d2_v3'), None if no set does; objects do not change as `n`
    grows, so the name resolves whatever size the set it came from had."""
    match = re.fullmatch(r"(?:adversarial/)?c(\d+)_d(\d+)(?:_v(\d+))?", name)
    if not match:
        return None
    c, d, variant = int(match[1]), int(match[2]), int(match[3] or 0)
    canonical = f"c{c}_d{d}" + (f"_v{variant}" if variant else "")
    if canonical != name.removeprefix("adversarial/"):
        return None
    try:
        levels_c, levels_d = int(complexity_levels), int(difficulty_levels)
    except (TypeError, ValueError):
        return None  # the set itself will refuse these parameters
    if not (0 <= c < levels_c and 0 <= d < levels_d):
        return None
    return variant * levels_c * levels_d + c * levels_d + d + 1


adversarial.size_for = adversarial_size_for  # read by nicag.objects.load_object


def make_adversarial_object(
    complexity: int,
    difficulty: int,
    variant: int = 0,
    seed: int = 0,
    name: str | None = None,
    *,
    complexity_levels: int = DEFAULT_LEVELS,
    difficulty_levels: int = DEFAULT_LEVELS,
    subdivisions: int = SUBDIVISIONS,
) -> GraspObject:
    """The shape of grid cell (complexity, difficulty), variant `variant`, for `seed`."""
    if not (0 <= complexity < complexity_levels and 0 <= difficulty < difficulty_levels):
        raise InputError(
            f"adversarial: cell ({complexity}, {difficulty}) is outside the "
            f"{complexity_levels} x {difficulty_levels} grid"
        )
    rng = np.random.default_rng([int(seed), int(complexity), int(difficulty), int(variant)])
    # grades as fractions in [0, 1], so a coarser or finer grid spans the same range
    c = complexity / max(complexity_levels - 1, 1)
    d = difficulty / max(difficulty_levels - 1, 1)
    sphere = trimesh.creation.icosphere(subdivisions)
    directions = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)

    lobes = int(round(10 * c)) if complexity else 0
    bumps = 3 + int(round(12 * c))
    radius = np.ones(len(directions))
    # narrower, longer lobes and more, narrower bumps as complexity grows
    radius += _bumps(rng, directions, lobes, width=(0.36 - 0.14 * c, 0.46 - 0.16 * c),
                     amplitude=(0.4 + 0.5 * c, 0.7 + 0.8 * c))
    radius += _bumps(rng, directions, bumps, width=(0.9 - 0.6 * c, 1.0 - 0.6 * c),
                     amplitude=(-(0.15 + 0.3 * max(c, d)), 0.1 + 0.15 * c))
    radius = np.maximum(radius, 0.3)

    axes = np.array([1.0, 1.0 / (1.0 + 1.6 * d), 1.0 / (1.0 + 3.2 * d)])
    vertices = directions * radius[:, None] * axes
    size = rng.uniform(MIN_SIZE, MAX_SIZE)
    vertices *= size / np.ptp(vertices, axis=0).max()
    mesh = trimesh.Trimesh(vertices=vertices, faces=sphere.faces, process=False)
    params = {
        "complexity": int(complexity), "difficulty": int(difficulty), "variant": int(variant), "seed": int(seed),
        "complexity_levels": int(complexity_levels), "difficulty_levels": int(difficulty_levels),
        "subdivisions": int(subdivisions), "lobes": lobes, "bumps": bumps, "size": round(float(size), 6),
        "aspect": [round(float(a), 6) for a in axes],
    }
    return GraspObject(name or f"adversarial/c{complexity}_d{difficulty}", mesh, source="adversarial", params=params)


def _bumps(rng, directions: np.ndarray, count: int, width: tuple[float, float], amplitude: tuple[float, float]) -> np.ndarray:
    """Sum of `count` Gaussian bumps over the sphere at random centres (angular width in rad)."""
    total = np.zeros(len(directions))
    for _ in range(count):
        centre = rng.normal(size=3)
        centre /= np.linalg.norm(centre)
        angle = np.arccos(np.clip(directions @ centre, -1.0, 1.0))
        sigma = rng.uniform(*width)
        total += rng.uniform(*amplitude) * np.exp(-0.5 * (angle / sigma) ** 2)
    return total
