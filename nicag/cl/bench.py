"""`nicag bench`: methods x buffer sizes x seeds x object orders on one dataset.

A bench folder is one job (nicag.jobs): the dataset and the training settings. Its cells
(nicag.cl.cell) each live in `cells/<key>/` and write their own results, so a rerun skips
finished cells, a killed one resumes at its next experience, and a rerun asking for more
seeds or methods adds cells to the same folder. The tables and figures (nicag.cl.report)
are made from the cells asked for.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from nicag.cl.cell import Cell, run_cell
from nicag.errors import InputError
from nicag.folder_lock import holds_folder
from nicag.train import TrainConfig

METHODS = ("finetune", "offline", "ewc", "si", "er", "er-rm", "ni-wl", "ni-wl-rd", "ni-wl-rm", "ni-wl-rm-kd")
PAPER_STREAM_GRASPS = 600_000  # about: 278 objects, 60% of over a million grasps for training
PAPER_BUFFERS = (1000, 5000, 10000)


@dataclass(frozen=True)
class BenchPreset:
    """What a bench runs. `train` is every experience's training loop (the same for every
    method); `model` the model preset; `unseen` the adversarial objects of --simulate."""

    methods: tuple = METHODS
    buffers: tuple = (48, 192)
    seeds: tuple = (0,)
    orders: tuple = (0,)
    train: TrainConfig = field(default_factory=TrainConfig)
    model: str = "quick"
    unseen: int = 6
    grasps_per_object: int = 20
    # points per object cloud the model sees (each cloud thinned to a fixed random subset);
    # None keeps the dataset's
    points: int | None = None


BENCH_PRESETS = {
    # the quick stream has 12 objects of 60 training grasps: 48 and 192 grasps are 4 and
    # 16 per object (the paper's 1K and 5K are 3.6 and 18 per object of 278). A model
    # trained from scratch on one object's 60 grasps stays at its mean grasp through 150
    # epochs with the KL weight full from the start (3 of 3 seeds on sphere_01); warming the
    # KL weight up over 100 epochs it leaves by epoch 80-110 in 3 of 3 (docs/continual.md);
    # with the warm-up's clock waiting at the mean grasp, seed 1 leaves at epoch 75 instead
    # of 112 and ends at val L 37 instead of 90 (benchmarks/first_experience.py s1 s1+wait).
    # 256-point clouds make each step about a third as costly as 1024 do. At least 600
    # steps per experience: one object's 60 grasps are 2 batches an epoch, 300 steps in 150
    # epochs, and with them the first model's A_1 was 58.7 (NI-WL-RM-KD, seed 0) and its mAL
    # 1.93x IID-Offline's; with 600, A_1 22.0 and 1.13x (benchmarks/README.md). IID-Offline's
    # one training of 720 grasps has 3450 steps, above the floor: it is unchanged
    "quick": BenchPreset(train=TrainConfig(epochs=150, batch_size=32, plateau_patience=30, early_stop_patience=60,
                                           kl_warmup_epochs=100, kl_warmup_waits=True, min_steps=600),
                         points=256),
    # the paper: 150 epochs, batch 512, buffers of 1K, 5K and 10K
    "paper": BenchPreset(buffers=PAPER_BUFFERS, seeds=(0, 1, 2), orders=(0, 1), train=TrainConfig(), model="paper",
                         unseen=48),
}


def bench_preset(name: str) -> BenchPreset:
    if name not in BENCH_PRESETS:
        raise InputError(f"unknown bench preset {name!r}; presets: {', '.join(BENCH_PRESETS)}")
    return BENCH_PRESETS[name]


def bench_cells(methods, buffers, seeds, orders) -> list[Cell]:
    """Every cell of the grid; a method without a buffer runs once per seed and order."""
    from nicag.cl.template import strategy_class

    cells = []
    for order in orders:
        for seed in seeds:
            for method in methods:
                sizes = buffers if strategy_class(method).uses_memory else (0,)
                cells.extend(Cell(method, int(b), int(seed), int(order)) for b in sizes)
    return cells


def _check_list(values, what: str, minimum: int) -> tuple:
    values = tuple(values)
    if not values:
        raise InputError(f"give at least one {what}")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            raise InputError(f"{what} must be integers >= {minimum}, got {v!r}")
    if len(set(values)) != len(values):
        raise InputError(f"{what} repeat: {', '.join(map(str, values))}")
    return values


@holds_folder("out_dir", "say")
def run_bench(data_dir, out_dir, preset: str = "quick", methods=None, buffers=None, seeds=None, orders=None,
              epochs: int | None = None, batch_size: int | None = None, min_steps: int | None = None,
              params: dict | None = None, simulate: bool = False, workers: int | None = None,
              execution=None, progress: bool = True, restart: bool = False, say: Callable[[str], None] | None = None) -> dict:
    """Run (or finish) a bench into `out_dir`; returns {"cells": [results], "files": [paths]}.

    data_dir: a dataset folder, a standard dataset's name, or None for the default standard
    dataset (nicag.data.standard, household-300-v1).
    params: {method: {parameter: value}} overrides of the strategies' defaults (part of the
    job: a folder holds one setting). workers: cells run in that many processes (or Ray
    tasks) at once (None: every core, or every CPU of the Ray cluster); execution: where
    (nicag.execution: "local" by default, or "ray"). Every cell computes the same numbers
    wherever it runs. The bench holds `out_dir` while it runs (nicag.folder_lock): a second
    job on it is refused (FolderInUseError) naming this one.
    """
    from nicag import plugins
    from nicag.data.standard import resolve_data
    from nicag.data.storage import open_dataset
    from nicag.jobs import Job, claim_folder, input_record

    say = say or (lambda message: None)
    data_dir = resolve_data(data_dir)
    base = bench_preset(preset)
    methods = tuple(methods or base.methods)
    for m in methods:
        plugins.load(plugins.STRATEGIES, m)  # unknown names fail here, before any folder is made
    buffers = _check_list(buffers or base.buffers, "buffer sizes", 2)
    seeds = _check_list(seeds if seeds is not None else base.seeds, "seeds", 0)
    orders = _check_list(orders if orders is not None else base.orders, "orders", 0)
    params = dict(params or {})
    unknown = sorted(set(params) - set(methods))
    if unknown:
        raise InputError(f"parameters given for methods not in the bench: {', '.join(unknown)}")
    from nicag.cl.template import coerce_params, strategy_class

    for method, given in params.items():
        coerce_params(strategy_class(method).Params, given)  # a misspelt parameter fails before any folder is made
    config = base.train
    if epochs is not None and min_steps is None:  # epochs given: that many, not the preset's floor
        min_steps = 0
    given = {"epochs": epochs, "batch_size": batch_size, "min_steps": min_steps}
    # TrainConfig refuses a bad value naming it, before any folder is made
    config = dataclasses.replace(config, **{k: v for k, v in given.items() if v is not None})
    from nicag.execution import available_config

    execution = available_config(execution)
    if workers is None and execution.backend == "local":
        import os

        workers = max(1, os.cpu_count() or 1)
    elif workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    dataset = open_dataset(data_dir)
    if len(dataset) < 2:
        raise InputError(f"{data_dir}: a continual bench needs a stream of at least 2 experiences, "
                         f"the dataset has {len(dataset)}")
    # min_steps 0 is left out: a folder benched before the floor existed is the same job
    train_record = {k: v for k, v in dataclasses.asdict(config).items()
                    if k not in ("augmentation", "seed") and not (k == "min_steps" and v == 0)}
    job = Job("nicag bench", inputs={"data": input_record(data_dir, dataset.digest())},
              options={"preset": preset, "train": train_record, "model": base.model, "points": base.points,
                       "params": params})
    out = Path(out_dir)
    claim = claim_folder(out, job, restart=restart)
    cells = bench_cells(methods, buffers, seeds, orders)
    with claim.writing():
        results = _run_cells(dataset, Path(data_dir), out, cells, config, (base.model, base.points), params, workers,
                             execution, progress, say)
        if simulate:
            from nicag.cl.simulate import simulate_cells

            results = simulate_cells(dataset, out, results, base.unseen, base.grasps_per_object, progress,
                                     data_dir=Path(data_dir), workers=workers, execution=execution)
        from nicag.cl.report import load_results, write_report

        # the tables cover every cell of the folder (one job), also those an earlier run
        # of other methods, buffers, seeds or orders added
        files = write_report(load_results(out / "cells"), out)
        from nicag.io import write_text_atomic

        write_text_atomic(out / "bench.json", json.dumps({"cells": [c.key for c in cells], "preset": preset,
                                                          "simulate": simulate}, indent=1))
    return {"cells": results, "files": [str(f) for f in files]}


def _run_cells(dataset, data_dir: Path, out: Path, cells, config, model_preset, params, workers, execution, progress,
               say):
    from tqdm.auto import tqdm

    n = len(dataset)
    todo = [c for c in cells if not (out / "cells" / c.key / "result.json").exists()]
    if len(todo) < len(cells):
        say(f"{out}: {len(cells) - len(todo)} of {len(cells)} cells finished before, skipped")
    bar = tqdm(total=len(todo) * n, desc="bench", unit="experience", disable=not progress, dynamic_ncols=True)
    try:
        if execution.backend == "local" and (workers <= 1 or len(todo) <= 1):
            for cell in todo:
                bar.set_postfix_str(cell.key)
                run_cell(dataset, cell, out / "cells" / cell.key, config, model_preset, params.get(cell.method),
                         progress=lambda i, total: bar.update(1), say=say)
        else:
            _run_parallel(data_dir, out, todo, config, model_preset, params, workers, execution, bar)
    finally:
        bar.close()
    return [json.loads((out / "cells" / c.key / "result.json").read_text()) for c in cells]


def _cell_task(data_dir: str, out: str, cell: Cell, config, model_preset, params, queue=None) -> str:
    from nicag.data.storage import open_dataset

    report = None if queue is None else (lambda i, total: queue.put(1))
    run_cell(open_dataset(data_dir), cell, Path(out) / "cells" / cell.key, config, model_preset, params, progress=report)
    return cell.key


def _run_parallel(data_dir, out, todo, config, model_preset, params, workers, execution, bar):
    """One task per cell on the backend; the bar moves with every experience any cell ends."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from nicag.execution import make_backend

    workers = None if workers is None else min(workers, len(todo))
    with make_backend(execution, workers) as backend, backend.channel(bar.update) as progress:
        # absolute paths: a Ray worker does not start in this process's directory
        data, folder = str(Path(data_dir).resolve()), str(Path(out).resolve())
        pending = {backend.submit(_cell_task, data, folder, c, config, model_preset, params.get(c.method), progress.sender)
                   for c in todo}
        while pending:
            done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            progress.pump()
            for future in done:
                bar.set_postfix_str(f"{future.result()} done")
