"""IID-Offline: one model trained on the shuffled union of every experience of a dataset,
the upper bound of every continual strategy. A run folder holds everything it made."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import torch

from nicag.io import write_text_atomic


def union_samples(dataset, split: str):
    """The SampleSet of one split over every experience of a dataset, in stream order."""
    from nicag.train import SampleSet

    return SampleSet.concat([dataset.experience(name).samples(split) for name in dataset.order])


def train_offline(data_dir: str | Path, run_dir: str | Path, preset: str = "quick", epochs: int | None = None,
                  seed: int = 0, progress: bool = True) -> dict:
    """Train IID-Offline on a dataset folder into `run_dir`; resumable.

    Writes `model.pt` (the checkpoint), `log.jsonl` (one record per epoch), `loss.png`
    (the curves) and `summary.json` (test loss per experience and overall). A run killed
    midway continues from `state.pt`; a finished run is not trained again.
    """
    from nicag.data.storage import open_dataset
    from nicag.model import GraspCVAE, make_model_config, save_checkpoint
    from nicag.plotting import plot_training_curves
    from nicag.train import TRAIN_PRESETS, evaluate_loss, stalled, train_model

    run = Path(run_dir)
    summary_path = run / "summary.json"
    if summary_path.exists():
        return json.loads(summary_path.read_text())
    run.mkdir(parents=True, exist_ok=True)
    dataset = open_dataset(data_dir)
    hand = dataset.hand()
    config = TRAIN_PRESETS[preset]
    config = dataclasses.replace(config, seed=seed, **({"epochs": epochs} if epochs else {}))
    torch.manual_seed(seed)
    model = GraspCVAE(hand, make_model_config(preset, num_points=dataset.points or 1024))
    train, val = union_samples(dataset, "train"), union_samples(dataset, "val")
    state = run / "state.pt"
    history = train_model(model, train, val, config, log_path=run / "log.jsonl", progress=progress,
                          description="IID-Offline", resume_path=state)
    kin = hand.kinematics(dtype=torch.float32)
    per_object = {}
    for name in dataset.order:
        test = dataset.experience(name).samples("test")
        if len(test):
            per_object[name] = float(evaluate_loss(model, kin, test, config.weights).total.mean())
    summary = {
        "strategy": "iid_offline",
        "dataset": str(Path(data_dir).resolve()),
        "hand": hand.spec.name,
        "preset": preset,
        "epochs_run": len(history),
        "train_samples": len(train),
        "val_samples": len(val),
        "test_loss": float(sum(per_object.values()) / max(len(per_object), 1)),
        "test_loss_per_experience": per_object,
        "train_config": {k: v for k, v in config.to_dict().items()},
    }
    if stalled(history):
        summary["warning"] = (f"training never got below half of its first validation loss "
                              f"({history[0].get('val_total', history[0]['train_loss']):.1f}): the model stayed near "
                              f"the mean grasp; train again with another --seed")
    save_checkpoint(model, run / "model.pt", extra={"history": history, "summary": summary})
    plot_training_curves(history, run / "loss.png", title=f"IID-Offline on {Path(data_dir).name}")
    write_text_atomic(summary_path, json.dumps(summary, indent=2))
    state.unlink(missing_ok=True)
    return summary
