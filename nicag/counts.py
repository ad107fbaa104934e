"""Counts checked where they enter: a bad one is refused with its option's name."""

from __future__ import annotations

from nicag.errors import InputError


def positive_int(value, name: str) -> int:
    """`value` as an int when it is a whole number of at least 1; InputError naming it otherwise."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    return int(value)
