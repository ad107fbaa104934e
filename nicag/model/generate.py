"""Grasps for any mesh from a trained model, in the mesh's own frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from nicag.grasp import Grasp
from nicag.model.cvae import DEFAULT_OVERSAMPLE


def generate_grasps(model, mesh, n: int = 20, seed: int = 0, num_points: int | None = None,
                    temperature: float = 1.0, oversample: int = DEFAULT_OVERSAMPLE, select: str = "energy") -> Grasp:
    """n grasps for a mesh (trimesh.Trimesh, GraspObject, mesh file path or object name).

    `temperature`, `oversample` and `select` are those of `GraspCVAE.generate` (by default
    `nicag.model.cvae.DEFAULT_OVERSAMPLE` codes per grasp, those of lowest grasp energy
    kept, the energy knowing the mesh's inside through its signed distance field).

    The model works in an object frame centred at the centre of mass, as its training
    objects are; the cloud is sampled there and the grasps are moved back into the mesh's
    own frame: a Trimesh's, a mesh file's (its origin and axes, in metres), or the
    canonical frame of a GraspObject or named object (see `nicag.objects.grasp_frame_origin`).
    Seeded: the same seed gives the same grasps.
    """
    from nicag.objects import as_object, grasp_frame_origin, load_object

    if isinstance(mesh, (str, Path)):
        obj = load_object(str(mesh))
        offset = grasp_frame_origin(mesh, obj)
    else:
        obj, offset = as_object(mesh), np.zeros(3)
    centre = np.asarray(obj.mesh.center_mass, dtype=np.float64)
    points = obj.sample_surface(num_points or model.config.num_points, seed=seed) - centre
    model.eval()
    fields = None
    if oversample > 1 and select == "energy":  # the draws are ranked knowing what is inside the object
        from nicag.data.experience import object_field

        fields = object_field(np.asarray(obj.mesh.vertices) - centre, np.asarray(obj.mesh.faces))
    grasps = model.generate(torch.tensor(points, dtype=torch.float32), n, generator=torch.Generator().manual_seed(seed),
                            temperature=temperature, oversample=oversample, fields=fields, select=select)
    return Grasp(grasps.t + torch.tensor(centre + offset, dtype=grasps.t.dtype), grasps.q, grasps.theta)


def save_grasps(path: str | Path, grasps: Grasp, hand, **metadata) -> Path:
    """Write grasps as .npz (t, q, theta, joint_names, hand, plus metadata) atomically."""
    from nicag.io import atomic_path

    arrays = {"t": grasps.t.detach().cpu().numpy(), "q": grasps.q.detach().cpu().numpy(),
              "theta": grasps.theta.detach().cpu().numpy(),
              "joint_names": np.array(hand.spec.joint_names), "hand": np.array(hand.spec.name)}
    arrays.update({k: np.asarray(v) for k, v in metadata.items()})
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return Path(path)
