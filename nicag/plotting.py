"""Pictures of hands: matplotlib, headless, written atomically."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np


def render_hand_poses(hand, poses: Mapping[str, object], path: str | Path, elev: float = 20.0, azim: float = -25.0) -> Path:
    """Draw the hand in each named configuration, side by side, into a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from nicag.io import atomic_path

    fig = plt.figure(figsize=(4.2 * len(poses), 4.6))
    for k, (title, theta) in enumerate(poses.items()):
        ax = fig.add_subplot(1, len(poses), k + 1, projection="3d")
        meshes = hand.link_meshes(theta)
        colours = matplotlib.colormaps["tab10"]
        for i, mesh in enumerate(meshes.values()):
            shade = 0.55 + 0.45 * np.abs(mesh.face_normals @ np.array([0.4, -0.5, 0.77]))
            base = np.array(colours(0 if i == 0 else 1 + (i - 1) // 4 % 9)[:3])
            faces = Poly3DCollection(mesh.triangles * 1000, facecolors=np.clip(base * shade[:, None], 0, 1), linewidths=0)
            ax.add_collection3d(faces)
        points = np.concatenate([m.vertices for m in meshes.values()]) * 1000
        centre, half = (points.max(0) + points.min(0)) / 2, (points.max(0) - points.min(0)).max() / 2
        for axis, c in zip("xyz", centre):
            getattr(ax, f"set_{axis}lim")(c - half, c + half)
            getattr(ax, f"set_{axis}label")(f"{axis} (mm)")
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(title)
    fig.suptitle(f"{hand.spec.name}: {hand.spec.dof} joints")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def plot_training_curves(history: list[dict], path: str | Path, title: str = "training") -> Path:
    """Training and validation loss per epoch (log scale), with the learning rate, into a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nicag.io import atomic_path

    epochs = [r["epoch"] for r in history]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(epochs, [r["train_loss"] for r in history], label="train")
    if history and "val_total" in history[0]:
        ax.plot(epochs, [r["val_total"] for r in history], label="validation")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_title(title)
    lr = ax.twinx()
    lr.plot(epochs, [r["lr"] for r in history], color="grey", linestyle=":", label="learning rate")
    lr.set_yscale("log")
    lr.set_ylabel("learning rate")
    ax.legend(loc="upper right")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)
