"""Pictures of grasp objects: matplotlib, headless, written atomically."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np


def render_objects(objects: Sequence, path: str | Path, *, parts: Sequence[Sequence | None] | None = None,
                   elev: float = 25.0, azim: float = -50.0, columns: int = 4) -> Path:
    """Draw each object (GraspObject or Trimesh) in its own panel into a PNG at `path`.

    `parts`, if given, holds one list of convex parts per object (or None), drawn in
    colours in that object's panel instead of the mesh in one flat colour.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from nicag.io import atomic_path
    from nicag.objects.core import as_object

    objects = [as_object(o) for o in objects]
    columns = max(1, min(columns, len(objects)))
    rows = -(-len(objects) // columns)
    fig = plt.figure(figsize=(3.6 * columns, 3.8 * rows))
    colours = matplotlib.colormaps["tab20"]
    light = np.array([0.4, -0.5, 0.77])
    for k, obj in enumerate(objects):
        ax = fig.add_subplot(rows, columns, k + 1, projection="3d")
        pieces = parts[k] if parts is not None else None
        meshes = list(pieces) if pieces is not None else [obj.mesh]
        for i, mesh in enumerate(meshes):
            shade = 0.5 + 0.5 * np.abs(mesh.face_normals @ (light / np.linalg.norm(light)))
            base = np.array(colours(i % 20)[:3]) if pieces is not None else np.array([0.55, 0.62, 0.72])
            ax.add_collection3d(Poly3DCollection(mesh.triangles * 100, facecolors=np.clip(base * shade[:, None], 0, 1),
                                                 linewidths=0))
        bounds = obj.bounds * 100
        centre, half = bounds.mean(axis=0), (bounds[1] - bounds[0]).max() / 2
        for axis, c in zip("xyz", centre):
            getattr(ax, f"set_{axis}lim")(c - half, c + half)
            getattr(ax, f"set_{axis}label")(f"{axis} (cm)")
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        title = obj.name if pieces is None else f"{obj.name}: {len(meshes)} convex parts"
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return Path(path)
