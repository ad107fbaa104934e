"""Errors of the data layer, each naming the file, object or experience that is wrong."""

from __future__ import annotations

from nicag.errors import NicagError


class DatasetError(NicagError):
    """A dataset folder, manifest or experience file is missing, corrupt or inconsistent."""


class PhaseAccessError(NicagError):
    """Training code asked for an experience it has not reached yet, or for a test split."""
