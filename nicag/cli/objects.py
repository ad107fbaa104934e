"""`nicag objects list|show`."""

from __future__ import annotations

import sys

from nicag.cli.options import add_mesh_scale_options, mesh_scale_params


def add_parser(sub) -> None:
    parser = sub.add_parser("objects", help="object sets and grasp objects")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True

    listing = actions.add_parser("list", help="the object sets, or the objects of one set")
    listing.add_argument("set", nargs="?", help="an object set (household, adversarial, folder, ...)")
    _add_set_options(listing)
    listing.set_defaults(run=run_list)

    show = actions.add_parser("show", help="size, mass, provenance and convex parts of one object")
    show.add_argument("name", help="an object name (household/mug_03), a mesh file, or a name in --path")
    _add_set_options(show)
    show.add_argument("--parts", action="store_true", help="also run (or read the cached) convex decomposition")
    show.add_argument("--render", metavar="PNG", help="draw the object (and its parts, with --parts) into this PNG")
    show.set_defaults(run=run_show)


def _add_set_options(parser) -> None:
    parser.add_argument("--path", metavar="DIR", help="a folder of .obj/.stl/.ply meshes (the folder set)")
    parser.add_argument("-n", type=int, help="number of objects (procedural sets)")
    parser.add_argument("--seed", type=int, help="seed (procedural sets)")
    add_mesh_scale_options(parser, fit=True)
    parser.add_argument("--size", type=float, help="meshes with --scale fit: longest side in metres")


def _set_params(args, mesh_file: bool = False) -> dict:
    """The object-set parameters the options give; mesh options need --path DIR or a mesh file."""
    params = {}
    meshes = mesh_scale_params(args, fit=True)
    if args.size is not None:
        meshes["size"] = args.size
    if args.path is not None:
        params["path"] = args.path
    if meshes and args.path is None and not mesh_file:
        from nicag.errors import InputError

        raise InputError("--scale, --units and --size apply to mesh files; give --path DIR or a mesh file")
    params.update(meshes)
    if args.n is not None:
        params["n"] = args.n
    if args.seed is not None:
        params["seed"] = args.seed
    return params


def run_list(args) -> int:
    from nicag.errors import NicagError
    from nicag.objects import load_object_set, object_set_names

    params = _set_params(args)
    if args.set is None and "path" not in params:
        for name in object_set_names():
            try:
                count = f"{len(load_object_set(name)):>4} objects"
            except NicagError:
                count = "     (needs --path DIR)" if name == "folder" else "     (needs parameters)"
            print(f"{name:<16}{count}")
        return 0
    set_name = "folder" if "path" in params and args.set in (None, "folder") else args.set
    objects = load_object_set(set_name, **params)
    print(f"{'name':<36}{'x (cm)':>8}{'y (cm)':>8}{'z (cm)':>8}{'mass (g)':>10}{'faces':>8}  watertight")
    refused = 0
    for k, name in enumerate(objects.names()):
        try:
            obj = objects[k]
        except NicagError as exc:
            refused += 1
            reason = str(exc).removeprefix(f"{name}: ")
            print(f"{name:<36}{'':>42}  no: {reason}")
            continue
        x, y, z = obj.extents * 100
        print(f"{name:<36}{x:>8.1f}{y:>8.1f}{z:>8.1f}{obj.mass * 1000:>10.1f}{len(obj.mesh.faces):>8}  "
              f"{'yes' if obj.is_watertight else 'no'}{' (repaired: ' + '; '.join(obj.repairs) + ')' if obj.repairs else ''}")
    if refused:
        print(f"{refused} of {len(objects)} meshes refused (not watertight after repair, or not a plausible size)",
              file=sys.stderr)
    return 0


def run_show(args) -> int:
    import numpy as np

    from nicag.objects import is_mesh_file, load_object

    obj = load_object(args.name, **_set_params(args, mesh_file=is_mesh_file(args.name)))
    mesh = obj.mesh
    x, y, z = obj.extents * 100
    print(f"object {obj.name}")
    print(f"  source          {obj.source}" + (f" (scaled by {obj.scale:g})" if obj.scale != 1 else ""))
    for key, value in obj.params.items():
        print(f"  {key:<16}{value}")
    print(f"  extents         {x:.1f} x {y:.1f} x {z:.1f} cm")
    print(f"  volume          {obj.volume * 1e6:.1f} cm^3 ({obj.volume / mesh.convex_hull.volume:.0%} of its convex hull)")
    print(f"  mass            {obj.mass * 1000:.1f} g at {obj.density:g} kg/m^3")
    inertia = np.diag(obj.inertia) * 1e6
    print(f"  inertia         diag {inertia[0]:.1f} {inertia[1]:.1f} {inertia[2]:.1f} kg cm^2 about the centre of mass")
    print(f"  mesh            {len(mesh.vertices)} vertices, {len(mesh.faces)} faces, "
          f"watertight {'yes' if obj.is_watertight else 'no'}, convex {'yes' if mesh.is_convex else 'no'}")
    if obj.repairs:
        print(f"  repaired        {'; '.join(obj.repairs)}")
    parts = None
    if args.parts:
        parts = obj.convex_parts()
        print(f"  convex          {len(parts)} parts, {sum(p.volume for p in parts) * 1e6:.1f} cm^3 together")
    if args.render:
        from nicag.objects.render import render_objects

        path = render_objects([obj, obj] if parts else [obj], args.render, parts=[None, parts] if parts else None)
        print(f"wrote {path}")
    return 0
