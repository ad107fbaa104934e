"""Supervised training of the grasp model: minibatches, Adam, the paper's schedule.

`fit` is the toolkit's one training loop: `train_model` runs it on a SampleSet, and every
continual strategy (nicag.cl.template) runs it on each experience with its own loss terms
and callbacks as `LoopHooks`. IID-Offline, the upper bound, is the `offline` strategy:
this loop on the shuffled union of all experiences.
"""

from __future__ import annotations

import copy
import json
import math
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch

from nicag.data.augment import Augmentation
from nicag.data.samples import SampleSet  # re-exported: nicag.train.SampleSet
from nicag.errors import InputError
from nicag.losses import LossWeights, mean_grasp_loss, model_loss
from nicag.model.physics import TERMS as PHYSICS_TERMS, PhysicsWeights, evaluate_physics, physics_losses
from nicag.weight_average import WeightAverage


MONITORS = ("median", "mean")


@dataclass
class TrainConfig:
    """The paper: 150 epochs, batch 512, lr 0.002 divided by 10 on a validation plateau."""

    epochs: int = 150
    batch_size: int = 512
    lr: float = 2e-3
    lr_factor: float = 0.1
    plateau_patience: int = 5
    min_lr: float = 2e-6
    # epochs without a better validation loss; epochs whose validation loss is still at
    # the mean grasp's (`at_mean_grasp`) never count toward it
    early_stop_patience: int = 15
    # the KL weight rises linearly from 1/n to its full value over the first n epochs of
    # each training (each experience); 0 keeps it full throughout (the paper's protocol).
    # Why: with one object a batch, a decoder that ignores the code is the easy way down
    # the KL term, and the model then stays at the object's mean grasp (posterior collapse)
    kl_warmup_epochs: int = 0
    # the warm-up's clock counts only epochs that left the mean grasp: the KL weight holds
    # at its first step until training leaves it, then rises (a ramp that reached full
    # weight first sent some trainings back to the mean grasp, benchmarks/README.md)
    kl_warmup_waits: bool = False
    seed: int = 0
    weights: LossWeights = field(default_factory=LossWeights)
    # the training terms beyond reconstruction (nicag.model.physics); OFF turns them off
    physics: PhysicsWeights = field(default_factory=PhysicsWeights)
    # applied to every training batch (never to validation): None trains on the data as is
    augmentation: Augmentation | None = None
    # decay of an exponential moving average of the weights (nicag.weight_average), which
    # is what validation judges and what training returns; None uses the last step's weights
    weight_average: float | None = None
    # a floor on the optimizer steps of one training: a training set of few batches runs
    # more epochs than `epochs` (`epochs_for`); 0 keeps `epochs`. Why: one object's 60
    # grasps at batch 32 are 2 steps an epoch, 300 in 150 epochs, too few for a model
    # trained from scratch to leave the mean grasp (benchmarks/README.md)
    min_steps: int = 0
    # what the schedule, the early stop, the best epoch and the mean-grasp test read on
    # validation: "median", the median over the validation grasps of each grasp's loss, or
    # "mean" (val_total, the L). Why the median: a validation split of 20 grasps holds a
    # few from a mode no training grasp shares (one grasp on the far side of a cylinder
    # weighs 20 of a mean of 47), and the mean then chose an epoch-22 model that had lost
    # the earlier objects (refined grasps 0% on all, against 100% on three of four with the
    # median; benchmarks/README.md, "Validation by the median")
    monitor: str = "median"

    def __post_init__(self):
        for name in ("epochs", "batch_size", "min_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "min_steps" else 1):
                raise InputError(f"TrainConfig.{name} must be a {'non-negative' if name == 'min_steps' else 'positive'} "
                                 f"integer, got {value!r}")
        n = self.kl_warmup_epochs
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise InputError(f"TrainConfig.kl_warmup_epochs must be a non-negative integer, got {n!r}")
        if self.monitor not in MONITORS:
            raise InputError(f"TrainConfig.monitor must be one of {', '.join(MONITORS)}, got {self.monitor!r}")
        if not isinstance(self.kl_warmup_waits, bool):
            raise InputError(f"TrainConfig.kl_warmup_waits must be True or False, got {self.kl_warmup_waits!r}")

    def to_dict(self) -> dict:
        return asdict(self)


# Turning an object and its grasps together about the vertical leaves the grasp as good as
# it was (the success test treats every gravity direction alike): extra data for a small stream.
UPRIGHT_TURNS = Augmentation(max_dropout=0.0, rotate=True, rotation_axis=(0.0, 0.0, 1.0))

TRAIN_PRESETS = {
    # a quick stream has about 720 training samples (12 objects x 60): batches of 32 give the
    # model enough steps, and the longer patience lets it leave the mean grasp first (with
    # batches of 64 and patience 8 / 20 it never did, seeds 0 and 1); the turns were no
    # better on validation here (28.1 against 27.7 without), so none
    "quick": TrainConfig(epochs=300, batch_size=32, plateau_patience=15, early_stop_patience=40),
    "paper": TrainConfig(),
}


# a validation reconstruction loss above this share of the mean-grasp baseline's has not
# left the mean grasp: a model that predicts each object's mean grasp scores 1.0 by
# definition; the quick stream's models that learned their grasps ended near 0.07
MEAN_GRASP_SHARE = 0.8


def epochs_for(config: TrainConfig, samples: int) -> int:
    """The epochs a training on `samples` training grasps runs at most: `config.epochs`,
    or more where that many epochs of ceil(samples / batch_size) steps stay below
    `config.min_steps` steps."""
    steps = max(1, math.ceil(samples / config.batch_size))
    return max(config.epochs, math.ceil(config.min_steps / steps))


def training_weights(config: TrainConfig, epoch: int, history: list[dict] | None = None) -> LossWeights:
    """The loss weights that epoch `epoch` (from 0) trains with: `config.weights`, the KL
    weight scaled by (k + 1) / n during the warm-up, n = `config.kl_warmup_epochs` but at
    most `config.epochs` (a shortened training still ends at the full weight), k = `epoch`,
    or with `config.kl_warmup_waits` the epochs of `history` (this training's records so
    far) that were not at the mean grasp."""
    n = min(config.kl_warmup_epochs, config.epochs)
    k = epoch
    if config.kl_warmup_waits:
        k = sum(not record.get("at_mean_grasp", False) for record in (history or [])[:epoch])
    if n <= 0 or k + 1 >= n:
        return config.weights
    return replace(config.weights, kl=config.weights.kl * (k + 1) / n)


def median(values: torch.Tensor) -> float:
    """The median of a 1-D tensor (the mean of the two middle values for an even count)."""
    return float(torch.quantile(values.detach().double(), 0.5))


def _mean_grasp_comparison(record: dict) -> tuple[str, float, float] | None:
    """(what was compared, the reconstruction loss, the mean-grasp baseline) of an epoch
    record: the validation medians where recorded (`TrainConfig.monitor`), else the
    validation means, else the training loss; None for a record with no baseline."""
    if "val_median_reconstruction" in record:
        return ("the median of its validation reconstruction losses", record["val_median_reconstruction"],
                record["val_baseline_median"])
    if "val_baseline" in record:
        return ("the mean of its validation reconstruction losses", record["val_total"] - record.get("val_kl", 0.0),
                record["val_baseline"])
    if "train_baseline" in record:
        return "its training loss", record["train_loss"], record["train_baseline"]
    return None


def at_mean_grasp(record: dict, share: float = MEAN_GRASP_SHARE) -> bool:
    """True for an epoch record whose reconstruction loss (validation's when recorded, else
    training's) is at least `share` of the mean-grasp baseline of the same samples: the
    model predicts about each object's mean grasp and has not learned its grasps. A
    record judged by the median (`TrainConfig.monitor`) compares the medians over the
    validation grasps of both."""
    compared = _mean_grasp_comparison(record)
    return compared is not None and compared[1] >= share * compared[2]


def mean_grasp_reading(record: dict) -> str:
    """In words, what `at_mean_grasp` compared for `record`: the reading (median or mean),
    the reconstruction loss and the mean-grasp baseline, e.g. "the median of its
    validation reconstruction losses, 35.0, against 0.8 x the mean grasp's 40.0"."""
    compared = _mean_grasp_comparison(record)
    if compared is None:
        return "no mean-grasp baseline recorded"
    what, loss, baseline = compared
    return f"{what}, {loss:.1f}, against {MEAN_GRASP_SHARE:g} x the mean grasp's {baseline:.1f}"


def best_record(history: list[dict]) -> dict | None:
    """The record of the epoch whose weights training returned (the best monitored loss)."""
    if not history:
        return None
    return min(history, key=lambda r: r.get("monitored", r.get("val_total", r.get("train_loss", math.inf))))


def stalled(history: list[dict]) -> bool:
    """True when the weights training returned are still at the mean grasp (`at_mean_grasp`
    of the best epoch's record): the model did not learn its grasps (docs/model.md)."""
    best = best_record(history)
    return best is not None and at_mean_grasp(best)


@torch.no_grad()
def evaluate_loss(model, kinematics, samples: SampleSet, weights: LossWeights = LossWeights(), batch_size: int = 1024):
    """Per-sample loss terms of `samples` under the model (z = mean of q), as one LossTerms."""
    from nicag.losses import LossTerms

    was_training = model.training
    model.eval()
    parts = [model_loss(model, kinematics, b.points, b.grasps, b.object_index, weights, sample=False)
             for b in samples.batches(batch_size, shuffle=False)]
    model.train(was_training)
    return LossTerms(*(torch.cat([getattr(p, name) for p in parts]) for name in
                       ("total", "vertices", "joints", "translation", "rotation", "kl")))


def sharing(model):
    """The model's `sharing_point_features()` block, or nothing for a model without one."""
    share = getattr(model, "sharing_point_features", None)
    return share() if share is not None and torch.is_grad_enabled() else nullcontext()


STATE_FORMAT = "nicag-training-state"


def _save_state(path: Path, **state) -> None:
    from nicag.sealed import save_sealed

    save_sealed(path, state, STATE_FORMAT)


def _load_state(path: Path) -> dict:
    from nicag.errors import CheckpointError
    from nicag.sealed import load_sealed

    try:
        return load_sealed(path, STATE_FORMAT, "training state")
    except CheckpointError as exc:
        raise CheckpointError(f"{exc}; delete it to start over") from None


class LoopHooks:
    """Where a caller of `fit` acts: the loss terms of each minibatch, and points before
    and after each epoch and step. The defaults train on the batch's mean grasp loss."""

    def minibatch_losses(self, model, kinematics, batch, weights) -> dict[str, torch.Tensor]:
        """The named terms (scalars) whose sum one step minimises; "current" is the grasp
        loss of the training batch itself (the epoch record's `train_loss`)."""
        loss = model_loss(model, kinematics, batch.points, batch.grasps, batch.object_index, weights)
        return {"current": loss.total.mean()}

    def physics_samples(self, batch):
        """The grasps the step's training terms (nicag.model.physics) score: those the step
        trained on. The defaults: the batch itself."""
        return batch

    def before_epoch(self, epoch: int) -> None: pass
    def before_minibatch(self, batch) -> None: pass
    def before_backward(self, losses: dict) -> None: pass
    def after_update(self) -> None: pass
    def after_minibatch(self) -> None: pass
    def after_epoch(self, record: dict) -> None: pass


def train_model(model, train: SampleSet, val: SampleSet | None = None, config: TrainConfig | None = None,
                log_path: str | Path | None = None, progress: bool = True, description: str = "train",
                resume_path: str | Path | None = None, report=None) -> list[dict]:
    """Train in place; return one record per epoch (also appended to `log_path` as JSON lines).

    The batches and the VAE's sampling noise come from `config.seed`; the rest is `fit`'s.
    """
    config = config or TrainConfig()
    generator = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)
    return fit(model, train, val, config, generator=generator, log_path=log_path, progress=progress,
               description=description, resume_path=resume_path, report=report)


def fit(model, train: SampleSet, val: SampleSet | None = None, config: TrainConfig | None = None, *,
        generator: torch.Generator, hooks: LoopHooks | None = None, kinematics=None, history: list | None = None,
        log_path: str | Path | None = None, progress: bool = False, description: str = "train",
        resume_path: str | Path | None = None, report=None) -> list[dict]:
    """The one training loop (`train_model` and every continual strategy run it): Adam at
    `config.lr`, the rate times `config.lr_factor` on a plateau of the validation loss
    (never while at the mean grasp), the KL weight warmed up over
    `config.kl_warmup_epochs` (`training_weights`; the hooks get those weights), at
    most `epochs_for(config, len(train))` epochs (`config.epochs`, or more to reach
    `config.min_steps` optimizer steps) of minibatches drawn by `generator`, an early stop, and
    the weights of the best validation epoch (the training loss's without a validation
    set) restored at the end; with `config.weight_average`, those are the averaged weights.
    `config.augmentation` is applied to every training batch.

    `hooks` (a LoopHooks) gives each minibatch's loss terms and is called around every
    epoch and step. Each epoch appends one record to `history` (a list, filled in place;
    a new one by default): `epoch`, `train_loss` (the per-grasp mean of the "current"
    term), `train_<term>` for every other term, `lr`, `val_total` and each `val_` term,
    `seconds`. With `resume_path`, the whole training state is written there after every
    epoch, and a run that finds it continues from it: a killed run loses at most the epoch
    it was in, and `log_path` is cut back to the epochs the state holds. `report` (a
    callable) is told where a run resumes.
    """
    from tqdm.auto import tqdm

    config = config or TrainConfig()
    hooks = hooks or LoopHooks()
    if len(train) == 0:
        raise InputError("cannot train on an empty sample set")
    epochs = epochs_for(config, len(train))
    if kinematics is None:
        kinematics = model.hand.kinematics(dtype=torch.float32)
    # foreach: one batched update over all tensors (the same numbers, a third of a small model's step on a CPU)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, foreach=True)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimizer, factor=config.lr_factor, patience=config.plateau_patience, min_lr=config.min_lr)
    average = WeightAverage(model, config.weight_average) if config.weight_average is not None else None
    history = [] if history is None else history
    best, best_state, stale = math.inf, None, 0
    # the mean-grasp baseline: the loss of predicting each object's mean grasp for every sample
    judged = val if val is not None and len(val) else train
    with torch.no_grad():
        baseline_rows = mean_grasp_loss(kinematics, judged, config.weights)
    baseline, baseline_median = float(baseline_rows.mean()), median(baseline_rows)
    baseline_key = "val_baseline" if judged is val else "train_baseline"
    resume_path = Path(resume_path) if resume_path else None
    if resume_path is not None and resume_path.exists():
        state = _load_state(resume_path)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])  # the VAE's sampling noise
        best, best_state, stale = state["best"], state["best_state"], state["stale"]
        history[:] = state["history"]
        if average is not None and state.get("weight_average") is not None:
            average.load_state_dict(state["weight_average"])
        if report is not None:
            more = len(history) < epochs and stale < config.early_stop_patience
            report(f"{resume_path.parent}: resuming at epoch {len(history) + 1} of {epochs}" if more else
                   f"{resume_path.parent}: resuming after its last epoch ({len(history)}), to finish the run")
        if log_path:  # an epoch logged after the last saved state is run again: log it once
            from nicag.io import write_text_atomic

            write_text_atomic(log_path, "".join(json.dumps(r) + "\n" for r in history))
    first = len(history)
    log = open(log_path, "a") if log_path else None
    bar = tqdm(range(first, epochs), desc=description, unit="epoch", disable=not progress, dynamic_ncols=True,
               initial=first, total=epochs)
    try:
        for epoch in bar:
            if stale >= config.early_stop_patience:
                break
            hooks.before_epoch(epoch)
            weights = training_weights(config, epoch, history)
            model.train()
            start, totals, seen = time.perf_counter(), {}, 0
            for batch in train.batches(config.batch_size, generator):
                if config.augmentation is not None:
                    batch = config.augmentation(batch, generator)
                hooks.before_minibatch(batch)
                with sharing(model):
                    losses = hooks.minibatch_losses(model, kinematics, batch, weights)
                    if "current" not in losses:
                        raise InputError(f"{type(hooks).__name__}.minibatch_losses must give the batch's own loss as "
                                         f"'current'; it gave {', '.join(map(repr, losses)) or 'nothing'}")
                    if config.physics.active:  # the same terms for every strategy, on every grasp it trained on
                        losses.update(physics_losses(model, kinematics, hooks.physics_samples(batch), config.physics))
                hooks.before_backward(losses)
                optimizer.zero_grad(set_to_none=True)
                sum(losses.values()).backward()
                optimizer.step()
                if average is not None:
                    average.update(model)
                hooks.after_update()
                hooks.after_minibatch()
                for key, value in losses.items():  # per grasp: a short last batch weighs what it holds
                    totals[key] = totals.get(key, 0.0) + float(value.detach()) * len(batch)
                seen += len(batch)
            record = {"epoch": epoch + 1,
                      **{("train_loss" if k == "current" else f"train_{k}"): v / seen for k, v in totals.items()},
                      "lr": optimizer.param_groups[0]["lr"]}
            monitored = record["train_loss"] + sum(record.get(f"train_{k}", 0.0) for k in PHYSICS_TERMS)
            if val is not None and len(val):
                with average.applied(model) if average is not None else nullcontext():
                    terms = evaluate_loss(model, kinematics, val, config.weights)
                    physics = evaluate_physics(model, kinematics, val, config.physics, seed=config.seed)
                record.update({f"val_{k}": v for k, v in terms.mean().items()})
                record.update({f"val_{k}": v for k, v in physics.items()})
                # the training objective on validation: what the schedule, the early stop
                # and the best epoch follow (val_total stays the mean, the L)
                validation = record["val_total"]
                if config.monitor == "median":
                    validation = median(terms.total)
                    record["val_median"] = validation
                    record["val_median_reconstruction"] = median(terms.total - terms.kl)
                    record["val_baseline_median"] = baseline_median
                monitored = validation + sum(physics.values())
            record[baseline_key] = baseline
            record["monitored"] = monitored
            record["at_mean_grasp"] = at_mean_grasp(record)
            record["seconds"] = time.perf_counter() - start
            if not record["at_mean_grasp"]:  # a plateau at the mean grasp is no convergence: keep the rate
                scheduler.step(monitored)
            history.append(record)
            if log:
                log.write(json.dumps(record) + "\n")
                log.flush()
            bar.set_postfix(loss=f"{monitored:.3f}", lr=f"{record['lr']:.0e}")
            if monitored < best - 1e-9:
                kept = average.state if average is not None else model.state_dict()
                best, best_state = monitored, copy.deepcopy(kept)
                stale = 0
            elif not record["at_mean_grasp"]:  # never stop early while still at the mean grasp
                stale += 1
            if resume_path is not None:
                _save_state(resume_path, model=model.state_dict(), optimizer=optimizer.state_dict(),
                            scheduler=scheduler.state_dict(), generator=generator.get_state(),
                            torch_rng=torch.get_rng_state(), best=best,
                            best_state=best_state, stale=stale, history=history,
                            weight_average=average.state_dict() if average is not None else None)
            hooks.after_epoch(record)
    finally:
        if log:
            log.close()
        bar.close()
    if best_state is not None:
        model.load_state_dict(best_state)
    return history
