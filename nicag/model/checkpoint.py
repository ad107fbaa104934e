"""Checkpoints: a torch state dict plus the config and hand name, sealed with the sha256 of
their payload (nicag.sealed) and read with weights_only=True."""

from __future__ import annotations

from pathlib import Path

import torch

from nicag.errors import CheckpointError, NicagError

FORMAT = "nicag-checkpoint"
VERSION = 1  # of the payload; the seal around it has its own (nicag.sealed)


def save_checkpoint(model, path: str | Path, extra: dict | None = None) -> Path:
    """Write model weights, config and hand name to `path` atomically.

    `extra` holds plain data (numbers, strings, lists, dicts, tensors), e.g. the training
    history or a strategy's state.
    """
    from nicag.sealed import save_sealed

    payload = {
        "format": FORMAT,
        "version": VERSION,
        "hand": model.hand_name,
        "config": model.config.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "extra": extra or {},
    }
    return save_sealed(path, payload, FORMAT)


def read_checkpoint(path: str | Path) -> dict:
    """The checkpoint's contents, its digest checked; raises CheckpointError naming the file."""
    from nicag.sealed import load_sealed

    path = Path(path)
    if path.is_dir():
        path = path / "model.pt"
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    payload = load_sealed(path, FORMAT, "checkpoint")
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path} is not a nicag checkpoint")
    if payload.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path} has format version {payload.get('version')}; this nicag reads {VERSION}")
    for key in ("hand", "config", "state_dict"):
        if key not in payload:
            raise CheckpointError(f"checkpoint {path} lacks {key!r}")
    payload["path"] = str(path)
    return payload


def load_checkpoint(path: str | Path, hand=None):
    """The GraspCVAE stored at `path` (a file, or a run folder holding model.pt).

    `hand` (a name, HandSpec or Hand) defaults to the registered hand named in the file;
    a checkpoint of another hand is refused.
    """
    from nicag.hand import load_hand
    from nicag.model.config import ModelConfig
    from nicag.model.cvae import GraspCVAE

    payload = read_checkpoint(path)
    hand = load_hand(hand if hand is not None else payload["hand"])
    if hand.spec.name != payload["hand"]:
        raise CheckpointError(
            f"checkpoint {payload['path']} was trained for hand {payload['hand']!r}, not {hand.spec.name!r}"
        )
    config = dict(payload["config"])
    # files written before these fields existed predicted the wrist, in the object frame
    config.setdefault("translation_reference", "wrist")
    config.setdefault("canonical_heading", False)
    try:
        model = GraspCVAE(hand, ModelConfig.from_dict(config))
        model.load_state_dict(payload["state_dict"])
    except (RuntimeError, NicagError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {payload['path']} does not fit its model: {exc}") from None
    model.checkpoint_extra = payload.get("extra", {})
    model.eval()
    return model
