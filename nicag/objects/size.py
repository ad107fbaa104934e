"""Mesh units and the size check: a mesh read from a file must come out the size of a
graspable object, or it is refused with the scale that would make it one.

A file's numbers carry no unit. They are read as metres unless told otherwise, by
`scale` (metres per mesh unit) or `units` ("m", "cm", "mm"); nothing is guessed. After
scaling, an object whose largest extent is under `MIN_EXTENT` (1 cm) or over
`MAX_EXTENT` (40 cm), or whose mass is under `MIN_MASS` (1 g), is refused by
`check_size` with an ObjectSizeError that names the file, its extent and mass and the
`--scale` to give.
"""

from __future__ import annotations

import math
import numbers

from nicag.errors import InputError, ObjectError

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}  # metres per mesh unit
MIN_EXTENT = 0.01  # m: smaller is no object a hand grasps (or a file in other units)
MAX_EXTENT = 0.40  # m
MIN_MASS = 0.001  # kg
_TARGET_EXTENT = 0.1  # m: the size a suggested scale aims at when no unit gives a plausible one


class ObjectSizeError(ObjectError):
    """A mesh file's object is not a plausible size (largest extent 1-40 cm, mass 1 g or more)."""


def mesh_scale(scale=None, units: str | None = None) -> float:
    """Metres per mesh unit from `scale` (a positive number) and/or `units` (m, cm, mm);
    1.0 (metres) when neither is given. InputError when they disagree or are not valid."""
    if units is not None and units not in UNITS:
        raise InputError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    if scale is None:
        return UNITS[units] if units is not None else 1.0
    if isinstance(scale, (bool, str)) or not isinstance(scale, numbers.Real) or not math.isfinite(scale) or scale <= 0:
        raise InputError(f"scale must be a positive number of metres per mesh unit, got {scale!r}")
    if units is not None and not math.isclose(float(scale), UNITS[units], rel_tol=1e-9):
        raise InputError(f"scale {float(scale):g} and units {units!r} ({UNITS[units]:g} m per unit) disagree; "
                         f"give one of them")
    return float(scale)


def size_problem(extent: float, mass: float) -> str | None:
    """What makes an object of largest extent `extent` (m) and `mass` (kg) implausible, or None."""
    problems = []
    if extent < MIN_EXTENT:
        problems.append(f"smaller than {MIN_EXTENT * 100:g} cm")
    elif extent > MAX_EXTENT:
        problems.append(f"larger than {MAX_EXTENT * 100:g} cm")
    if mass < MIN_MASS:
        problems.append(f"lighter than {MIN_MASS * 1000:g} g")
    return " and ".join(problems) or None


def suggested_scale(extent: float, mass: float, scale: float) -> tuple[float, str | None]:
    """(scale, unit name or None) that makes an object of `extent` (m) and `mass` (kg) at
    `scale` plausible: the unit (m, cm, mm) that does, nearest 10 cm across, else the
    scale that makes the largest extent 10 cm (three significant digits)."""
    fits = []
    for name, candidate in UNITS.items():
        ratio = candidate / scale
        if size_problem(extent * ratio, mass * ratio ** 3) is None:
            fits.append((abs(math.log(extent * ratio / _TARGET_EXTENT)), candidate, name))
    if fits:
        _, candidate, name = min(fits)
        return candidate, name
    wanted = scale * _TARGET_EXTENT / extent
    return float(f"{wanted:.3g}"), None


def size_message(name: str, path, extent: float, mass: float, scale: float) -> str | None:
    """Why object `name`, read from file `path` at `scale` metres per mesh unit, with
    largest extent `extent` (m) and `mass` (kg), is refused, with the scale to give; or None."""
    problem = size_problem(extent, mass)
    if problem is None:
        return None
    suggestion, unit = suggested_scale(extent, mass, scale)
    return (f"{name} ({path}): {_number(extent * 100)} cm across and {_number(mass * 1000)} g at {scale:g} m per "
            f"mesh unit, {problem} for a grasp object (1 to {MAX_EXTENT * 100:g} cm, at least {MIN_MASS * 1000:g} g); "
            f"give --scale {suggestion:g}" + (f" (--units {unit})" if unit else "") + " to read it at a plausible size")


def check_size(name: str, path, extent: float, mass: float, scale: float) -> None:
    """Raise ObjectSizeError with `size_message` unless the object is a plausible size."""
    message = size_message(name, path, extent, mass, scale)
    if message is not None:
        raise ObjectSizeError(message)


def _number(value: float) -> str:
    """Three significant digits, without an exponent for large values (60000, not 6e+04)."""
    return f"{value:.0f}" if value >= 100 else f"{value:.3g}"
