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


def test_grasps_follow_the_mesh_frame(dlr, tmp_path):
    model = GraspCVAE(dlr, TINY)
    mesh = trimesh.creation.box(extents=(0.05, 0.06, 0.12))
    here = generate_grasps(model, mesh, n=6, seed=2)
    moved = mesh.copy()
    moved.apply_translation([0.3, -0.2, 1.0])
    there = generate_grasps(model, moved, n=6, seed=2)
    assert torch.allclose(there.t - here.t, torch.tensor([0.3, -0.2, 1.0]).expand(6, 3), atol=1e-5)
    assert torch.equal(there.theta, here.theta)
    assert dlr.within_limits(here.theta.double()).all()
    moved.export(tmp_path / "moved.ply")  # a file path: its own frame too, not the centred one
    assert torch.allclose(generate_grasps(model, tmp_path / "moved.ply", n=6, seed=2).t, there.t, atol=1e-5)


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
    assert int(data["oversample"]) == 50  # the default, recorded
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


OFFSET = np.array([0.3, -0.2, 0.5])  # well off the origin: a frame mix-up cannot hide


def _main(*args):
    from nicag.cli.main import main

    return main(list(args))


def test_generate_cli_writes_grasps_in_the_mesh_files_frame(dlr, tmp_path):
    save_checkpoint(GraspCVAE(dlr, TINY), tmp_path / "run" / "model.pt")
    box = trimesh.creation.box(extents=(0.05, 0.06, 0.12))
    box.export(tmp_path / "box.stl")
    box.apply_translation(OFFSET)
    box.export(tmp_path / "moved.stl")
    for name in ("box", "moved"):
        assert _main("generate", "--checkpoint", str(tmp_path / "run"), "--object", str(tmp_path / f"{name}.stl"),
                     "-n", "6", "--seed", "3", "--out", str(tmp_path / f"{name}.npz")) == 0
    here, there = np.load(tmp_path / "box.npz"), np.load(tmp_path / "moved.npz")
    assert str(there["frame"]) == "mesh file" and np.allclose(there["origin"], OFFSET, atol=1e-6)
    assert np.allclose(here["origin"], 0, atol=1e-6)
    # the same grasps, carried along with the mesh: wrists near it, not near the file's origin
    assert np.allclose(there["t"] - OFFSET, here["t"], atol=1e-4)
    assert np.allclose(there["theta"], here["theta"], atol=1e-4)  # the .stl keeps float32 vertices
    assert (np.linalg.norm(there["t"] - OFFSET, axis=1) < 0.3).all()
    assert (np.linalg.norm(here["t"], axis=1) < 0.3).all()
    # a named object's grasps are in its own, centred frame; the docs' example name resolves
    assert _main("generate", "--checkpoint", str(tmp_path / "run"), "--object", "household/mug_03", "-n", "2",
                 "--out", str(tmp_path / "mug.npz")) == 0
    mug = np.load(tmp_path / "mug.npz")
    assert str(mug["frame"]) == "object" and np.array_equal(mug["origin"], np.zeros(3))


def test_sim_eval_judges_grasps_in_the_mesh_files_frame(dlr, tmp_path, capsys):
    import json

    from test_sim import HEIGHT, MASS, RADIUS, wrap_grasp

    def verdicts(obj, grasps, *extra):
        out = tmp_path / "results.json"
        assert _main("sim", "eval", "--object", str(obj), "--grasps", str(grasps), "--mass", str(MASS),
                     "--quiet", "--out", str(out), *extra) == 0
        return [(r["success"], r["reason"], bool(r["touching_links"])) for r in json.loads(out.read_text())["results"]]

    # generated grasps: the moved file and its own .npz give what the centred mesh gives
    # for the same grasps shifted back
    save_checkpoint(GraspCVAE(dlr, TINY), tmp_path / "run" / "model.pt")
    box = trimesh.creation.box(extents=(0.05, 0.06, 0.12))
    box.export(tmp_path / "box.stl")
    box.apply_translation(OFFSET)
    box.export(tmp_path / "moved.stl")
    assert _main("generate", "--checkpoint", str(tmp_path / "run"), "--object", str(tmp_path / "moved.stl"),
                 "-n", "4", "--out", str(tmp_path / "moved.npz")) == 0
    made = np.load(tmp_path / "moved.npz")
    np.savez(tmp_path / "back.npz", t=made["t"] - OFFSET, q=made["q"], theta=made["theta"])
    assert verdicts(tmp_path / "moved.stl", tmp_path / "moved.npz") == verdicts(tmp_path / "box.stl", tmp_path / "back.npz")
    capsys.readouterr()
    verdicts(tmp_path / "box.stl", tmp_path / "moved.npz")  # the file's recorded origin says it is not for this mesh
    assert "are these grasps for this object?" in capsys.readouterr().err

    # a grasp that touches: the same verdict on the moved cylinder in its own frame as on
    # the centred one, and a different one when the frames are mixed up
    cylinder = trimesh.creation.cylinder(radius=RADIUS, height=HEIGHT, sections=32)
    cylinder.export(tmp_path / "cylinder.stl")
    cylinder.apply_translation(OFFSET)
    cylinder.export(tmp_path / "cylinder_moved.stl")
    grasp = wrap_grasp()
    for name, shift in (("centred", 0), ("moved", OFFSET)):
        np.savez(tmp_path / f"wrap_{name}.npz", t=grasp.t[None].numpy() + shift, q=grasp.q[None].numpy(),
                 theta=grasp.theta[None].numpy())
    centred = verdicts(tmp_path / "cylinder.stl", tmp_path / "wrap_centred.npz")
    assert centred[0][2]  # the hand touches the cylinder
    assert verdicts(tmp_path / "cylinder_moved.stl", tmp_path / "wrap_moved.npz", "--mesh-frame") == centred
    assert "--mesh-frame is deprecated" in capsys.readouterr().err
    assert verdicts(tmp_path / "cylinder.stl", tmp_path / "wrap_moved.npz") == [(False, "no contact", False)]


def test_generate_and_sim_eval_read_a_mesh_in_millimetres(dlr, tmp_path, capsys):
    # the same 5 x 6 x 12 cm box written in millimetres and 0.3 m off the origin: refused
    # by its size without --units, and with --units mm the grasps agree with the file in metres
    save_checkpoint(GraspCVAE(dlr, TINY), tmp_path / "run" / "model.pt")
    box = trimesh.creation.box(extents=(0.05, 0.06, 0.12))
    box.apply_translation(OFFSET)
    box.export(tmp_path / "metres.stl")
    box.apply_scale(1000.0)
    box.export(tmp_path / "millimetres.stl")
    generate = ("generate", "--checkpoint", str(tmp_path / "run"), "-n", "4", "--seed", "1")
    assert _main(*generate, "--object", str(tmp_path / "millimetres.stl"), "--out", str(tmp_path / "no.npz")) == 1
    assert "--units mm" in capsys.readouterr().err and not (tmp_path / "no.npz").exists()
    assert _main(*generate, "--object", str(tmp_path / "millimetres.stl"), "--units", "mm",
                 "--out", str(tmp_path / "mm.npz")) == 0
    assert _main(*generate, "--object", str(tmp_path / "metres.stl"), "--out", str(tmp_path / "m.npz")) == 0
    mm, m = np.load(tmp_path / "mm.npz"), np.load(tmp_path / "m.npz")
    assert np.allclose(mm["origin"], OFFSET, atol=1e-5) and np.allclose(mm["t"], m["t"], atol=1e-4)
    evaluate = ("sim", "eval", "--grasps", str(tmp_path / "mm.npz"), "--quiet")
    assert _main(*evaluate, "--object", str(tmp_path / "millimetres.stl")) == 1
    assert "--units mm" in capsys.readouterr().err
    assert _main(*evaluate, "--object", str(tmp_path / "millimetres.stl"), "--scale", "0.001") == 0
    out = capsys.readouterr()
    assert "success rate" in out.out and "are these grasps for this object?" not in out.err
    assert _main(*evaluate, "--object", "household/mug_03", "--units", "mm") == 1
    assert "--scale and --units apply to a mesh file; 'household/mug_03' is an object name" in capsys.readouterr().err
