"""The dataset on disk: exact round trips, lazy reading, and problems named with their file."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from test_data_helpers import fake_experience
from nicag.cli.main import main
from nicag.data.errors import DatasetError
from nicag.data.experience import GraspExperience
from nicag.data.importer import import_folder, import_grasps
from nicag.data.storage import (FORMAT_NAME, FORMAT_VERSION, new_manifest, open_dataset, read_experience,
                                validate_dataset, write_experience, write_manifest)
from nicag.errors import InputError
from nicag.grasp import Grasp


def make_dataset_dir(path, hand, experiences, points=64):
    manifest = new_manifest(hand, "test", {"test": True}, {}, points)
    for e in experiences:
        file = f"objects/{e.name.replace('/', '__')}.npz"
        digest, size = write_experience(path / file, e)
        manifest["experiences"].append({"name": e.name, "file": file, "sha256": digest, "bytes": size, "grasps": len(e)})
    manifest["order"] = [e.name for e in experiences][::-1]
    manifest["complete"] = True
    write_manifest(path, manifest)
    return path


def test_experience_round_trip_is_bit_identical(dlr, tmp_path):
    e = fake_experience(dlr, m=33)
    write_experience(tmp_path / "e.npz", e)
    back = read_experience(tmp_path / "e.npz", dof=dlr.spec.dof)
    assert back.name == e.name and back.seed == e.seed and back.density == e.density
    for key in ("t", "q", "theta"):
        a, b = getattr(e.grasps, key), getattr(back.grasps, key)
        assert a.dtype == b.dtype == torch.float64 and torch.equal(a, b)
    assert np.array_equal(back.points, e.points) and back.points.dtype == np.float32
    assert np.array_equal(back.split, e.split)
    assert back.metrics.keys() == e.metrics.keys()
    assert all(np.array_equal(back.metrics[k], e.metrics[k]) for k in e.metrics)
    assert np.array_equal(back.mesh_vertices, e.mesh_vertices) and np.array_equal(back.mesh_faces, e.mesh_faces)


def test_the_same_experience_written_twice_gives_the_same_bytes(dlr, tmp_path, monkeypatch):
    # a remade dataset is checked against its manifest's sha256s: no time may enter the bytes
    import time as time_module

    e = fake_experience(dlr, m=9)
    first = write_experience(tmp_path / "a.npz", e)
    real_time = time_module.time
    monkeypatch.setattr(time_module, "time", lambda: real_time() + 3 * 86400)  # three days later
    second = write_experience(tmp_path / "b.npz", e)
    assert first == second and (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with np.load(tmp_path / "b.npz") as plain:  # numpy's own reader takes it as an .npz
        assert np.array_equal(plain["theta"], e.grasps.theta.numpy()) and plain["points"].dtype == np.float32


def test_dataset_reads_lazily_in_stream_order(dlr, tmp_path):
    experiences = [fake_experience(dlr, f"test/o{k}", seed=k) for k in range(3)]
    make_dataset_dir(tmp_path, dlr, experiences)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["format"] == FORMAT_NAME and manifest["version"] == FORMAT_VERSION
    assert manifest["hand"]["dof"] == 20 and len(manifest["hand"]["couplings"]) == 5
    dataset = open_dataset(tmp_path)
    assert dataset.order == ["test/o2", "test/o1", "test/o0"] and len(dataset) == 3
    assert validate_dataset(tmp_path) == []
    stream = dataset.stream()
    assert stream.order == dataset.order
    assert torch.equal(dataset.experience("test/o1").grasps.theta, experiences[1].grasps.theta)
    assert len(stream.phase(0).train()) == len(experiences[2].indices("train"))


def corrupt(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def test_corrupt_truncated_and_missing_files_are_named(dlr, tmp_path):
    experiences = [fake_experience(dlr, f"test/o{k}", seed=k) for k in range(3)]
    make_dataset_dir(tmp_path, dlr, experiences)
    files = sorted((tmp_path / "objects").glob("*.npz"))
    corrupt(files[0])
    files[1].write_bytes(files[1].read_bytes()[:200])
    files[2].unlink()
    problems = validate_dataset(tmp_path)
    text = "\n".join(problems)
    assert f"{files[0]}: bad checksum" in text
    assert f"{files[1]}: bad checksum" in text and f"{files[1]}: not a readable .npz" in text
    assert f"{files[2]}: missing" in text
    dataset = open_dataset(tmp_path)
    for k, name in enumerate(("test/o0", "test/o1", "test/o2")):
        with pytest.raises(DatasetError, match=str(files[k].name)):
            dataset.experience(name)
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        read_experience(files[1])


def test_wrong_dof_nan_and_broken_couplings_are_reported(dlr, tmp_path):
    good = fake_experience(dlr, "test/good")
    wide = fake_experience(dlr, "test/wide")
    wide = GraspExperience(wide.name, wide.points, Grasp(wide.grasps.t, wide.grasps.q, torch.zeros(len(wide), 16, dtype=torch.float64)),
                           wide.split, seed=wide.seed)
    nan = fake_experience(dlr, "test/nan")
    nan.points[3, 1] = np.nan
    broken = fake_experience(dlr, "test/broken")
    theta = broken.grasps.theta.clone()
    theta[:4, dlr.spec.index("index_j3")] += 0.1
    broken.grasps = Grasp(broken.grasps.t, broken.grasps.q, theta)
    make_dataset_dir(tmp_path, dlr, [good, wide, nan, broken])
    text = "\n".join(validate_dataset(tmp_path))
    assert "test__wide.npz: theta has shape (20, 16): joint angles for a hand of dof 20" in text
    assert "test__nan.npz: points contains NaN or inf" in text
    assert "test__broken.npz: coupling index_j3 <- index_j2 violated in 4 grasps" in text
    assert "test__good.npz" not in text
    with pytest.raises(DatasetError, match="coupling"):
        open_dataset(tmp_path).experience("test/broken")


def test_manifest_problems(dlr, tmp_path):
    assert "no such dataset folder" in validate_dataset(tmp_path / "nothing")[0]
    assert "manifest.json: missing" in validate_dataset(tmp_path)[0]
    (tmp_path / "manifest.json").write_text("{not json")
    assert "not valid JSON" in validate_dataset(tmp_path)[0]
    (tmp_path / "manifest.json").write_text(json.dumps({"format": FORMAT_NAME, "version": FORMAT_VERSION + 1}))
    assert "format version" in validate_dataset(tmp_path)[0]


def test_cli_validate_and_info(dlr, tmp_path, capsys):
    make_dataset_dir(tmp_path, dlr, [fake_experience(dlr, f"test/o{k}", seed=k) for k in range(2)])
    assert main(["data", "validate", str(tmp_path)]) == 0
    assert main(["data", "info", str(tmp_path)]) == 0
    assert "test/o1" in capsys.readouterr().out
    corrupt(sorted((tmp_path / "objects").glob("*.npz"))[0])
    assert main(["data", "validate", str(tmp_path)]) == 1
    assert "test__o0.npz: bad checksum" in capsys.readouterr().out


def test_import_grasps_from_a_mesh_and_arrays(dlr, tmp_path):
    mesh = trimesh.creation.box((0.05, 0.06, 0.07))
    mesh.apply_translation((0.2, 0.0, 0.1))
    mesh.export(tmp_path / "brick.stl")
    e = fake_experience(dlr, m=10)
    t = e.grasps.t.numpy() + (0.2, 0.0, 0.1)  # grasps in the mesh file's frame
    out = tmp_path / "data"
    dataset = import_grasps(out, dlr, tmp_path / "brick.stl", t, e.grasps.q.numpy(), e.grasps.theta.numpy(), name="mine/brick")
    back = dataset.experience("mine/brick")
    assert np.allclose(back.grasps.t.numpy(), e.grasps.t.numpy(), atol=1e-9)  # centred with the object
    assert np.allclose(back.grasps.q.numpy(), e.grasps.q.numpy()) and len(back.points) == 1024
    assert validate_dataset(out) == []
    theta = e.grasps.theta.numpy().copy()
    theta[:, dlr.spec.index("ring_j3")] = 0.0
    with pytest.raises(InputError, match="couplings"):
        import_grasps(out, dlr, tmp_path / "brick.stl", t, e.grasps.q.numpy(), theta, name="mine/other")
    fixed = import_grasps(out, dlr, tmp_path / "brick.stl", t, e.grasps.q.numpy(), theta, name="mine/other", fix_couplings=True)
    assert fixed.order == ["mine/brick", "mine/other"] and validate_dataset(out) == []
    with pytest.raises(DatasetError, match="already holds"):
        import_grasps(out, dlr, tmp_path / "brick.stl", t, e.grasps.q.numpy(), e.grasps.theta.numpy(), name="mine/brick")
    with pytest.raises(InputError, match=r"theta must have shape \(M, 20\)"):
        import_grasps(tmp_path / "d2", dlr, tmp_path / "brick.stl", t, e.grasps.q.numpy(), theta[:, :15])


def test_import_folder_and_cli(dlr, tmp_path):
    folder = tmp_path / "paper"
    folder.mkdir()
    for k in range(2):
        trimesh.creation.icosphere(2, radius=0.03 + 0.01 * k).export(folder / f"ball{k}.obj")
        e = fake_experience(dlr, m=8, seed=k)
        np.savez(folder / f"ball{k}.npz", t=e.grasps.t.numpy(), q=e.grasps.q.numpy(), theta=e.grasps.theta.numpy(),
                 quality=np.linspace(0, 1, 8))
    dataset = import_folder(tmp_path / "a", "dlr_hit2", folder)
    assert dataset.order == ["paper/ball0", "paper/ball1"]
    assert np.array_equal(dataset.experience("paper/ball1").metrics["quality"], np.linspace(0, 1, 8))
    assert main(["data", "import", str(folder), "--hand", "dlr_hit2", "--out", str(tmp_path / "b"), "--points", "128"]) == 0
    assert open_dataset(tmp_path / "b").points == 128 and validate_dataset(tmp_path / "b") == []


def test_a_grasp_object_is_imported_in_its_own_frame(dlr, tmp_path):
    from nicag.objects import as_object

    mesh = trimesh.creation.box((0.05, 0.06, 0.07))
    mesh.apply_translation((0.3, 0.1, 0.0))
    obj = as_object(mesh, name="brick", center=True)  # its frame: centred, origin recorded
    e = fake_experience(dlr, m=6)
    dataset = import_grasps(tmp_path / "d", dlr, obj, e.grasps.t, e.grasps.q, e.grasps.theta)
    back = dataset.experience("brick")
    assert torch.equal(back.grasps.t, e.grasps.t) and np.array_equal(back.mesh_vertices, obj.mesh.vertices)
    assert dataset.entry("brick")["origin"] == [0.0, 0.0, 0.0]
