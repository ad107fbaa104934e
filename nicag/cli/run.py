"""`nicag run`: the closed loop (synthesize, learn, judge, send bad objects back) and its report."""

from __future__ import annotations

import sys


def _threshold(text: str) -> float:
    import argparse

    try:
        value = float(text.rstrip("%")) / (100.0 if text.endswith("%") else 1.0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a success rate like 0.3 or 30%, got {text!r}") from None
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be between 0 and 1 (or 0% and 100%), got {text!r}")
    return value


def add_parser(sub) -> None:
    from nicag.cli.options import add_execution_options, add_mesh_scale_options, count
    from nicag.run.loop import DEFAULT_HAND, DEFAULT_STRATEGY
    from nicag.run.presets import RUN_PRESETS

    p = sub.add_parser("run", help="the closed loop: synthesize, learn continually, judge, re-queue; with a report",
                       description="Objects arrive one after another: grasps are synthesized for each, the strategy "
                                   "learns it without forgetting the others, the model's grasps are judged in "
                                   "simulation on every object seen so far and on unseen ones, and objects below "
                                   "the threshold go back for fresh data. Writes checkpoints, metrics.jsonl, "
                                   "report.md and report.html into --out.")
    p.add_argument("--hand", default=DEFAULT_HAND, help=f"a registered hand (default {DEFAULT_HAND})")
    p.add_argument("--strategy", default=DEFAULT_STRATEGY,
                   help=f"a registered continual-learning strategy (default {DEFAULT_STRATEGY}; see `nicag plugins`)")
    p.add_argument("--objects", nargs="+", metavar="OBJ",
                   help="the stream: an object set (its first N objects, N from the preset), a folder of meshes, "
                        "mesh files or object names like household/mug_00 (default: household objects)")
    add_mesh_scale_options(p)
    p.add_argument("--unseen", nargs="+", metavar="OBJ",
                   help="objects judged but never trained on, named as --objects, or 'none' "
                        "(default: adversarial objects)")
    p.add_argument("--data", metavar="DIR", help="read the stream's first data from this dataset (`nicag data make`)"
                                                 " instead of synthesizing it; re-queued objects get fresh grasps")
    p.add_argument("--preset", choices=tuple(RUN_PRESETS), default="quick",
                   help="sizes: quick (the default, minutes on a 2-core CPU), tiny (a trial), paper (a GPU or cluster)")
    p.add_argument("--out", default="runs/default", metavar="DIR", help="the run folder (default runs/default)")
    p.add_argument("--seed", type=int, default=0, help="seed of synthesis, training and judging (default 0)")
    p.add_argument("--threshold", type=_threshold, metavar="RATE",
                   help="objects whose success rate is below it are re-queued (default: the preset's, quick 0.5, tiny 0.5, "
                        "paper 0.3)")
    p.add_argument("--max-requeues", type=int, metavar="N", help="re-queues per object at most (default: the preset's, 1)")
    p.add_argument("--workers", type=count, metavar="N",
                   help="processes (or Ray tasks at once) for synthesis and judging (default: every core, or every "
                        "CPU of the Ray cluster)")
    add_execution_options(p, "synthesis and judging")
    p.add_argument("--resume", action="store_true", help="continue the run in --out where it stopped")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=run_command)


def _objects(values):
    if values is None:
        return None
    return values[0] if len(values) == 1 else values


def run_command(args) -> int:
    from nicag.cli.options import execution_from, mesh_scale_params
    from nicag.run.loop import run

    unseen = _objects(args.unseen)
    say = (lambda message: None) if args.quiet else (lambda message: print(message, file=sys.stderr))
    result = run(args.out, hand=args.hand, strategy=args.strategy, objects=_objects(args.objects), unseen=unseen,
                 data=args.data, preset=args.preset, seed=args.seed, threshold=args.threshold,
                 max_requeues=args.max_requeues, workers=args.workers, resume=args.resume, execution=execution_from(args),
                 progress=not args.quiet, say=say, mesh_params=mesh_scale_params(args) or None)
    m = result["metrics"]
    print(f"{args.out}: {len(result['experiences'])} experiences ({len(result['requeues'])} re-queued), "
          f"mAL {m['mean_average_loss']:.3g}, forgetting {m['average_forgetting']:.3g}")
    for row in result["tables45"]:
        if not row["count"]:
            continue
        print(f"  {row['objects']:<7} model grasps: success {row['success_rate']:.0%} (paper reading "
              f"{row['paper_success_rate']:.0%}, random wrists {row['random_success_rate']:.0%}), "
              f"depth {row['penetration_depth_cm']:.2f} cm over {row['count']} objects")
        if row.get("refined_success_rate") is not None:
            print(f"  {'':<7} refined:      success {row['refined_success_rate']:.0%} (paper reading "
                  f"{row['refined_paper_success_rate']:.0%}, random wrists refined "
                  f"{row['refined_random_success_rate']:.0%}), depth {row['refined_penetration_depth_cm']:.2f} cm")
    if result.get("refine_budgets"):
        print(f"  refinement {result['refine_steps']} steps, chosen on the seen objects ("
              + ", ".join(f"{steps} steps: seen {b['model_seen']:.0%}, unseen {b.get('model_unseen', float('nan')):.0%}"
                          for steps, b in sorted(result["refine_budgets"].items(), key=lambda kv: int(kv[0])))
              + ")")
    print(f"report: {args.out}/report.html and report.md")
    return 0
