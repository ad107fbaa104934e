"""`nicag hands list|show`."""

from __future__ import annotations

import math


def add_parser(sub) -> None:
    parser = sub.add_parser("hands", help="registered hands")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    actions.add_parser("list", help="names of registered hands").set_defaults(run=run_list)
    show = actions.add_parser("show", help="joints, limits, couplings and fingertips of a hand")
    show.add_argument("name", help="a registered hand name or a URDF path")
    show.add_argument("--render", metavar="PNG", help="also draw the hand open and closed into this PNG")
    show.set_defaults(run=run_show)


def run_list(args) -> int:
    from nicag import plugins

    for name in plugins.names(plugins.HANDS):
        print(name)
    return 0


def run_show(args) -> int:
    import torch

    from nicag.hand import load_hand

    hand = load_hand(args.name)
    spec = hand.spec
    coupled = {c.follower: c for c in spec.couplings}
    print(f"hand {spec.name}: {spec.dof} joints ({len(spec.free_joints)} free), URDF {spec.urdf}")
    print(f"{'joint':<14}{'lower':>9}{'upper':>9}{'open':>9}{'closed':>9}{'effort':>9}  coupling")
    for k, joint in enumerate(spec.joint_names):
        c = coupled.get(joint)
        link = f"= {c.multiplier:g} * {c.source} + {c.offset:g}" if c else ""
        degs = [math.degrees(v) for v in (spec.lower[k], spec.upper[k], spec.pregrasp[k], spec.closed[k])]
        print(f"{joint:<14}" + "".join(f"{d:>8.1f}\u00b0" for d in degs) + f"{spec.effort[k]:>9.3g}  {link}")
    kin = hand.kinematics(dtype=torch.float64)
    print(f"geometry links: {len(spec.geometry_links)}; surface points: {kin.num_surface_points}")
    if spec.fingertip_links:
        with torch.no_grad():
            tips = kin.fingertips(torch.tensor(spec.pregrasp)), kin.fingertips(torch.tensor(spec.closed))
        print(f"{'fingertip':<16}{'open (mm)':>28}{'closed (mm)':>30}")
        for link, a, b in zip(spec.fingertip_links, *tips):
            fmt = lambda p: "({:7.1f} {:7.1f} {:7.1f})".format(*(p * 1000).tolist())  # noqa: E731
            print(f"{link:<16}{fmt(a):>28}{fmt(b):>30}")
    if args.render:
        from nicag.plotting import render_hand_poses

        path = render_hand_poses(hand, {"open (pregrasp)": spec.pregrasp, "closed": spec.closed}, args.render)
        print(f"wrote {path}")
    return 0
