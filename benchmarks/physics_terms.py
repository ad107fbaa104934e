"""The grasp model's training terms (nicag.model.physics): a sweep and an ablation on one
dataset, every model judged the same way, side by side in one run.

    python benchmarks/physics_terms.py --data DATA --out DIR [--configs off default no_contact ...]
                                       [-n 10] [--unseen 8] [--epochs E] [--seed 0]
                                       [--rows own refined ...] [--splits seen unseen scans]
                                       [--scans DIR] [--oversample K] [--temperature T]
                                       [--candidates K] [--refine-steps N]

Each configuration trains the IID-Offline model (`nicag train`'s quick preset: the union
of the dataset's train splits, validation on the union of its val splits) with the
training terms weighted as named below, into DIR/<config>/model.pt (a model already there
is judged, not trained again), then draws n grasps per object on the dataset's seen
objects and on unseen adversarial ones and judges them under the headline success test,
the paper's reading beside it:

- own: `generate_grasps` as `nicag generate` draws them (50 codes per grasp, the draws of
  lowest grasp energy kept);
- every draw: one code per grasp, nothing selected;
- refined: n grasps refined from `--candidates` times as many own grasps, the n of lowest
  grasp energy after `nicag.refine.refine_grasps` kept (`refine_drawn`; 1: the own grasps
  themselves refined);
- random wrist refined: random wrist poses around the object after the same refinement
  and choice (the floor that shows what the model adds).

With `--scans DIR` the mesh files in DIR are judged as a third split, "scans": grasps
generated from each file in its own frame (as `nicag generate` writes them), moved into the
centred frame to simulate. `--rows` and `--splits` judge only some rows and splits.
`--oversample K` and `--temperature T` draw the own grasps (and every draw) with K codes
per grasp and the prior's scale T (generate's defaults: 5 and 1).

The validation columns: the reconstruction loss of the best epoch (val_total: the paper's L
plus nicag's wrist terms, nicag.losses), the mean-grasp baseline, and whether training left the mean grasp.
Figures go to DIR/<config>/result_<splits>.json (one file per set of splits judged).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))

CONFIGS = {
    "off": {"hand_in_object": 0.0, "object_in_hand": 0.0, "contact": 0.0, "self_penetration": 0.0,
            "joint_limits": 0.0, "prior_draws": 0},
    "default": {},
    "no_hand_in_object": {"hand_in_object": 0.0},
    "no_object_in_hand": {"object_in_hand": 0.0},
    "no_contact": {"contact": 0.0},
    "no_self_penetration": {"self_penetration": 0.0},
    "no_prior": {"prior_draws": 0},
    "pen_x3": {"hand_in_object": 9.0, "object_in_hand": 0.9},
    "pen_div3": {"hand_in_object": 1.0, "object_in_hand": 0.1},
    # the weights set from the terms' sizes, the defaults until the sweep of 2026-12-24
    "x10": {"hand_in_object": 30.0, "object_in_hand": 3.0, "contact": 6.0, "self_penetration": 30.0,
            "joint_limits": 3.0},
}


def train(dataset, folder: Path, name: str, epochs: int | None, seed: int):
    from nicag.model import GraspCVAE, load_checkpoint, make_model_config, save_checkpoint
    from nicag.model.physics import PhysicsWeights
    from nicag.train import TRAIN_PRESETS, train_model
    from nicag_plugins.offline import union_samples

    path = folder / name / "model.pt"
    if path.exists():
        model = load_checkpoint(path)
        return model, model.checkpoint_extra["history"]
    config = dataclasses.replace(TRAIN_PRESETS["quick"], seed=seed,
                                 physics=PhysicsWeights(**CONFIGS[name]))
    if epochs:
        config = dataclasses.replace(config, epochs=epochs)
    torch.manual_seed(seed)
    model = GraspCVAE(dataset.hand(), make_model_config("quick", num_points=dataset.points or 1024))
    started = time.perf_counter()
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.parent / "log.jsonl").unlink(missing_ok=True)
    history = train_model(model, union_samples(dataset, "train"), union_samples(dataset, "val"), config,
                          log_path=path.parent / "log.jsonl", progress=False)
    save_checkpoint(model, path, extra={"history": history, "seconds": time.perf_counter() - started})
    return model, history


ROWS = ("own", "every draw", "refined", "random wrist refined")


def judge(model, hand, objects, n, seed, sim_config, rows=ROWS, files=None, oversample=None, temperature=1.0,
          candidates=1, refine_steps=None):
    from nicag.evaluate import evaluate_grasps, random_wrist_grasps, summarize
    from nicag.grasp import Grasp
    from nicag.model.generate import generate_grasps
    from nicag.refine import REFINE_STEPS, refine_drawn

    from nicag.model.cvae import DEFAULT_OVERSAMPLE

    drawing = {"oversample": oversample or DEFAULT_OVERSAMPLE, "temperature": temperature}
    steps = refine_steps or REFINE_STEPS
    judged = {name: [] for name in rows}
    for k, obj in enumerate(objects):
        def draw(m, obj=obj, k=k):
            if files and obj.name in files:
                # a mesh file: generated from the file as a user would, in its own frame,
                # then moved into the centred frame the simulation works in
                placed = generate_grasps(model, files[obj.name], n=m, seed=seed + k, **drawing)
                return Grasp(placed.t - placed.t.new_tensor(obj.origin), placed.q, placed.theta)
            return generate_grasps(model, obj, n=m, seed=seed + k, **drawing)

        own = draw(n)
        if "own" in judged:
            judged["own"].append(evaluate_grasps(hand, obj, own, sim_config=sim_config))
        if "every draw" in judged:
            draws = generate_grasps(model, obj, n=n, seed=seed + k, oversample=1, temperature=temperature)
            judged["every draw"].append(evaluate_grasps(hand, obj, draws, sim_config=sim_config))
        if "refined" in judged:
            refined = refine_drawn(hand, obj, draw, n, candidates=candidates, seed=seed + k, steps=steps)
            judged["refined"].append(evaluate_grasps(hand, obj, refined, sim_config=sim_config))
        if "random wrist refined" in judged:
            wrists = refine_drawn(hand, obj, lambda m, obj=obj, k=k: random_wrist_grasps(hand, obj, m, seed=seed + k),
                                  n, candidates=candidates, seed=seed + k, steps=steps)
            judged["random wrist refined"].append(evaluate_grasps(hand, obj, wrists, sim_config=sim_config))
    return {name: summarize(q) for name, q in judged.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None, metavar="DIR|NAME",
                        help="a dataset folder or a standard dataset's name (default: household-300-v1, shipped)")
    parser.add_argument("--out", required=True)
    parser.add_argument("--configs", nargs="+", default=["off", "default"], choices=list(CONFIGS))
    parser.add_argument("-n", type=int, default=10, help="grasps per object")
    parser.add_argument("--unseen", type=int, default=8, help="adversarial objects to test on")
    parser.add_argument("--epochs", type=int, help="override the quick preset's epochs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-judge", action="store_true", help="train only")
    parser.add_argument("--scans", metavar="DIR",
                        help="also judge the mesh files in DIR (real scans, each in its own frame) as a split")
    parser.add_argument("--splits", nargs="+", default=["seen", "unseen", "scans"],
                        help="which splits to judge (scans only with --scans)")
    parser.add_argument("--rows", nargs="+", default=list(ROWS), choices=ROWS,
                        help="which grasps to judge (an ablation may judge the own grasps only)")
    parser.add_argument("--oversample", type=int, help="codes drawn per own grasp (default: generate's)")
    parser.add_argument("--temperature", type=float, default=1.0, help="the prior's scale for the draws")
    parser.add_argument("--candidates", type=int, help="grasps refined for each refined grasp kept "
                        "(default nicag.refine.REFINE_CANDIDATES; 1: the own grasps themselves)")
    parser.add_argument("--refine-steps", type=int, help="annealing steps of each refinement "
                        "(default nicag.refine.REFINE_STEPS)")
    args = parser.parse_args()
    if args.candidates is not None and args.candidates < 1:
        parser.error(f"--candidates must be 1 or more, got {args.candidates}")
    if args.refine_steps is not None and args.refine_steps < 1:
        parser.error(f"--refine-steps must be 1 or more, got {args.refine_steps}")

    from nicag.data.standard import resolve_data
    from nicag.data.storage import open_dataset
    from nicag.objects import load_object_set
    from nicag.sim import with_rules
    from nicag.train import best_record

    dataset = open_dataset(resolve_data(args.data))
    sim_config = with_rules(dataset.sim_config(), "headline")
    hand = dataset.hand()
    seen = [dataset.experience(name).object() for name in dataset.order]
    unseen = list(load_object_set("adversarial", n=args.unseen, seed=args.seed + 1))
    splits, files = {"seen": seen, "unseen": unseen}, {}
    if args.scans:
        from nicag.objects import load_object
        from nicag.objects.folder import MESH_SUFFIXES

        # the mesh files only: a scan's material (.mtl) and texture files lie beside them
        paths = sorted(str(f) for f in Path(args.scans).iterdir() if f.suffix.lower() in MESH_SUFFIXES)
        splits["scans"] = [load_object(f) for f in paths]
        files = {obj.name: f for obj, f in zip(splits["scans"], paths)}
    from nicag.refine import REFINE_CANDIDATES, REFINE_STEPS

    candidates = args.candidates or REFINE_CANDIDATES
    out = Path(args.out)
    for name in args.configs:
        start = time.perf_counter()
        model, history = train(dataset, out, name, args.epochs, args.seed)
        best = best_record(history)
        line = {"config": name, "weights": CONFIGS[name], "epochs": len(history),
                "best_epoch": best["epoch"], "val_total": best["val_total"], "val_kl": best["val_kl"],
                "val_baseline": best["val_baseline"], "at_mean_grasp": best["at_mean_grasp"],
                **{k: v for k, v in best.items() if k.startswith("val_") and k not in ("val_total", "val_kl")}}
        if not args.no_judge:
            for split in args.splits:
                if split in splits:
                    line[split] = judge(model, hand, splits[split], args.n, args.seed, sim_config, args.rows, files,
                                        args.oversample, args.temperature, candidates, args.refine_steps)
        line["seconds"] = time.perf_counter() - start
        judged = "_".join(sorted(k for k in splits if k in line))
        from nicag.model.cvae import DEFAULT_OVERSAMPLE

        line["drawing"] = {"oversample": args.oversample or DEFAULT_OVERSAMPLE, "temperature": args.temperature,
                           "refine_candidates": candidates, "refine_steps": args.refine_steps or REFINE_STEPS}
        if args.oversample or args.temperature != 1.0:
            judged += f"_o{args.oversample or 'default'}_t{args.temperature:g}"
        if candidates != REFINE_CANDIDATES:
            judged += f"_c{candidates}"
        if (args.refine_steps or REFINE_STEPS) != REFINE_STEPS:
            judged += f"_s{args.refine_steps}"
        (out / name / f"result_{judged}.json").write_text(json.dumps(line, indent=1))
        print(f"== {name}: {len(history)} epochs, best {best['epoch']}, val L {best['val_total']:.1f} "
              f"(baseline {best['val_baseline']:.1f}, at mean grasp: {best['at_mean_grasp']})", flush=True)
        for split in splits:
            for row, s in line.get(split, {}).items():
                print(f"{split:<7}{row:<22} SR {100 * s['success_rate']:5.1f}  paper SR {100 * s['paper_success_rate']:5.1f}"
                      f"  dirs {s['directions_held']:.2f}  depth {s['penetration_depth_cm']:.2f} cm"
                      f"  volume {s['penetration_volume_cm3']:.2f} cm3  fails {s['reasons']}", flush=True)


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
