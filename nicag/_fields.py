"""Dataclass fields set by name, with unknown names refused by name."""

from __future__ import annotations

import dataclasses
from typing import Iterable

from nicag.errors import InputError


def check_field_names(cls, names: Iterable[str], exclude: Iterable[str] = (), error=InputError) -> None:
    """Raise `error` listing any of `names` that is not a field of dataclass `cls`."""
    valid = {f.name for f in dataclasses.fields(cls)} - set(exclude)
    unknown = sorted(set(names) - valid)
    if unknown:
        raise error(f"unknown {cls.__name__} field(s) {', '.join(unknown)}; valid: {', '.join(sorted(valid))}")


def replace_checked(instance, **changes):
    """dataclasses.replace, with unknown field names refused by name."""
    check_field_names(type(instance), changes)
    return dataclasses.replace(instance, **changes)
