"""Torch files that carry the sha256 of their payload, checked on every read.

The payload (a dict of plain data and tensors) is serialized with torch.save, and that
byte string is stored beside its digest and a format name:

    {"format": ..., "version": ..., "sha256": hex, "payload": uint8 tensor of those bytes}

Both layers are read with weights_only=True, so a file cannot run code when loaded.
"""

from __future__ import annotations

import io
from pathlib import Path

import torch

from nicag.checksum import sha256_bytes, verify
from nicag.errors import CheckpointError

SEALED_VERSION = 2  # version 1 files were the bare payload, unchecked


def save_sealed(path: str | Path, payload: dict, format: str) -> Path:
    """Write `payload` to `path` atomically, with its digest."""
    from nicag.io import atomic_path

    buffer = io.BytesIO()
    torch.save(payload, buffer)
    data = buffer.getvalue()
    path = Path(path)
    with atomic_path(path) as tmp:
        # a tensor, not bytes: torch pickles bytes as text, many times slower and larger
        sealed = torch.frombuffer(bytearray(data), dtype=torch.uint8)
        torch.save({"format": format, "version": SEALED_VERSION, "sha256": sha256_bytes(data), "payload": sealed}, tmp)
    return path


def load_sealed(path: str | Path, format: str, what: str) -> dict:
    """The payload in `path`, its digest checked; CheckpointError in one line naming the file.

    A version 1 file (the payload itself, written before files carried a digest) is
    returned as it is, unchecked.
    """
    path = Path(path)
    outer = _torch_load(path, what)
    if not isinstance(outer, dict):
        raise CheckpointError(f"{what} {path} is not a nicag {what}")
    if "payload" not in outer:
        return outer  # version 1
    if outer.get("format") != format:
        raise CheckpointError(f"{what} {path} is not a nicag {what} (format {outer.get('format')!r})")
    sealed = outer.get("payload")
    if outer.get("version") != SEALED_VERSION or not isinstance(sealed, torch.Tensor) or sealed.dtype != torch.uint8:
        raise CheckpointError(f"{what} {path} has format version {outer.get('version')!r}; "
                              f"this nicag reads up to {SEALED_VERSION}")
    data = sealed.numpy().tobytes()
    verify(f"{what} {path}", sha256_bytes(data), outer.get("sha256"), CheckpointError, "the digest it carries")
    return _torch_load(io.BytesIO(data), what, path)


def _torch_load(source, what: str, path=None):
    try:
        return torch.load(source, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{what} {path or source} does not exist") from None
    except Exception as exc:  # truncated zip, pickle errors, foreign (unsafe) objects
        detail = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
        raise CheckpointError(f"{what} {path or source} is corrupt or not a nicag {what} ({detail})") from None
