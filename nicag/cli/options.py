"""Argument types shared by the subcommands: bad values are usage errors naming the option."""

from __future__ import annotations

import argparse


def count(text: str) -> int:
    """A positive whole number (argparse names the option in its error)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value

