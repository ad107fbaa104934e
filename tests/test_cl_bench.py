"""`nicag bench` on a small imported dataset: files, skipped cells, a killed run resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch
import trimesh

from nicag.cl.bench import run_bench
from nicag.data.importer import import_grasps
from nicag.evaluate import random_wrist_grasps
from nicag.objects import as_object


@pytest.fixture(scope="module")
def stream_data(tmp_path_factory, dlr):
    path = tmp_path_factory.mktemp("bench") / "data"
    shapes = (trimesh.creation.cylinder(radius=0.035, height=0.12), trimesh.creation.box(extents=(0.05, 0.07, 0.1)),
              trimesh.creation.icosphere(radius=0.04))
    for k, mesh in enumerate(shapes):
        obj = as_object(mesh, name=f"shape_{k}", center=True)
        g = random_wrist_grasps(dlr, obj, 25, seed=k)
        import_grasps(path, dlr, obj, g.t.numpy(), g.q.numpy(), g.theta.numpy(), points=128)
    return path


def run(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "nicag.cli.main", *args], capture_output=True, text=True, **kwargs)


def test_bench_writes_matrices_tables_and_figures_and_skips_finished_cells(stream_data, tmp_path):
    out = tmp_path / "bench"
    messages = []
    first = run_bench(stream_data, out, methods=["finetune", "er", "ni-wl-rm-kd"], buffers=[8, 16], epochs=2,
                      progress=False, say=messages.append)
    keys = sorted(r["key"] for r in first["cells"])
    assert keys == ["er_m16_s0_o0", "er_m8_s0_o0", "finetune_m0_s0_o0", "ni-wl-rm-kd_m16_s0_o0", "ni-wl-rm-kd_m8_s0_o0"]
    for name in ("loss_matrices.json", "loss_matrices.csv", "table2.md", "table2.csv", "table3.md", "table3.csv",
                 "average_loss.png", "forgetting.png", "average_loss_rotated.png", "forgetting_rotated.png", "job.json"):
        assert (out / name).is_file(), name
    for result in first["cells"]:
        R = result["R"]["plain"]
        assert len(R) == 3 and all(R[i][j] is not None for i in range(3) for j in range(i + 1))
        assert all(R[i][j] is None for i in range(3) for j in range(i + 1, 3))
        assert result["R"]["rotated"] != R  # the rotated test sets are other numbers
        assert (out / "cells" / result["key"] / "model.pt").is_file()
        assert not (out / "cells" / result["key"] / "checkpoint.pt").exists()
    table = (out / "table2.md").read_text()
    assert "NI-WL-RM-KD" in table and "Fine-tune" in table
    again = run_bench(stream_data, out, methods=["finetune", "er", "ni-wl-rm-kd"], buffers=[8, 16], epochs=2,
                      progress=False, say=messages.append)
    assert any("5 of 5 cells finished before" in m for m in messages)
    assert [r["R"] for r in again["cells"]] == [r["R"] for r in first["cells"]]
    # a later run of one more method adds its cell; the tables keep the earlier ones
    more = run_bench(stream_data, out, methods=["offline"], epochs=2, progress=False)
    assert [r["key"] for r in more["cells"]] == ["offline_m0_s0_o0"]
    table = (out / "table2.md").read_text()
    assert "IID-Offline" in table and "Fine-tune" in table and "NI-WL-RM-KD" in table
    assert len(json.loads((out / "loss_matrices.json").read_text())) == 6
    parallel = run_bench(stream_data, tmp_path / "parallel", methods=["finetune", "ni-wl-rm-kd"], buffers=[8], epochs=2,
                         workers=2, progress=False)
    by_key = {r["key"]: r["R"] for r in first["cells"]}
    assert all(r["R"] == by_key[r["key"]] for r in parallel["cells"])  # the same numbers in worker processes
    refused = run("bench", "--data", str(stream_data), "--out", str(out), "--methods", "finetune", "--epochs", "3",
                  "--quiet")
    assert refused.returncode == 1 and "epochs" in refused.stderr and "Traceback" not in refused.stderr


def test_iid_offline_is_one_joint_model_in_every_row_of_its_matrix(stream_data, tmp_path):
    out = run_bench(stream_data, tmp_path / "bench", methods=["offline"], epochs=2, progress=False)
    (result,) = out["cells"]
    for test in ("plain", "rotated"):
        R = result["R"][test]
        assert R[0][0] == R[1][0] == R[2][0] and R[1][1] == R[2][1] and R[2][2] is not None
        assert result["metrics"][test]["average_forgetting"] is None
    assert result["epochs"][:2] == [0, 0] and result["epochs"][2] > 0  # trained once, when the stream ended
    offline_row = [line for line in (tmp_path / "bench" / "table2.md").read_text().splitlines()
                   if line.startswith("| IID-Offline")][0]
    assert "n/a" in offline_row


@pytest.mark.slow
def test_a_killed_bench_resumes_and_ends_bit_identical(stream_data, tmp_path):
    args = ["bench", "--data", str(stream_data), "--methods", "ni-wl-rm-kd", "--buffers", "8", "--epochs", "4",
            "--quiet"]
    whole = run(*args, "--out", str(tmp_path / "whole"))
    assert whole.returncode == 0, whole.stderr
    cell = tmp_path / "killed" / "cells" / "ni-wl-rm-kd_m8_s0_o0"
    process = subprocess.Popen([sys.executable, "-m", "nicag.cli.main", *args, "--out", str(tmp_path / "killed")],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not (cell / "checkpoint.pt").exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert process.poll() is None, "the bench ended before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert not (cell / "result.json").exists()
    resumed = run(*args, "--out", str(tmp_path / "killed"))
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming at experience" in resumed.stderr
    a = json.loads((tmp_path / "whole" / "cells" / cell.name / "result.json").read_text())
    b = json.loads((cell / "result.json").read_text())
    assert a["R"] == b["R"] and a["table3"] == b["table3"]
    from nicag.model import load_checkpoint

    wa = load_checkpoint(tmp_path / "whole" / "cells" / cell.name / "model.pt").state_dict()
    wb = load_checkpoint(cell / "model.pt").state_dict()
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def test_bench_input_errors_are_one_line(stream_data, tmp_path):
    unknown = run("bench", "--data", str(stream_data), "--out", str(tmp_path / "b"), "--methods", "er-mr", "--quiet")
    assert unknown.returncode == 1 and "er-mr" in unknown.stderr and "Traceback" not in unknown.stderr
    assert not (tmp_path / "b").exists()
    bad_set = run("bench", "--data", str(stream_data), "--out", str(tmp_path / "b"), "--set", "lambda=1")
    assert bad_set.returncode == 2 and "METHOD.PARAM=VALUE" in bad_set.stderr
    wrong_param = run("bench", "--data", str(stream_data), "--out", str(tmp_path / "c"), "--methods", "er",
                      "--set", "er.lambda_replayy=1", "--epochs", "1", "--quiet")
    assert wrong_param.returncode == 1 and "lambda_replayy" in wrong_param.stderr
    missing = run("bench", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "d"), "--quiet")
    assert missing.returncode == 1 and "nowhere" in missing.stderr


def test_simulated_cells_give_the_same_verdicts_in_worker_processes(stream_data, tmp_path):
    import shutil

    from nicag.cl.simulate import simulate_cells
    from nicag.data.storage import open_dataset

    out = tmp_path / "serial"
    cells = run_bench(stream_data, out, methods=["finetune", "er"], buffers=[8], epochs=1, progress=False)["cells"]
    shutil.copytree(out, tmp_path / "parallel")
    dataset = open_dataset(stream_data)
    serial = simulate_cells(dataset, out, cells, unseen=1, n=2, progress=False)
    parallel = simulate_cells(dataset, tmp_path / "parallel", cells, unseen=1, n=2, progress=False,
                              data_dir=stream_data, workers=2)
    assert [r["simulation"] for r in serial] == [r["simulation"] for r in parallel]
    for result in parallel:
        # the stream's 3 objects and one unseen one, each judged as generated and refined
        assert [p["split"] for p in result["simulation"]["per_object"]] == (
            ["seen", "seen_refined"] * 3 + ["unseen", "unseen_refined"])
        assert {"seen", "unseen", "seen_refined", "unseen_refined"} <= set(result["simulation"])
        assert result["simulation"]["seen_refined"]["grasps"] == 3 * 2
        stored = json.loads((tmp_path / "parallel" / "cells" / result["key"] / "result.json").read_text())
        assert stored["simulation"] == result["simulation"]
    again = simulate_cells(dataset, tmp_path / "parallel", parallel, unseen=1, n=2, progress=False)
    assert again == parallel  # nothing left to simulate


def test_a_cell_simulated_before_refinement_gains_only_the_refined_parts(stream_data, tmp_path):
    from nicag.cl.simulate import simulate_cells
    from nicag.data.storage import open_dataset
    from nicag.io import write_text_atomic

    out = tmp_path / "bench"
    cells = run_bench(stream_data, out, methods=["finetune"], buffers=[8], epochs=1, progress=False)["cells"]
    dataset = open_dataset(stream_data)
    full = simulate_cells(dataset, out, cells, unseen=1, n=2, progress=False)[0]["simulation"]
    older = {"seen": full["seen"], "unseen": full["unseen"],
             "per_object": [p for p in full["per_object"] if not p["split"].endswith("refined")]}
    older["seen"] = dict(older["seen"], success_rate=-1.0)  # a marker: kept, not simulated again
    folder = out / "cells" / cells[0]["key"]
    result = json.loads((folder / "result.json").read_text())
    write_text_atomic(folder / "result.json", json.dumps(dict(result, simulation=older)))
    again = simulate_cells(dataset, out, [json.loads((folder / "result.json").read_text())], unseen=1, n=2,
                           progress=False)[0]["simulation"]
    assert again["seen"]["success_rate"] == -1.0
    assert again["seen_refined"] == full["seen_refined"] and again["unseen_refined"] == full["unseen_refined"]
    assert len(again["per_object"]) == len(full["per_object"])


def test_a_step_floor_runs_more_epochs_and_is_part_of_the_job(stream_data, tmp_path):
    out = tmp_path / "floor"
    # one batch an experience: a floor of 3 steps is 3 epochs where --epochs says 1
    (cell,) = run_bench(stream_data, out, methods=["finetune"], epochs=1, batch_size=4096, min_steps=3,
                        progress=False)["cells"]
    assert cell["epochs"] == [3] * len(cell["epochs"])
    again = run("bench", "--data", str(stream_data), "--out", str(out), "--methods", "finetune", "--epochs", "1",
                "--batch-size", "4096", "--quiet")
    assert again.returncode == 1 and "min_steps" in again.stderr and "Traceback" not in again.stderr
    negative = run("bench", "--data", str(stream_data), "--out", str(tmp_path / "neg"), "--min-steps", "-1", "--quiet")
    assert negative.returncode == 1 and "min_steps" in negative.stderr and not (tmp_path / "neg").exists()
