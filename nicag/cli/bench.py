"""`nicag bench`: the continual-learning comparison (methods x buffers x seeds x orders)."""

from __future__ import annotations

import argparse
import json
import sys


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated integers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("must name at least one integer")
    return values


def _names(text: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise argparse.ArgumentTypeError("must name at least one method")
    return values


def _setting(text: str) -> tuple[str, str, object]:
    """METHOD.PARAM=VALUE, the value read as JSON when it parses (numbers, true) else text."""
    key, sep, raw = text.partition("=")
    method, dot, param = key.partition(".")
    if not sep or not dot or not method or not param:
        raise argparse.ArgumentTypeError(f"must look like METHOD.PARAM=VALUE (ni-wl-rm-kd.loss_scale=si), got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return method, param, value


def add_parser(sub) -> None:
    from nicag.cl.bench import BENCH_PRESETS, METHODS
    from nicag.cli.options import add_execution_options, count

    p = sub.add_parser("bench", help="compare continual-learning strategies on a dataset (resumable)",
                       description="Train every method through the dataset's stream at each buffer size, seed and "
                                   "object order; write loss matrices, tables shaped like the paper's Tables 2-5 "
                                   "and curves like its Figures 4-7.")
    p.add_argument("--data", metavar="DIR|NAME",
                   help="a dataset folder made by `nicag data make`, or a standard dataset's name (default: "
                        "household-300-v1, shipped with nicag; see `nicag data standard`)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="bench folder: job.json, cells/<cell>/, tables, figures; a rerun skips finished cells")
    p.add_argument("--preset", choices=tuple(BENCH_PRESETS), default="quick",
                   help="grid and training settings: quick (this CPU: 16 cells; on the 100-grasp quick stream 10 of them took 44 minutes on 2 cores before the 600-step floor, which costs about 1.4x; on the standard stream a cell takes 12-14 minutes, two at a time) or paper; default quick")
    p.add_argument("--methods", type=_names, metavar="A,B",
                   help=f"strategies to run (registered names; default the preset's: {','.join(METHODS)})")
    p.add_argument("--buffers", type=_int_list, metavar="N,M", help="buffer sizes in grasps (default: the preset's)")
    p.add_argument("--seeds", type=_int_list, metavar="S,T", help="seeds (default: the preset's)")
    p.add_argument("--orders", type=_int_list, metavar="K,L",
                   help="object orders: 0 is the dataset's, k > 0 that order shuffled with seed k (default: the preset's)")
    p.add_argument("--epochs", type=count, metavar="N", help="epochs per experience at most (default: the preset's)")
    p.add_argument("--batch-size", type=count, metavar="B", help="minibatch size of every method (default: the preset's)")
    p.add_argument("--min-steps", type=int, metavar="N",
                   help="optimizer steps per experience at least: an experience of few batches runs more epochs "
                        "than --epochs to reach them (default: the preset's)")
    p.add_argument("--set", dest="settings", type=_setting, action="append", default=[], metavar="METHOD.PARAM=VALUE",
                   help="override a strategy parameter, e.g. ni-wl-rm-kd.loss_scale=si (repeatable; default: none, "
                        "every strategy at its Table 1 defaults)")
    p.add_argument("--simulate", action="store_true",
                   help="also judge each final model's grasps in simulation (seen and unseen objects)")
    p.add_argument("--workers", type=count, metavar="N",
                   help="cells run in N processes (or Ray tasks) at once, with the same numbers as in one (default: "
                        "every core, or every CPU of the Ray cluster)")
    add_execution_options(p, "the cells")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--restart", action="store_true", help="delete the bench in --out, if it is one, and start over")
    p.set_defaults(run=run_bench_command)


def run_bench_command(args) -> int:
    from nicag.cli.options import execution_from
    from nicag.cl.bench import run_bench

    params: dict = {}
    for method, param, value in args.settings:
        params.setdefault(method, {})[param] = value
    out = run_bench(args.data, args.out, preset=args.preset, methods=args.methods, buffers=args.buffers,
                    seeds=args.seeds, orders=args.orders, epochs=args.epochs, batch_size=args.batch_size,
                    min_steps=args.min_steps, params=params, simulate=args.simulate,
                    workers=args.workers, execution=execution_from(args), progress=not args.quiet, restart=args.restart,
                    say=lambda message: print(message, file=sys.stderr))
    from nicag.cl.report import table2

    print(f"{len(out['cells'])} cells in {args.out}")
    for row in table2(out["cells"]):
        forgetting = "n/a" if row["f_plain_mean"] is None else f"{row['f_plain_mean']:.3f}"
        print(f"  {row['name']:<12} buffer {row['buffer'] or '-':>5}  mAL {row['mal_plain_mean']:.3f}  "
              f"F {forgetting}  ({row['runs']} runs)")
    ended = [flag for cell in out["cells"] for flag in cell.get("at_mean_grasp", [])]
    if any(ended):
        print(f"  {sum(ended)} of {len(ended)} trainings ended at the mean grasp (at_mean_grasp in each cell's "
              f"result.json)")
    print("wrote " + ", ".join(sorted({p.rsplit('/', 1)[-1] for p in out["files"]})))
    return 0
