"""Does one experience trained alone leave the mean grasp? The bench's quick training on
the first object of a dataset's stream, with changes named on the command line, each
printed beside the mean-grasp baseline.

    python benchmarks/first_experience.py --data DATA [--order K] VARIANT [VARIANT ...]

A variant is a '+'-joined list of changes to the quick bench preset's TrainConfig:
`base` (none), `s<N>` (seed N), `b<N>` (batch size N), `e<N>` (N epochs), `m<N>` (at least N optimizer steps), `w<N>` (KL
warm-up over N epochs), `w0` (no warm-up), `kl<X>` (KL weight X throughout),
`noplateau` (no learning-rate cut), `lv<X>` (the posterior's log-variance starts at -X:
the encoder's last bias), `es<N>` (early stop after N epochs without a better validation), `phys0` (no training terms), `wait` (the warm-up's
clock counts only epochs that left the mean grasp). Each variant prints
every tenth epoch's train_loss (the batch's own reconstruction loss) and val_total (the paper's L with the wrist terms), the baseline, the
rate and whether the epoch is at the mean grasp, then the first epoch that left it.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import torch


def config_for(variant: str):
    from nicag.cl.bench import bench_preset
    from nicag.model.physics import OFF

    config = dataclasses.replace(bench_preset("quick").train, seed=0)
    for change in variant.split("+"):
        number = change.lstrip("abcdefghijklmnopqrstuvwxyz")
        if change == "base":
            continue
        if change == "wait":
            config = dataclasses.replace(config, kl_warmup_waits=True)
        elif change == "noplateau":
            config = dataclasses.replace(config, plateau_patience=10**6)
        elif change == "phys0":
            config = dataclasses.replace(config, physics=OFF)
        elif change.startswith("kl"):
            config = dataclasses.replace(config, weights=dataclasses.replace(config.weights, kl=float(change[2:])))
        elif change.startswith("lv"):
            continue  # set on the model (main)
        elif change.startswith("es") and change[2:].isdigit():
            config = dataclasses.replace(config, early_stop_patience=int(change[2:]))
        elif change[0] in "sbewm" and number.isdigit():
            field = {"s": "seed", "b": "batch_size", "e": "epochs", "w": "kl_warmup_epochs", "m": "min_steps"}[change[0]]
            config = dataclasses.replace(config, **{field: int(number)})
        else:
            raise SystemExit(f"unknown change {change!r} in variant {variant!r} (see --help)")
    return config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--order", type=int, default=0,
                        help="the bench's object order: 0 the dataset's, k > 0 that order shuffled with seed k")
    parser.add_argument("variants", nargs="+")
    args = parser.parse_args()
    if args.order < 0:
        parser.error(f"--order must be 0 or more, got {args.order}")

    from nicag.cl.bench import bench_preset
    from nicag.data.storage import open_dataset
    from nicag.model import GraspCVAE, make_model_config
    from nicag.train import train_model

    dataset = open_dataset(args.data)
    points = bench_preset("quick").points
    stream = dataset.stream(seed=args.order or None, points=points)
    with stream.phase(0) as phase:
        train, val = phase.train(), phase.val()
    print(f"{phase.name}: {len(train)} training and {len(val)} validation grasps")
    for variant in args.variants:
        config = config_for(variant)
        torch.manual_seed(config.seed)
        model = GraspCVAE(dataset.hand(), make_model_config("quick", num_points=points))
        for change in variant.split("+"):
            if change.startswith("lv"):  # the posterior's log-variance starts at -X, not about 0
                head = model.grasp_encoder[-1]
                with torch.no_grad():
                    head.bias[model.config.latent:] = -float(change[2:])
        start = time.perf_counter()
        history = train_model(model, train, val, config, progress=False)
        for record in history[::10] + [history[-1]]:
            print(f"  {variant}: epoch {record['epoch']:4d}  train_loss {record['train_loss']:7.1f}  "
                  f"val_total {record['val_total']:7.1f}  "
                  f"baseline {record['val_baseline']:6.1f}  lr {record['lr']:.0e}  at mean grasp {record['at_mean_grasp']}")
        left = next((r["epoch"] for r in history if not r["at_mean_grasp"]), None)
        print(f"{variant}: left the mean grasp at epoch {left or 'never'}, best val_total "
              f"{min(r['val_total'] for r in history):.1f}, {time.perf_counter() - start:.0f} s", flush=True)


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
