"""One benchmark cell: one strategy, buffer size, seed and object order trained through a
stream, its loss matrices measured after every experience, checkpointed so that a killed
cell resumes at the next experience and ends bit-identical to an uninterrupted one.

A cell folder holds `checkpoint.pt` while it runs (model, strategy state: buffer,
regularizer state; every RNG; the loss rows so far), then `model.pt` (the final model)
and `result.json` (what the tables and figures are made from). The optimizer and its
schedule are made afresh for each experience, so a checkpoint at an experience's end has
no optimizer state to carry.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from nicag.errors import InputError
from nicag.train import stalled

CHECKPOINT_FORMAT = "nicag-bench-cell"
ROTATION_SEED = 7919  # the test sets' random rotations: one per object and bench seed


@dataclass(frozen=True)
class Cell:
    """method x buffer (0 for a strategy without one) x seed x order (0: the dataset's
    recorded order; k > 0: that order shuffled with seed k)."""

    method: str
    buffer: int
    seed: int
    order: int

    @property
    def key(self) -> str:
        return f"{self.method}_m{self.buffer}_s{self.seed}_o{self.order}"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def rotated(samples, name: str, seed: int):
    """`samples` (one object's) with cloud and grasps turned together by a rotation fixed
    by the object's name and the bench seed, so every method meets the same rotated test."""
    from nicag.data.augment import random_rotate
    from nicag.data.experience import object_seed

    generator = torch.Generator().manual_seed(object_seed(name, ROTATION_SEED + int(seed)))
    return random_rotate(samples, generator)[0]


def mean_loss(model, kinematics, samples, weights) -> float:
    """The mean of the paper's L over `samples`."""
    return mean_losses(model, kinematics, samples, weights)["paper"]


def mean_losses(model, kinematics, samples, weights, parts=("paper",)) -> dict[str, float]:
    """The means over `samples` of each loss part (nicag.cl.memory.LOSS_PARTS), from one
    pass of the model."""
    from nicag.train import evaluate_loss

    if not len(samples):
        return {part: math.nan for part in parts}
    terms = evaluate_loss(model, kinematics, samples, weights)
    return {part: float(getattr(terms, part).mean()) for part in parts}


def _matrix(rows: list[list[float]], n: int) -> list[list[float | None]]:
    return [[(None if (j >= len(row) or row[j] is None or math.isnan(row[j])) else row[j]) for j in range(n)]
            for row in rows] + [[None] * n for _ in range(n - len(rows))]


def run_cell(dataset, cell: Cell, folder: str | Path, config, model_preset="quick", params=None,
             progress=None, say=None) -> dict:
    """Train and measure one cell into `folder`; resumes from its checkpoint; returns the result.

    config: the nicag.train.TrainConfig of every experience. model_preset: a model preset
    name, or (name, points) to thin every cloud to that many points. progress(i, n) is called after
    each experience; say(message) is told where a cell resumes.
    """
    from nicag.cl.template import make_strategy
    from nicag.io import write_text_atomic
    from nicag.metrics import summarize
    from nicag.model import GraspCVAE, make_model_config, save_checkpoint
    from nicag.sealed import load_sealed, save_sealed

    folder = Path(folder)
    result_path = folder / "result.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the same arithmetic in every process: resumed runs end bit-identical
    try:
        preset, points = model_preset if isinstance(model_preset, tuple) else (model_preset, None)
        stream = dataset.stream(seed=cell.order if cell.order else None, points=points)
        n = len(stream)
        if n == 0:
            raise InputError("the dataset has no experiences")
        torch.manual_seed(cell.seed)
        model = GraspCVAE(dataset.hand(), make_model_config(preset, num_points=points or dataset.points or 1024))
        config = dataclasses.replace(config, seed=cell.seed)
        strategy = make_strategy(cell.method, model, config, params=params, memory_size=cell.buffer, seed=cell.seed)
        kinematics = strategy.kinematics
        rows = {"plain": [], "rotated": []}
        log = {"experience_seconds": [], "epochs": [], "wall_seconds": 0.0}
        checkpoint = folder / "checkpoint.pt"
        start = 0
        if checkpoint.exists():
            state = load_sealed(checkpoint, CHECKPOINT_FORMAT, "bench checkpoint")
            model.load_state_dict(state["model"])
            strategy.load_state_dict(state["strategy"])
            rows, log, start = state["rows"], state["log"], int(state["experience"]) + 1
            if say:
                say(f"{cell.key}: resuming at experience {start + 1} of {n}")
        tests = {}
        clock = [time.perf_counter()]

        def evaluate(i: int):
            # the training time of experience i ends here; evaluation is not counted
            spent = time.perf_counter() - clock[0]
            log["experience_seconds"].append(spent)
            log["wall_seconds"] += spent
            log["epochs"].append(len(strategy.history))
            log.setdefault("at_mean_grasp", []).append(stalled(strategy.history))
            sets = stream.test_sets(upto=i)
            for j, samples in enumerate(sets):
                if j not in tests:
                    name = stream.order[j]
                    tests[j] = (samples, rotated(samples, name, cell.seed))
            if strategy.learns_at_end:  # one model for the whole stream: every row is the final model's
                if i == n - 1:
                    for key, which in (("plain", 0), ("rotated", 1)):
                        final = [mean_loss(model, kinematics, tests[j][which], config.weights) for j in range(n)]
                        rows[key] = [final[:k + 1] for k in range(n)]
                else:
                    for key in rows:
                        rows[key].append([None] * (i + 1))
                return
            rows["plain"].append([mean_loss(model, kinematics, tests[j][0], config.weights) for j in range(i + 1)])
            rows["rotated"].append([mean_loss(model, kinematics, tests[j][1], config.weights) for j in range(i + 1)])

        def after_each(i: int):
            save_sealed(checkpoint, {"experience": i, "model": model.state_dict(), "strategy": strategy.state_dict(),
                                     "rows": rows, "log": log}, CHECKPOINT_FORMAT)
            if progress:
                progress(i, n)
            clock[0] = time.perf_counter()

        strategy.train_stream(stream, evaluate=evaluate, start=start, after_each=after_each)
        matrices = {k: _matrix(v, n) for k, v in rows.items()}
        metrics = {k: summarize(np.array([[np.nan if x is None else x for x in r] for r in m]))
                   for k, m in matrices.items()}
        if strategy.learns_at_end:  # one model never learnt anything after its rows: no forgetting to measure
            for m in metrics.values():
                m.update(average_forgetting=None, forgetting_curve=[None] * n, experience_forgetting=[None] * n)
        result = {
            "cell": cell.to_dict(), "key": cell.key, "objects": stream.order,
            "R": matrices,
            "metrics": metrics,
            "learns_at_end": strategy.learns_at_end,
            "table3": final_losses(model, kinematics, stream, config.weights, cell.seed),
            "train_grasps": sum(len(s) for s in stream.evaluation_sets("train", n - 1)),
            "params": dataclasses.asdict(strategy.params),
            "train_config": {k: v for k, v in dataclasses.asdict(config).items() if k != "augmentation"},
            **log,
        }
        save_checkpoint(model, folder / "model.pt", extra={"cell": cell.to_dict()})
        write_text_atomic(result_path, json.dumps(result, indent=1))
        checkpoint.unlink(missing_ok=True)
        return result
    finally:
        torch.set_num_threads(threads)


def final_losses(model, kinematics, stream, weights, seed: int) -> dict:
    """Table 3: the final model's mean loss (the paper's L) on the union of the test sets
    and of the training sets, without and with the random rotation; beside each, nicag's
    extra wrist terms (`<key>_wrist`)."""
    from nicag.data.samples import SampleSet

    out = {}
    n = len(stream)
    for split in ("test", "train"):
        sets = stream.evaluation_sets(split, n - 1)
        plain = SampleSet.concat(sets)
        turned = SampleSet.concat([rotated(s, name, seed) for s, name in zip(sets, stream.order)])
        for name, samples in (("plain", plain), ("rotated", turned)):
            means = mean_losses(model, kinematics, samples, weights, ("paper", "wrist"))
            out[f"{split}_{name}"], out[f"{split}_{name}_wrist"] = means["paper"], means["wrist"]
    return out
