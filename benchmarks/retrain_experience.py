"""One experience of a finished `nicag run` retrained from the run's own checkpoint, with
the training terms on the batch only and on every grasp the step trains on, side by side
in one run, each judged as the run judges.

    python benchmarks/retrain_experience.py --run RUN --experience K [--params JSON]
                                            [--arms batch trained]

Experience K (0-based; K >= 1) is trained again from the checkpoint the run saved after
experience K - 1, with the run's hand (a registered one), strategy, preset, seed and data
(its summary.json and checkpoints). Arm "batch" scores the
training terms (nicag.model.physics) on each minibatch's own grasps only, as nicag did
before 2026-12-25; arm "trained" (the toolkit's rule) on the batch and every grasp the
strategy retrieved for the step (`Strategy.physics_samples`). --params: the strategy's
Params fields to change, as JSON (e.g. '{"replay_augmentation": "vertical"}'). For each
arm: the kept epoch, the test loss of every object learned so far, and the model's own
and refined grasps on them and on the run's unseen objects under the headline test (the
run's grasps per object, refinement budgets and candidates).
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import time
from pathlib import Path

import torch


def retrain(run: Path, k: int, arm: str, params: dict) -> dict:
    from nicag.cl.cell import mean_loss
    from nicag.cl.template import make_strategy
    from nicag.model import GraspCVAE, make_model_config
    from nicag.run.loop import CHECKPOINT_FORMAT, ClosedLoop, _judge, prepare
    from nicag.sealed import load_sealed

    summary = json.loads((run / "summary.json").read_text())
    setup = prepare(hand=summary["hand"], strategy=summary["strategy"], preset=summary["preset"],
                    seed=int(summary["seed"]))
    p = setup.preset
    torch.manual_seed(setup.seed)
    model = GraspCVAE(setup.hand, make_model_config(p.model, num_points=p.points))
    config = dataclasses.replace(p.train, seed=setup.seed)
    strategy = make_strategy(setup.strategy, model, config, memory_size=p.buffer, seed=setup.seed, params=params or None)
    checkpoints = sorted((run / "checkpoints").glob("experience_*.pt"))
    if k < 1 or k >= len(checkpoints):
        raise SystemExit(f"--experience must be 1 to {len(checkpoints) - 1} for this run")
    saved = load_sealed(checkpoints[k - 1], CHECKPOINT_FORMAT, "checkpoint")
    model.load_state_dict(saved["model"])
    strategy.load_state_dict(saved["strategy"])
    last = load_sealed(checkpoints[-1], CHECKPOINT_FORMAT, "checkpoint")["run"]
    loop = ClosedLoop(setup, run, progress=False)
    state = saved["run"]
    state["experiences"] = last["experiences"][:k + 1]
    loop.state = state
    stream = loop.stream()
    for i in range(k):  # a buffer saved before buffers kept fields: give it its objects' fields
        experience = stream._experience(i)
        if experience.mesh_vertices is not None and experience.name in strategy.memory.names:
            strategy.memory.fields.setdefault(experience.name, experience.field())
    if arm == "batch":
        strategy.physics_samples = lambda batch: batch
    start = time.perf_counter()
    strategy.train_stream(stream, start=k)
    seconds = time.perf_counter() - start
    kept = min(strategy.history, key=lambda r: r["monitored"])
    losses = [float(mean_loss(model, strategy.kinematics, s, config.weights)) for s in stream.test_sets(upto=k)]
    buffer = io.BytesIO()
    torch.save(model.state_dict(), buffer)
    blob = (model.config.to_dict(), buffer.getvalue())
    objects = loop.objects_by_name()
    names = [e["object"] for e in state["experiences"]] + [o.name for o in setup.unseen]
    judged = {n: _judge(setup.hand.spec, blob, objects[n], p.judge_grasps, setup.seed, p.refine_choices(),
                        p.refine_candidates) for n in names}
    return {"seconds": seconds, "kept_epoch": kept["epoch"], "epochs": len(strategy.history), "test_losses": losses,
            "judged": judged}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, type=Path, help="a finished `nicag run` folder")
    parser.add_argument("--experience", required=True, type=int, help="the experience to retrain (1 or more)")
    parser.add_argument("--params", default="{}", help="strategy Params to change, as JSON")
    parser.add_argument("--arms", nargs="+", choices=("batch", "trained"), default=["batch", "trained"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = {arm: retrain(args.run, args.experience, arm, json.loads(args.params)) for arm in args.arms}
    first = next(iter(rows.values()))["judged"]
    names = list(first)
    budgets = " / ".join(f"refined {steps}" for steps in first[names[0]].get("refined_by_steps", {}))
    print("| terms scored on | kept epoch | train s | test losses | "
          + " | ".join(f"{n.split('/')[-1]} own / {budgets}" for n in names) + " |")
    print("|" + "---|" * (4 + len(names)))
    for arm, row in rows.items():
        cells = []
        for n in names:
            q = row["judged"][n]
            refined = " / ".join(f"{100 * v['success_rate']:.0f}%" for v in q.get("refined_by_steps", {}).values())
            cells.append(f"{100 * q['success_rate']:.0f}% / {refined}")
        print(f"| {arm} | {row['kept_epoch']} of {row['epochs']} | {row['seconds']:.0f} | "
              + ", ".join(f"{x:.2f}" for x in row["test_losses"]) + " | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
