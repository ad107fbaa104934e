"""`nicag train` (IID-Offline on a dataset) and `nicag generate` (grasps for a mesh)."""

from __future__ import annotations

import sys


def add_parser(sub) -> None:
    from nicag.cli.options import add_mesh_scale_options, count

    train = sub.add_parser("train", help="train the grasp model IID-Offline on a dataset (resumable)")
    train.add_argument("--data", required=True, metavar="DIR|NAME",
                       help="a dataset folder made by `nicag data make`, or a standard dataset's name "
                            "(household-300-v1, `nicag data standard`)")
    train.add_argument("--out", required=True, metavar="RUN",
                       help="run folder: job.json, model.pt, log.jsonl, loss.png, summary.json; an existing run "
                            "continues only with the same --data, --preset, --epochs and --seed")
    train.add_argument("--preset", choices=("quick", "paper"), default="quick",
                       help="training settings: quick (minutes on a CPU) or paper (the paper's); default quick")
    train.add_argument("--epochs", type=count, metavar="N",
                       help="epochs to train at most (default: the preset's, quick 300, paper 150)")
    train.add_argument("--seed", type=int, default=0, help="seed of the model's weights and the batches (default 0)")
    train.add_argument("--restart", action="store_true",
                       help="delete the run in --out, if it is another (or this) training job, and start over")
    train.set_defaults(run=run_train)
    gen = sub.add_parser("generate", help="generate grasps for a mesh with a trained model")
    gen.add_argument("--checkpoint", required=True, help="a checkpoint file or a run folder holding model.pt")
    gen.add_argument("--object", required=True,
                     help="a mesh file (.obj, .stl, .ply, .off; grasps in its own frame) or an object name "
                          "like household/mug_03 (grasps in its centred frame)")
    add_mesh_scale_options(gen)
    gen.add_argument("-n", type=int, default=20, help="grasps to generate (default 20)")
    gen.add_argument("--seed", type=int, default=0, help="seed of the drawn codes (default 0)")
    gen.add_argument("--oversample", type=int, metavar="K",
                     help="draw K codes per grasp and keep those of lowest grasp energy (default 50; 1 keeps every draw)")
    gen.add_argument("--out", required=True, help="grasps file to write (.npz: t, q, theta, frame, origin, ...)")
    gen.add_argument("--render", metavar="PNG", help="also draw the grasps on the object")
    gen.set_defaults(run=run_generate)


def run_train(args) -> int:
    from pathlib import Path

    from nicag.data.standard import resolve_data
    from nicag_plugins.offline import train_offline

    args.data = resolve_data(args.data)
    finished = (Path(args.out) / "summary.json").is_file()
    summary = train_offline(args.data, args.out, preset=args.preset, epochs=args.epochs, seed=args.seed,
                            restart=args.restart, log=lambda message: print(message, file=sys.stderr))
    finished = finished and not args.restart
    print(f"IID-Offline on {summary['train_samples']} training samples, {summary['epochs_run']} epochs: "
          f"mean test loss {summary['test_loss']:.4f} (the paper's L; wrist terms "
          f"{summary.get('test_wrist_loss', float('nan')):.4f} beside it) over "
          f"{len(summary['test_loss_per_experience'])} experiences")
    if not finished:
        print(f"wrote {args.out}/model.pt, log.jsonl, loss.png, summary.json")
    if summary.get("warning"):
        print(f"warning: {summary['warning']}", file=sys.stderr)
    collapse = check_collapse(args.data, Path(args.out) / "model.pt")
    if collapse:
        print(f"warning: {collapse}", file=sys.stderr)
    return 0


def check_collapse(data_dir, checkpoint, n: int = 32) -> str:
    """The collapse warning of a trained model on its dataset's objects ("" when its
    grasps differ), with the last validation KL of its training history."""
    from nicag.data.storage import open_dataset
    from nicag.model.checkpoint import load_checkpoint
    from nicag.model.collapse import collapse_check

    model = load_checkpoint(checkpoint)
    dataset = open_dataset(data_dir, verify=False)
    clouds = {name: dataset.experience(name).points for name in dataset.order}
    history = (getattr(model, "checkpoint_extra", None) or {}).get("history") or []
    kl = next((r["val_kl"] for r in reversed(history) if "val_kl" in r), None)
    return collapse_check(model, clouds, n=n, kl=kl).warning()


def run_generate(args) -> int:
    from nicag.errors import InputError
    from nicag.grasp import Grasp
    from nicag.model.checkpoint import load_checkpoint
    from nicag.model.cvae import DEFAULT_OVERSAMPLE
    from nicag.model.generate import generate_grasps, save_grasps
    from nicag.cli.options import load_option_object
    from nicag.objects import grasp_frame_origin, is_mesh_file

    if args.n < 1:
        raise InputError(f"-n must be at least 1, got {args.n}")
    model = load_checkpoint(args.checkpoint)
    obj = load_option_object(args.object, args)
    oversample = DEFAULT_OVERSAMPLE if args.oversample is None else args.oversample
    centred = generate_grasps(model, obj, n=args.n, seed=args.seed, oversample=oversample)
    # written in the mesh's own frame (a file's, or a named object's canonical one), with
    # the offset recorded so that t - origin gives the centred frame the model works in
    origin = grasp_frame_origin(args.object, obj)
    grasps = Grasp(centred.t + centred.t.new_tensor(origin), centred.q, centred.theta)
    frame = "mesh file" if is_mesh_file(args.object) else "object"
    path = save_grasps(args.out, grasps, model.hand, object=str(args.object), frame=frame, origin=origin,
                       seed=args.seed, oversample=oversample)
    print(f"wrote {len(grasps)} grasps for {obj.name} to {path} (in the {frame}'s frame)")
    if args.render:
        from nicag.sim.render import render_grasps

        print(f"wrote {render_grasps(model.hand, obj, centred, args.render)}")
    return 0
