"""How much data the grasp model needs: the IID-Offline model's own grasps against grasps
per object and objects per stream, every cell trained and judged the same way in one run.

    python benchmarks/data_size.py --data DIR [--data DIR ...] --out OUT
                                   [--cells 4x100 4x300 4x1000 12x100 ...] [-n 20] [--unseen 8]
                                   [--steps S | --epochs E] [--seed 0]

A cell KxN takes the first K experiences (stream order) of the first --data dataset that
has K experiences of at least N grasps each, keeps the first N grasps of each (synthesis
is deterministic and finds its grasps in order, so these are the grasps a synthesis asked
for N would have kept) and splits them 6:2:2 from the object's seed as `nicag data make`
does. It trains the IID-Offline model on the cell as `benchmarks/physics_terms.py` does
(`nicag train`'s quick preset, the default training terms) and judges, under the headline
success test with the paper's reading beside it:

- own: `generate_grasps` as `nicag generate` draws them (50 codes a grasp);
- every draw: one code a grasp, nothing selected;

on the cell's seen objects (-n grasps each) and on --unseen adversarial objects. The quick
preset runs epochs, so a cell of more grasps also trains more steps (what a user who makes
more data gets); `--steps S` gives every cell about S minibatch steps instead (the epochs
that reach S), so that only the data differs (the patiences stay the preset's, in epochs).
Results go to OUT/<cell>/result.json; a cell already judged is read back, not run again,
so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))

CELL = re.compile(r"^(\d+)x(\d+)$")


def parse_cell(text: str) -> tuple[int, int]:
    match = CELL.match(text)
    if not match or min(int(match[1]), int(match[2])) < 1:
        raise argparse.ArgumentTypeError(f"a cell is OBJECTSxGRASPS, e.g. 4x300; got {text!r}")
    return int(match[1]), int(match[2])


def source_for(datasets, objects: int, grasps: int):
    """The first dataset with `objects` experiences of at least `grasps` grasps each."""
    for dataset in datasets:
        counts = [dataset.entry(name)["grasps"] for name in dataset.order[:objects]]
        if len(counts) == objects and min(counts) >= grasps:
            return dataset
    raise SystemExit(f"no --data dataset has {objects} experiences of at least {grasps} grasps each")


def write_subset(dataset, objects: int, grasps: int, folder: Path):
    """The cell's dataset in `folder`: the first `objects` experiences, the first `grasps`
    grasps of each, split again 6:2:2 from the object's seed; returns it opened."""
    from nicag.data.experience import SPLITS, split_labels
    from nicag.data.storage import open_dataset, read_manifest, write_experience, write_manifest

    manifest = read_manifest(dataset.path)
    entries, order = [], list(dataset.order[:objects])
    (folder / "objects").mkdir(parents=True, exist_ok=True)
    for name in order:
        experience = dataset.experience(name)
        kept = dataclasses.replace(
            experience, grasps=experience.grasps[:grasps], split=split_labels(grasps, experience.seed),
            metrics={key: value[:grasps] for key, value in experience.metrics.items()})
        entry = dict(dataset.entry(name))
        digest, size = write_experience(folder / entry["file"], kept)
        counts = {split: int((kept.split == k).sum()) for k, split in enumerate(SPLITS)}
        entry.update(sha256=digest, bytes=size, grasps=grasps, splits=counts,
                     subset_of={"dataset": str(dataset.path), "grasps": dataset.entry(name)["grasps"]})
        entries.append(entry)
    manifest.update(experiences=entries, order=order, skipped=[], complete=True)
    write_manifest(folder, manifest)
    return open_dataset(folder)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", nargs="+", required=True, metavar="DIR|NAME",
                        help="datasets to take cells from, in order of preference")
    parser.add_argument("--out", required=True)
    parser.add_argument("--cells", nargs="+", type=parse_cell, default=[(4, 100), (4, 300), (4, 1000), (12, 100)],
                        metavar="KxN", help="objects x grasps per object")
    parser.add_argument("-n", type=int, default=20, help="own grasps judged per seen object")
    parser.add_argument("--unseen", type=int, default=8, help="adversarial objects judged")
    parser.add_argument("--unseen-n", type=int, default=10, help="own grasps judged per unseen object")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--epochs", type=int, help="override the quick preset's epochs")
    budget.add_argument("--steps", type=int, help="about this many minibatch steps in every cell")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from physics_terms import judge, train  # benchmarks/physics_terms.py, beside this script

    from nicag.data.standard import resolve_data
    from nicag.data.storage import open_dataset
    from nicag.io import write_text_atomic
    from nicag.objects import load_object_set
    from nicag.sim import with_rules
    from nicag.train import TRAIN_PRESETS, best_record

    datasets = [open_dataset(resolve_data(d)) for d in args.data]
    unseen = list(load_object_set("adversarial", n=args.unseen, seed=args.seed + 1))
    out = Path(args.out)
    rows = []
    for objects, grasps in args.cells:
        cell = f"{objects}x{grasps}"
        result_path = out / cell / "result.json"
        if result_path.exists():
            rows.append(json.loads(result_path.read_text()))
            continue
        started = time.perf_counter()
        source = source_for(datasets, objects, grasps)
        subset = write_subset(source, objects, grasps, out / cell / "data")
        train_grasps = sum(subset.entry(name)["splits"]["train"] for name in subset.order)
        steps_per_epoch = math.ceil(train_grasps / TRAIN_PRESETS["quick"].batch_size)
        epochs = math.ceil(args.steps / steps_per_epoch) if args.steps else args.epochs
        model, history = train(subset, out / cell, "default", epochs, args.seed)
        best = best_record(history)
        hand = subset.hand()
        sim_config = with_rules(subset.sim_config(), "headline")
        seen = [subset.experience(name).object() for name in subset.order]
        line = {"cell": cell, "objects": objects, "grasps": grasps, "source": str(source.path),
                "train_grasps": train_grasps, "steps_asked": args.steps, "steps_per_epoch": steps_per_epoch,
                "epochs": len(history), "best_epoch": best["epoch"], "val_total": best["val_total"],
                "val_baseline": best["val_baseline"], "at_mean_grasp": best["at_mean_grasp"],
                "seen_objects": list(subset.order),
                "seen": judge(model, hand, seen, args.n, args.seed, sim_config, ("own", "every draw")),
                "unseen": judge(model, hand, unseen, args.unseen_n, args.seed, sim_config, ("own", "every draw"))}
        line["seconds"] = time.perf_counter() - started
        write_text_atomic(result_path, json.dumps(line, indent=1))  # a half-written result would be read back
        rows.append(line)
        print(f"== {cell} done in {line['seconds']:.0f} s", flush=True)

    print("\n| objects x grasps | train grasps | epochs (best), steps | val L (mean grasp) | own seen | own unseen "
          "| every draw seen | every draw unseen | start depth own seen / unseen (cm) | s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    batch = TRAIN_PRESETS["quick"].batch_size  # results of an older version lack steps_per_epoch
    for r in rows:
        def rate(split, row):
            s = r[split][row]
            return f"{100 * s['success_rate']:.1f}% ({100 * s['paper_success_rate']:.1f}%)"

        print(f"| {r['cell']} | {r['train_grasps']} | {r['epochs']} ({r['best_epoch']}), {r['epochs'] * r.get('steps_per_epoch', math.ceil(r['train_grasps'] / batch))} "
              f"| {r['val_total']:.2f} ({r['val_baseline']:.2f}) | {rate('seen', 'own')} | {rate('unseen', 'own')} "
              f"| {rate('seen', 'every draw')} | {rate('unseen', 'every draw')} "
              f"| {r['seen']['own']['penetration_depth_cm']:.2f} / {r['unseen']['own']['penetration_depth_cm']:.2f} "
              f"| {r['seconds']:.0f} |")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
