"""`nicag data make|info|validate|show|import|standard`."""

from __future__ import annotations

import sys


def add_parser(sub) -> None:
    parser = sub.add_parser("data", help="grasp datasets: synthesize, inspect, validate, import")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True

    from nicag.cli.options import add_execution_options, add_mesh_scale_options, count

    make = actions.add_parser("make", help="synthesize grasps object by object into a dataset folder (resumable)")
    make.add_argument("--hand", required=True, help="a registered hand name or a URDF path")
    make.add_argument("--objects", default="household",
                      help="an object set (household, adversarial, folder, ...; default household)")
    make.add_argument("--objects-path", metavar="DIR", help="folder of meshes (needed by --objects folder)")
    add_mesh_scale_options(make)
    make.add_argument("--out", required=True, metavar="DIR",
                      help="the dataset folder (made, or continued with the same settings)")
    make.add_argument("--preset", default="quick", choices=("quick", "paper"), help="sizes (default: quick)")
    make.add_argument("--synthesizer", metavar="NAME",
                      help="a registered grasp synthesizer (optimize, sample_and_close; default: optimize)")
    make.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", dest="changes",
                      help="change one field of the synthesizer's config from the preset's, a JSON value "
                           "(e.g. --set switch_contacts=0; repeatable; default: none)")
    make.add_argument("--objects-limit", type=count, metavar="N",
                      help="experiences in the stream (default: the preset's, quick 12, paper 278)")
    make.add_argument("--grasps", type=count, metavar="N",
                      help="grasps per object (default: the preset's, quick 100, paper 3600)")
    make.add_argument("--min-grasps", type=count, metavar="N",
                      help="objects with fewer grasps are skipped (default: the preset's, quick 100, paper 1000)")
    make.add_argument("--points", type=count, metavar="N", help="points per object cloud (default 1024)")
    make.add_argument("--workers", type=count, metavar="N",
                      help="processes, or Ray tasks at once (default: every core, or every CPU of the Ray cluster)")
    make.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    make.add_argument("--give-up-after", type=int, default=None, metavar="N",
                      help="stop with the commonest rejection reasons when the first N objects give no grasp at all "
                           "(default 3; 0: never)")
    add_execution_options(make, "the objects' syntheses")
    make.add_argument("--quiet", action="store_true", help="no progress bar")
    make.add_argument("--restart", action="store_true",
                      help="delete the dataset in --out, if `nicag data make` made it, and start over")
    make.set_defaults(run=run_make)

    info = actions.add_parser("info", help="hand, sizes, splits and per-object synthesis figures of a dataset")
    info.add_argument("dir", help="the dataset folder, or a standard dataset's name (`nicag data standard`)")
    info.set_defaults(run=run_info)

    validate = actions.add_parser("validate", help="check every file of a dataset; exit 1 listing the problems")
    validate.add_argument("dir", help="the dataset folder, or a standard dataset's name")
    validate.set_defaults(run=run_validate)

    show = actions.add_parser("show", help="draw a sample of one object's grasps into a PNG")
    show.add_argument("dir", help="the dataset folder, or a standard dataset's name")
    show.add_argument("object", help="an object name in the dataset (see `nicag data info`)")
    show.add_argument("--out", metavar="PNG", help="picture path (default: <object>.png here)")
    show.add_argument("-n", type=int, default=8, help="grasps to draw (default 8)")
    show.add_argument("--split", choices=("train", "val", "test"), help="draw from one split only")
    show.add_argument("--simulate", action="store_true", help="draw each grasp after the success protocol")
    show.set_defaults(run=run_show)

    importer = actions.add_parser("import", help="a folder of <object>.npz (t, q, theta) + meshes into a dataset")
    importer.add_argument("folder", help="folder with <stem>.npz and <stem>.obj|.stl|.ply|.off per object")
    importer.add_argument("--hand", required=True, help="the hand the grasps are for")
    importer.add_argument("--out", required=True, metavar="DIR", help="the dataset folder (made, or added to)")
    importer.add_argument("--scale", type=float, default=1.0, help="mesh (and grasp frame) scale to metres (default 1.0)")
    importer.add_argument("--no-center", action="store_true", help="keep the mesh frame (default: centre of mass)")
    importer.add_argument("--fix-couplings", action="store_true", help="set coupled joints from their sources")
    importer.add_argument("--points", type=count, default=1024, help="points per object cloud (default 1024)")
    importer.add_argument("--seed", type=int, default=0, help="seed of clouds and splits (default 0)")
    importer.set_defaults(run=run_import)

    standard = actions.add_parser("standard", help="the datasets that ship with nicag: where they are, "
                                                   "and remake one bit for bit")
    standard.add_argument("name", nargs="?", help="a standard dataset (default: all of them)")
    standard.add_argument("--remake", metavar="DIR", help="make the dataset again in DIR from its recipe and "
                                                          "compare it with the shipped one file by file")
    standard.add_argument("--check", metavar="DIR", help="compare the dataset in DIR with the shipped one")
    standard.add_argument("--workers", type=count, metavar="N", help="processes for --remake (default: every core)")
    standard.add_argument("--quiet", action="store_true", help="no progress bar")
    standard.set_defaults(run=run_standard)


def parse_changes(items: list[str]) -> dict:
    """{field: value} of `--set FIELD=VALUE` items, each value read as JSON (else kept as text)."""
    import json

    from nicag.errors import InputError

    changes = {}
    for item in items:
        field, sep, text = item.partition("=")
        if not sep or not field.strip():
            raise InputError(f"--set takes FIELD=VALUE, got {item!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        changes[field.strip()] = tuple(value) if isinstance(value, list) else value
    return changes


def run_make(args) -> int:
    from nicag.cli.options import execution_from, mesh_scale_params
    from nicag.data.make import GIVE_UP_AFTER_EMPTY, make_dataset
    from nicag.errors import InputError

    if args.objects == "folder" and not args.objects_path:
        raise InputError("--objects folder needs --objects-path DIR, the folder of mesh files")
    give_up = GIVE_UP_AFTER_EMPTY if args.give_up_after is None else args.give_up_after
    if give_up < 0:
        raise InputError(f"--give-up-after must be 0 or more, got {give_up}")
    meshes = mesh_scale_params(args)
    if meshes and not args.objects_path:
        raise InputError("--scale and --units are for a folder of meshes; give --objects folder --objects-path DIR")
    params = {"path": args.objects_path, **meshes} if args.objects_path else None
    synthesis = None
    if args.changes:
        from nicag.data.make import synthesis_config

        synthesis = synthesis_config(args.preset, args.synthesizer or "optimize", parse_changes(args.changes))
    dataset = make_dataset(
        args.out, args.hand, args.objects, preset=args.preset, objects_limit=args.objects_limit,
        grasps=args.grasps, min_grasps=args.min_grasps, workers=args.workers, seed=args.seed, points=args.points,
        object_params=params, synthesis=synthesis, synthesizer=args.synthesizer, execution=execution_from(args),
        progress=not args.quiet,
        restart=args.restart, log=lambda message: print(message, file=sys.stderr), give_up_after_empty=give_up,
    )
    summary = dataset.summary()
    print(f"{dataset.path}: {summary['experiences']} experiences, {summary['grasps']} grasps"
          f"{', ' + str(summary['skipped']) + ' objects skipped' if summary['skipped'] else ''}")
    return 0


def run_info(args) -> int:
    from nicag.data.standard import resolve_data
    from nicag.data.storage import open_dataset

    dataset = open_dataset(resolve_data(args.dir), verify=False)
    m = dataset.manifest
    summary = dataset.summary()
    splits = summary["splits"]
    print(f"dataset {dataset.path} ({m['format']} version {m['version']}, made by {m.get('created_by')}, "
          f"nicag {m.get('nicag_version')})")
    print(f"  hand          {dataset.hand_name} ({dataset.dof} joints)")
    print(f"  state         {'complete' if dataset.complete else 'incomplete (a run is going on or was stopped)'}")
    print(f"  experiences   {summary['experiences']}; grasps {summary['grasps']} "
          f"(train {splits['train']}, val {splits['val']}, test {splits['test']}); "
          f"{dataset.points} points per cloud")
    recipe = m.get("recipe", {})
    if "objects" in recipe:
        objects = recipe["objects"]
        described = (f"set {objects['set']} {objects.get('params') or ''}".rstrip() if "set" in objects
                     else f"{len(objects.get('names', []))} given objects")
        print(f"  objects       {described}; limit {recipe.get('objects_limit')}, "
              f"{recipe.get('grasps')} grasps each (at least {recipe.get('min_grasps')}), seed {recipe.get('seed')}")
    if m.get("skipped"):
        print(f"  skipped       {', '.join(s['name'] for s in m['skipped'])}")
    print(f"{'#':>4}  {'object':<32}{'grasps':>8}{'accept':>9}{'tried':>8}{'seconds':>9}")
    for k, name in enumerate(dataset.order):
        e = dataset.entry(name)
        accept = f"{e['acceptance']:.1%}" if "acceptance" in e else "-"
        tried = str(e.get("attempts", "-"))
        seconds = f"{e['seconds']:.0f}" if "seconds" in e else "-"
        print(f"{k:>4}  {name:<32}{e['grasps']:>8}{accept:>9}{tried:>8}{seconds:>9}")
    return 0


def run_validate(args) -> int:
    from nicag.data.standard import resolve_data
    from nicag.data.storage import validate_dataset

    problems = validate_dataset(resolve_data(args.dir))
    if problems:
        for problem in problems:
            print(problem)
        print(f"{len(problems)} problem(s) in {args.dir}", file=sys.stderr)
        return 1
    print(f"{args.dir}: ok")
    return 0


def run_show(args) -> int:
    import numpy as np
    import torch

    from nicag.data.standard import resolve_data
    from nicag.data.storage import experience_file_name, open_dataset
    from nicag.errors import InputError
    from nicag.sim import render_grasps

    if args.n < 1:
        raise InputError("-n must be at least 1")
    dataset = open_dataset(resolve_data(args.dir))
    experience = dataset.experience(args.object)
    index = experience.indices(args.split) if args.split else np.arange(len(experience))
    if len(index) == 0:
        raise InputError(f"{experience.name} has no grasps{' in ' + args.split if args.split else ''}")
    chosen = index[np.linspace(0, len(index) - 1, min(args.n, len(index))).round().astype(int)]
    out = args.out or experience_file_name(experience.name).replace(".npz", ".png")
    path = render_grasps(dataset.hand(), experience.object(), experience.grasps[torch.as_tensor(chosen)], out,
                         simulate=args.simulate, config=dataset.sim_config())
    print(f"wrote {path} ({len(chosen)} grasps of {experience.name})")
    return 0


def run_import(args) -> int:
    from nicag.data.importer import import_folder

    dataset = import_folder(args.out, args.hand, args.folder, scale=args.scale, center=not args.no_center,
                            points=args.points, seed=args.seed, fix_couplings=args.fix_couplings)
    summary = dataset.summary()
    print(f"{dataset.path}: {summary['experiences']} experiences, {summary['grasps']} grasps")
    return 0


def run_standard(args) -> int:
    from nicag.data.standard import (
        DEFAULT_STANDARD, STANDARD_DATASETS, compare_with_standard, remake_standard, standard_dataset, standard_path)
    from nicag.data.storage import open_dataset
    from nicag.errors import InputError

    if args.remake and args.check:
        raise InputError("give --remake DIR or --check DIR, not both")
    if args.remake or args.check:
        name = standard_dataset(args.name or DEFAULT_STANDARD).name
        if args.remake:
            problems = remake_standard(name, args.remake, workers=args.workers, progress=not args.quiet)
        else:
            problems = compare_with_standard(args.check, name)
        folder = args.remake or args.check
        if problems:
            for problem in problems:
                print(problem)
            print(f"{folder}: {len(problems)} difference(s) from the standard dataset {name}", file=sys.stderr)
            return 1
        count = len(open_dataset(standard_path(name), verify=False).order)
        print(f"{folder}: the same as the standard dataset {name}, bit for bit ({count} experience files)")
        return 0
    for name in [standard_dataset(args.name).name] if args.name else list(STANDARD_DATASETS):
        standard = STANDARD_DATASETS[name]
        dataset = open_dataset(standard_path(name), verify=False)
        summary = dataset.summary()
        default = " (the default of nicag bench)" if name == DEFAULT_STANDARD else ""
        print(f"{name}{default}: {standard.about}")
        print(f"  folder   {dataset.path}")
        print(f"  contents {summary['experiences']} experiences, {summary['grasps']} grasps, hand {dataset.hand_name}, "
              f"sha256 {dataset.digest()}")
        print(f"  made by  {standard.command()}")
        print(f"  remake   nicag data standard {name} --remake DIR")
    return 0
