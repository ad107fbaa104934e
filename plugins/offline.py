"""IID-Offline: the upper bound, the one strategy that declares it reads earlier data, and
`nicag train`, the job that runs it on a whole dataset.

schedule "joint" (the default): one model trained on the shuffled union of every
experience when the stream ends, the upper bound of the comparison; the phases before
train nothing, and every row of its loss matrix is that model's, so its forgetting is not
defined. schedule "cumulative": at phase i it trains on the shuffled union of experiences
0..i from the model of phase i-1, an upper bound at every point of the stream, at about
T / 2 times the joint model's cost.

`train_offline` (`nicag train`) runs the joint schedule through the template's loop
(nicag.train.fit) as `nicag bench` does, and adds the job around it: the run folder, a
per-epoch resume file, the log, the curves and the test losses.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from nicag.cl import Strategy
from nicag.counts import positive_int
from nicag.errors import InputError
from nicag.folder_lock import holds_folder
from nicag.io import write_text_atomic

SCHEDULES = ("joint", "cumulative")


@dataclass(frozen=True)
class OfflineParams:
    schedule: str = "joint"

    def __post_init__(self):
        if self.schedule not in SCHEDULES:
            raise InputError(f"schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")


class IIDOffline(Strategy):
    """Joint training on the union of the experiences; validation on their union too."""

    Params = OfflineParams
    trains_on_union = True

    @property
    def learns_at_end(self) -> bool:
        return self.params.schedule == "joint"


def union_samples(dataset, split: str):
    """The SampleSet of one split over every experience of a dataset, in stream order."""
    from nicag.data.samples import SampleSet

    return SampleSet.concat([dataset.experience(name).samples(split) for name in dataset.order])


@holds_folder("run_dir", "log")
def train_offline(data_dir: str | Path, run_dir: str | Path, preset: str = "quick", epochs: int | None = None,
                  seed: int = 0, progress: bool = True, restart: bool = False,
                  log: Callable[[str], None] | None = None) -> dict:
    """Train IID-Offline on a dataset folder into `run_dir`; resumable.

    Writes `job.json` (what the run is made from: nicag.jobs), `model.pt` (the checkpoint),
    `log.jsonl` (one record per epoch), `loss.png` (the curves) and `summary.json` (test
    loss per experience and overall). A run killed midway continues from `state.pt` when
    given the same dataset and options; a finished run is not trained again; a run folder
    of another dataset or other options is refused (JobError) unless `restart`, which
    deletes it and starts over. `log` receives messages such as "resuming at epoch ...".
    The run holds `run_dir` while it trains (nicag.folder_lock): a second job on it is
    refused (FolderInUseError) naming this one.
    """
    from nicag.data.errors import DatasetError
    from nicag.data.storage import open_dataset
    from nicag.jobs import Job, claim_folder, input_record
    from nicag.train import TRAIN_PRESETS

    say = log or (lambda message: None)
    if preset not in TRAIN_PRESETS:
        raise InputError(f"unknown training preset {preset!r}; presets: {', '.join(TRAIN_PRESETS)}")
    if epochs is not None:
        positive_int(epochs, "epochs")
    # inputs first: a run that cannot start leaves no folder behind
    dataset = open_dataset(data_dir)
    if len(dataset) == 0:
        raise DatasetError(f"{data_dir}: the dataset has no experiences"
                           f"{'' if dataset.complete else ' yet (its `nicag data make` run was stopped early)'}")
    config = dataclasses.replace(TRAIN_PRESETS[preset], seed=seed, **({"epochs": epochs} if epochs else {}))
    job = Job("nicag train", inputs={"data": input_record(data_dir, dataset.digest())},
              options={"strategy": "iid_offline", "preset": preset, "epochs": config.epochs, "seed": seed})
    run = Path(run_dir)
    claim = claim_folder(run, job, restart=restart)
    summary_path = run / "summary.json"
    if claim.resuming and summary_path.exists():
        say(f"{run}: finished before, nothing to do")
        return json.loads(summary_path.read_text())
    with claim.writing():
        return _train(dataset, data_dir, run, preset, config, seed, progress, say)


def _train(dataset, data_dir, run: Path, preset: str, config, seed: int, progress: bool, say) -> dict:
    from nicag.cl.template import LoopOptions
    from nicag.data.errors import DatasetError
    from nicag.model import GraspCVAE, make_model_config, save_checkpoint
    from nicag.plotting import plot_training_curves
    from nicag.train import best_record, evaluate_loss, mean_grasp_reading, stalled

    summary_path = run / "summary.json"
    hand = dataset.hand()
    torch.manual_seed(seed)
    model = GraspCVAE(hand, make_model_config(preset, num_points=dataset.points or 1024))
    stream = dataset.stream()  # reads each experience file once; training and the counts share it
    last = len(stream) - 1
    train_count = sum(len(s) for s in stream.evaluation_sets("train", last))
    if train_count == 0:
        raise DatasetError(f"{data_dir}: the dataset has no training grasps")
    state = run / "state.pt"
    strategy = IIDOffline(model, config, params={"schedule": "joint"}, seed=seed)
    strategy.name = "offline"  # the registered name, as make_strategy would set it
    strategy.loop_options = LoopOptions(log_path=run / "log.jsonl", progress=progress, description="IID-Offline",
                                        resume_path=state, report=say)
    torch.manual_seed(seed)  # the VAE's sampling noise starts from the seed, after the weights are drawn
    strategy.train_stream(stream)
    history = strategy.history
    kin = strategy.kinematics
    terms = {name: evaluate_loss(model, kin, test, config.weights)
             for name, test in zip(stream.order, stream.test_sets(last)) if len(test)}
    per_object = {name: float(t.paper.mean()) for name, t in terms.items()}  # the paper's L
    wrist = {name: float(t.wrist.mean()) for name, t in terms.items()}
    summary = {
        "strategy": "iid_offline",
        "dataset": str(Path(data_dir).resolve()),
        "hand": hand.spec.name,
        "preset": preset,
        "epochs_run": len(history),
        "train_samples": train_count,
        "val_samples": sum(len(s) for s in stream.evaluation_sets("val", last)),
        "test_loss": float(sum(per_object.values()) / max(len(per_object), 1)),
        "test_loss_per_experience": per_object,
        "test_wrist_loss": float(sum(wrist.values()) / max(len(wrist), 1)),
        "train_config": {k: v for k, v in config.to_dict().items()},
    }
    best = best_record(history)
    summary["left_mean_grasp"] = not stalled(history)
    if stalled(history):
        summary["warning"] = (f"training ended at the mean grasp ({mean_grasp_reading(best)}); train again "
                              f"with another --seed or more data")
    save_checkpoint(model, run / "model.pt", extra={"history": history, "summary": summary})
    plot_training_curves(history, run / "loss.png", title=f"IID-Offline on {Path(data_dir).name}")
    write_text_atomic(summary_path, json.dumps(summary, indent=2))
    state.unlink(missing_ok=True)
    return summary
