"""Argument types shared by the subcommands: bad values are usage errors naming the option."""

from __future__ import annotations

import argparse


def count(text: str) -> int:
    """A positive whole number (argparse names the option in its error)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def cpus(text: str) -> float:
    """A positive number of CPUs (fractions allowed, as Ray takes them)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def add_execution_options(parser, what: str) -> None:
    """--backend, --address and --cpus-per-task: where `what` runs (nicag.execution)."""
    parser.add_argument("--backend", choices=("local", "ray"), default="local",
                        help=f"where {what} run: local processes (the default) or Ray (pip install -e \".[ray]\")")
    parser.add_argument("--address", metavar="auto|HOST:PORT",
                        help="with --backend ray: the cluster to join (default: start Ray on this machine)")
    parser.add_argument("--cpus-per-task", type=cpus, default=1.0, metavar="N",
                        help="with --backend ray: CPUs reserved for each task (default 1)")


def execution_from(args):
    """The ExecutionConfig that --backend, --address and --cpus-per-task ask for."""
    from nicag.errors import InputError
    from nicag.execution import ExecutionConfig

    if args.backend != "ray" and (args.address is not None or args.cpus_per_task != 1.0):
        raise InputError("--address and --cpus-per-task are for --backend ray")
    return ExecutionConfig(backend=args.backend, address=args.address, cpus_per_task=args.cpus_per_task)


def add_mesh_scale_options(parser, fit: bool = False) -> None:
    """--scale and --units: the units of the mesh files an option reads (nicag.objects.size)."""
    parser.add_argument("--scale", metavar="M" + ("|fit" if fit else ""),
                        help="metres per mesh unit of the mesh files read (0.001 for millimetres; default 1: metres)"
                             + ("; 'fit': each mesh scaled to --size" if fit else ""))
    parser.add_argument("--units", choices=("m", "cm", "mm"), help="the mesh files' unit (another way to give --scale)")


def mesh_scale_params(args, fit: bool = False) -> dict:
    """{"scale": ..., "units": ...} as given (InputError naming --scale when it is no number)."""
    from nicag.errors import InputError
    from nicag.objects.size import mesh_scale

    params = {}
    if args.scale is not None:
        if args.scale == "fit" and fit:
            params["scale"] = "fit"
        else:
            try:
                params["scale"] = float(args.scale)
            except ValueError:
                raise InputError(f"--scale must be a positive number of metres per mesh unit"
                                 f"{' or fit' if fit else ''}, got {args.scale!r}") from None
    if args.units is not None:
        params["units"] = args.units
    if params.get("scale") != "fit":
        mesh_scale(params.get("scale"), params.get("units"))  # a bad or disagreeing pair is named now
    return params


def load_option_object(spec: str, args):
    """The object an `--object` option names, a mesh file read with --scale / --units
    (InputError when those are given for an object name, which has its own size)."""
    from nicag.errors import InputError
    from nicag.objects import is_mesh_file, load_object

    params = mesh_scale_params(args)
    if params and not is_mesh_file(spec):
        raise InputError(f"--scale and --units apply to a mesh file; {spec!r} is an object name")
    return load_object(spec, **params)
