"""Forward kinematics of all links plus surface points: nicag's torch kernel, side by side
with a Python loop over Pinocchio and with pytorch_kinematics on the same URDF.

    python benchmarks/fk.py [--hand dlr_hit2] [--batches 1 512 4096] [--seconds 1.0]

Prints configurations per second (higher is better). "links" poses every link; "fwd"
poses every link and the surface points; "fwd+bwd" also back-propagates a scalar loss on
poses and points to theta (for Pinocchio: the frame Jacobians of every link, what a
gradient needs). Two pytorch_kinematics columns, both on the same URDF: "pk" poses the
points the way its users do, with `Transform3d.transform_points` per link; "pk+nicag pts"
sends its link poses through nicag's point posing, so only the kinematics differs.
pytorch_kinematics is optional (`pip install -e ".[bench]"`); without it those columns
are skipped.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch

import nicag


def rate(fn, batch: int, seconds: float) -> float:
    fn()  # warm up
    start, runs = time.perf_counter(), 0
    while True:
        fn()
        runs += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and runs >= 3:
            return batch * runs / elapsed


PASSES = ("links", "fwd", "fwd+bwd")  # link poses only; + surface points; + backward to theta


def nicag_case(kin, theta, mode: str):
    def run():
        th = theta.detach().requires_grad_(mode == "fwd+bwd")
        if mode == "links":
            kin.link_poses_tensor(th)
            return
        poses, points = kin.link_poses_and_surface_points(th)
        if mode == "fwd+bwd":
            (points.sum() + poses.sum()).backward()

    return run


def pinocchio_case(hand, theta: np.ndarray, kin64, mode: str):
    import pinocchio as pin

    model = hand.pinocchio_model
    data = model.createData()
    perm = np.zeros(model.nq, dtype=int)
    for k, name in enumerate(hand.spec.joint_names):
        perm[model.idx_qs[model.getJointId(name)]] = k
    frame_ids = [model.getFrameId(name, pin.FrameType.BODY) for name in kin64.link_names]
    chunk_link = kin64.chunk_link.numpy()
    chunk_points = kin64.chunk_points.numpy()
    link_of_point = np.repeat(chunk_link, chunk_points.shape[1])
    points_local = chunk_points.reshape(-1, 3)

    def run():
        for row in theta:
            q = row[perm]
            pin.framesForwardKinematics(model, data, q)
            rot = np.stack([data.oMf[f].rotation for f in frame_ids])
            trans = np.stack([data.oMf[f].translation for f in frame_ids])
            if mode == "links":
                continue
            np.einsum("nij,nj->ni", rot[link_of_point], points_local) + trans[link_of_point]
            if mode == "fwd+bwd":
                pin.computeJointJacobians(model, data, q)
                for f in frame_ids:
                    pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)

    return run


def pytorch_kinematics_native_case(chain, order, kin, theta, mode: str):
    """pytorch_kinematics as its users pose points: Transform3d.transform_points per link."""
    names = kin.link_names
    local = {}
    for k, link in enumerate(kin.chunk_link.tolist()):
        local.setdefault(names[link], []).append(kin.chunk_points[k])
    local = {name: torch.cat(chunks) for name, chunks in local.items()}

    def run():
        th = theta[:, order].detach().requires_grad_(mode == "fwd+bwd")
        frames = chain.forward_kinematics(th)
        if mode == "links":
            torch.stack([frames[name].get_matrix() for name in names], 1)
            return
        posed = [frames[name].transform_points(p) for name, p in local.items()]
        # a link on the fixed root comes back unbatched
        points = torch.cat([x if x.ndim == 3 else x.expand(len(th), -1, -1) for x in posed], dim=1)
        if mode == "fwd+bwd":
            poses = torch.stack([frames[name].get_matrix() for name in names], 1)
            (points.sum() + poses.sum()).backward()

    return run


def pytorch_kinematics_case(chain, order, kin, theta, mode: str):
    names = kin.link_names

    def run():
        th = theta[:, order].detach().requires_grad_(mode == "fwd+bwd")
        frames = chain.forward_kinematics(th)
        poses = torch.stack([frames[name].get_matrix() for name in names], 1)  # (B, L, 4, 4)
        if mode == "links":
            return
        # the same point posing as nicag's, so only the kinematics differs
        points = kin._pose_points(poses)
        if mode == "fwd+bwd":
            (points.sum() + poses.sum()).backward()

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hand", default="dlr_hit2")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 512, 4096])
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--pinocchio-configs", type=int, default=256, help="configurations per Pinocchio timing run")
    args = parser.parse_args()

    torch.manual_seed(0)
    hand = nicag.load_hand(args.hand)
    rng = np.random.default_rng(0)
    print(f"hand {hand.spec.name}: {hand.spec.dof} joints, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, {platform.processor() or platform.machine()}")
    try:
        import pytorch_kinematics as pk

        with open(hand.spec.urdf) as f:
            base_chain = pk.build_chain_from_urdf(f.read())
        pk_names = base_chain.get_joint_parameter_names()
        order = [hand.spec.index(name) for name in pk_names]
    except ImportError:
        pk, base_chain = None, None
        print("pytorch_kinematics is not installed: its rows are skipped")
    kin64 = hand.kinematics(dtype=torch.float64)
    n_points = kin64.num_surface_points
    print(f"{len(kin64.link_names)} links, {n_points} surface points\n")
    header = (f"{'dtype':<8}{'pass':<9}{'batch':>6}{'nicag':>12}{'pinocchio':>12}{'pk':>12}{'pk+nicag pts':>14}"
              f"{'vs pin':>8}{'vs pk':>8}{'vs pk+':>8}")
    print(header + "   (configurations per second)")
    for dtype in (torch.float32, torch.float64):
        kin = hand.kinematics(dtype=dtype)
        chain = base_chain.to(dtype=dtype) if base_chain is not None else None
        for mode in PASSES:
            for batch in args.batches:
                theta_np = hand.spec.couple(rng.uniform(hand.spec.lower, hand.spec.upper, (batch, hand.spec.dof)))
                theta = torch.tensor(theta_np, dtype=dtype)
                ours = rate(nicag_case(kin, theta, mode), batch, args.seconds)
                pin_rows = theta_np[: min(batch, args.pinocchio_configs)]
                ref = rate(pinocchio_case(hand, pin_rows, kin64, mode), len(pin_rows), args.seconds)
                native = rate(pytorch_kinematics_native_case(chain, order, kin, theta, mode), batch, args.seconds) if chain else float("nan")
                other = rate(pytorch_kinematics_case(chain, order, kin, theta, mode), batch, args.seconds) if chain else float("nan")
                print(f"{str(dtype).split('.')[-1]:<8}{mode:<9}{batch:>6}{ours:>12,.0f}{ref:>12,.0f}{native:>12,.0f}"
                      f"{other:>14,.0f}{ours / ref:>7.1f}x{ours / native:>7.1f}x{ours / other:>7.1f}x")
    print("\nnicag: the torch kernel; pinocchio: a Python loop over framesForwardKinematics (+ frame Jacobians for")
    print("fwd+bwd); pk: pytorch_kinematics on the same URDF, points posed with its Transform3d.transform_points per")
    print("link; pk+nicag pts: its link poses posed into points by nicag's code, so only the kinematics differs.")


if __name__ == "__main__":
    main()
