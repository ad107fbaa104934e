"""Grasps for a user's mesh: the Python call and `nicag generate`."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import torch
import trimesh

from nicag.model import GraspCVAE, make_model_config, save_checkpoint
from nicag.model.generate import generate_grasps

TINY = make_model_config(point_features=32, point_hidden=(16,), hidden=32, blocks=1, latent=4, num_points=256)


def test_grasps_follow_the_mesh_frame(dlr):
    model = GraspCVAE(dlr, TINY)
    mesh = trimesh.creation.box(extents=(0.05, 0.06, 0.12))
    here = generate_grasps(model, mesh, n=6, seed=2)
    moved = mesh.copy()
    moved.apply_translation([0.3, -0.2, 1.0])
    there = generate_grasps(model, moved, n=6, seed=2)
    assert torch.allclose(there.t - here.t, torch.tensor([0.3, -0.2, 1.0]).expand(6, 3), atol=1e-5)
    assert torch.equal(there.theta, here.theta)
    assert dlr.within_limits(here.theta.double()).all()


def run(*args):
    return subprocess.run([sys.executable, "-m", "nicag.cli.main", *args], capture_output=True, text=True)


def test_generate_cli_writes_grasps_and_refuses_bad_input(dlr, tmp_path):
    save_checkpoint(GraspCVAE(dlr, TINY), tmp_path / "run" / "model.pt")
    mesh_path = tmp_path / "cup.stl"
    trimesh.creation.cylinder(radius=0.035, height=0.1).export(mesh_path)
    out = tmp_path / "grasps.npz"
    done = run("generate", "--checkpoint", str(tmp_path / "run"), "--object", str(mesh_path), "-n", "7", "--out", str(out))
    assert done.returncode == 0, done.stderr
    data = np.load(out)
    assert data["t"].shape == (7, 3) and data["q"].shape == (7, 4) and data["theta"].shape == (7, 20)
    assert str(data["hand"]) == "dlr_hit2" and list(data["joint_names"])[0] == "thumb_j0"
    assert int(data["oversample"]) == 5  # the default, recorded
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    for args, message in (
        (("--checkpoint", str(tmp_path / "junk.pt"), "--object", str(mesh_path)), "junk.pt is corrupt"),
        (("--checkpoint", str(tmp_path / "run"), "--object", str(tmp_path / "none.stl")), "none.stl"),
        (("--checkpoint", str(tmp_path / "run"), "--object", str(mesh_path), "-n", "0"), "-n must be at least 1"),
        (("--checkpoint", str(tmp_path / "run"), "--object", str(mesh_path), "--oversample", "0"),
         "oversample must be a positive integer, got 0"),
    ):
        bad = run("generate", *args, "--out", str(tmp_path / "x.npz"))
        assert bad.returncode == 1 and message in bad.stderr, bad.stderr
        assert "Traceback" not in bad.stderr
    assert not (tmp_path / "x.npz").exists()
