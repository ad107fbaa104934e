"""`nicag hands list|show`."""

from __future__ import annotations

import math


def add_parser(sub) -> None:
    parser = sub.add_parser("hands", help="registered hands")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    actions.add_parser("list", help="names of registered hands").set_defaults(run=run_list)
    show = actions.add_parser("show", help="joints, limits, couplings, fingers, palm, approach and aperture of a hand")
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
    joint_width = max([len(j) for j in spec.joint_names] + [13]) + 1
    print(f"{'joint':<{joint_width}}{'lower':>9}{'upper':>9}{'open':>9}{'closed':>9}{'effort':>9}  coupling")
    for k, joint in enumerate(spec.joint_names):
        c = coupled.get(joint)
        link = f"= {c.multiplier:g} * {c.source} + {c.offset:g}" if c else ""
        values = (spec.lower[k], spec.upper[k], spec.pregrasp[k], spec.closed[k])
        if hand.urdf_info.joint(joint).type == "prismatic":  # metres, shown in millimetres
            cells = "".join(f"{v * 1000:>6.1f} mm" for v in values)
        else:
            cells = "".join(f"{math.degrees(v):>8.1f}\u00b0" for v in values)
        print(f"{joint:<{joint_width}}" + cells + f"{spec.effort[k]:>9.3g}  {link}")
    kin = hand.kinematics(dtype=torch.float64)
    print(f"geometry links: {len(spec.geometry_links)}; surface points: {kin.num_surface_points}")
    if spec.fingertip_links:
        with torch.no_grad():
            tips = kin.fingertips(torch.tensor(spec.pregrasp)), kin.fingertips(torch.tensor(spec.closed))
        tip_width = max([len(t) for t in spec.fingertip_links] + [15]) + 1
        print(f"{'fingertip':<{tip_width}}{'open (mm)':>28}{'closed (mm)':>30}")
        for link, a, b in zip(spec.fingertip_links, *tips):
            fmt = lambda p: "({:7.1f} {:7.1f} {:7.1f})".format(*(p * 1000).tolist())  # noqa: E731
            print(f"{link:<{tip_width}}{fmt(a):>28}{fmt(b):>30}")
    _print_understanding(hand)
    if args.render:
        from nicag.plotting import render_hand_poses

        path = render_hand_poses(hand, {"open (pregrasp)": spec.pregrasp, "closed": spec.closed}, args.render)
        print(f"wrote {path}")
    return 0


def _print_understanding(hand) -> None:
    """What the toolkit made of the hand, each part with the input that overrides it."""
    import numpy as np

    from nicag.data.hand_frames import hand_frames
    from nicag.errors import HandSpecError
    from nicag.hand_aperture import open_aperture

    spec = hand.spec
    frames = hand_frames(hand)
    tip_of = {hand.link_fingers[link]: link for link in spec.fingertip_links}
    print(f"fingers: {len(tip_of)} (override: HandSpec fingertip_links)")
    named = [finger for finger in frames.fingers if finger is not None]
    # columns as wide as the longest name: published hands name fingers after long joint names
    width = max([len(f) for f in named] + [15]) + 1
    tip_width = max([len(tip_of.get(f, "-")) for f in named] + [15]) + 1
    for finger in named:
        names = ", ".join(spec.joint_names[k] for k in frames.fingers[finger])
        print(f"  {finger:<{width}}fingertip {tip_of.get(finger, '-'):<{tip_width}}joints {names}")
    from nicag.geometry import geometry_mesh, is_closed_by_hull

    hulls = [link for link in spec.geometry_links for g in hand.urdf_info.geometry[link]
             if g.kind == "mesh" and is_closed_by_hull(geometry_mesh(g))]
    if hulls:
        print(f"open meshes, taken as their convex hulls (as MuJoCo collides them): {', '.join(dict.fromkeys(hulls))}")
    palm = [link for link, finger in hand.link_fingers.items() if finger is None]
    print(f"palm frame: {hand.urdf_info.root_link} (the URDF's root link: theta, approach and fingertips are given "
          f"in it); palm links: {', '.join(palm)} (the links of no finger; they follow from fingertip_links)")
    if None in frames.fingers:
        print(f"  palm's own joints: {', '.join(spec.joint_names[k] for k in frames.fingers[None])}")
    given = spec.metadata.get("palm_normal") is not None
    print(f"approach: ({' '.join(f'{v + 0.0:.3f}' for v in np.round(frames.approach, 3))}) "
          f"{'as given by' if given else 'from the palm to the closed fingertips; override:'} metadata palm_normal")
    try:
        aperture = open_aperture(hand)
    except HandSpecError as exc:
        print(f"open aperture: none ({exc})")
        return
    print(f"open aperture: {aperture.diameter * 100:.1f} cm, the largest sphere between {aperture.opposing} and "
          f"{', '.join(aperture.others)} at the pregrasp, centred at "
          f"({' '.join(f'{v:.1f}' for v in np.asarray(aperture.centre) * 1000)}) mm "
          f"(override: HandSpec pregrasp, metadata opposing_finger)")
