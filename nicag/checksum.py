"""sha256 checksums, the one way nicag checks a file it reads back.

A dataset's manifest records the digest of each experience file; a checkpoint or training
state carries the digest of its own payload (nicag.sealed). Either way a mismatch is one
line naming the file.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from nicag.errors import NicagError


def sha256_bytes(data: bytes) -> str:
    """Hex sha256 of `data`."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def mismatch_message(path, found: str, expected, recorded_by: str = "the recorded") -> str:
    """The one-line report of a file whose digest is not the one recorded for it."""
    return (f"{path}: bad checksum: sha256 {found[:12]}... does not match {recorded_by} {str(expected)[:12]}... "
            "(the file changed or is corrupt)")


def verify(path, found: str, expected, error: type[Exception] = NicagError, recorded_by: str = "the recorded") -> None:
    """Raise `error` with mismatch_message unless `found` is `expected`."""
    if found != expected:
        raise error(mismatch_message(path, found, expected, recorded_by))


def folder_digest(path: str | Path, suffixes: tuple[str, ...] | None = None) -> str:
    """One sha256 over the names and contents of the files under `path` (those ending in
    `suffixes`, or all but a job's lock file), so a changed, added or removed file changes it."""
    from nicag.folder_lock import LOCK_FILE

    root = Path(path)
    digest = hashlib.sha256()
    for file in sorted(p for p in root.rglob("*") if p.is_file() and p.name != LOCK_FILE):
        if suffixes is None or file.suffix.lower() in suffixes:
            digest.update(f"{file.relative_to(root).as_posix()}\0{sha256_file(file)}\n".encode())
    return digest.hexdigest()
