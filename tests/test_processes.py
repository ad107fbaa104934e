"""Processes that stop: workers, their manager and the resource tracker end when the
parent dies by any signal, and SIGTERM stops `nicag data make` as Ctrl-C does. Checked in
the process table, not only by exit codes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import trimesh

from nicag.data.storage import open_dataset, validate_dataset


def _stat(pid: int) -> tuple[int, str] | None:
    """(parent pid, state) of a process, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()
    return int(fields[1]), fields[0]


def descendants(root: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (stat := _stat(int(entry.name))) is not None:
            children.setdefault(stat[0], []).append(int(entry.name))
    found, todo = set(), [root]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def alive(pids) -> set[int]:
    return {p for p in pids if (stat := _stat(p)) is not None and stat[1] != "Z"}


def wait_gone(pids, seconds: float = 15.0) -> set[int]:
    deadline = time.time() + seconds
    while alive(pids) and time.time() < deadline:
        time.sleep(0.1)
    return alive(pids)


def kill_all(pids) -> None:
    for pid in alive(pids):
        os.kill(pid, signal.SIGKILL)


POOL_SCRIPT = textwrap.dedent('''
    import multiprocessing, sys, time
    from nicag.processes import watched_manager, worker_pool

    def work(k):
        while True:  # busy, as synthesis is
            sum(range(10000))

    if __name__ == "__main__":
        context = multiprocessing.get_context("spawn")
        manager = watched_manager(context)
        queue = manager.Queue()
        with worker_pool(2, context) as pool:
            futures = [pool.submit(work, k) for k in range(2)]
            print("started", flush=True)
            time.sleep(120)
''')


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_a_pool_ends_with_its_parent(tmp_path, sig):
    script = tmp_path / "pool.py"
    script.write_text(POOL_SCRIPT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    children = set()
    try:
        assert parent.stdout.readline().strip() == "started"
        deadline = time.time() + 30
        while len(children) < 4 and time.time() < deadline:  # two workers, the manager, the tracker
            children = descendants(parent.pid)
            time.sleep(0.1)
        assert len(children) >= 4, children
        os.kill(parent.pid, sig)
        parent.wait(10)
        assert wait_gone(children) == set(), "processes left behind"
    finally:
        parent.kill()
        kill_all(children)


def _meshes(folder: Path) -> Path:
    folder.mkdir()
    trimesh.creation.icosphere(3, radius=0.025).export(folder / "ball.stl")
    trimesh.creation.capsule(height=0.06, radius=0.022).export(folder / "pill.stl")
    trimesh.creation.cylinder(radius=0.025, height=0.09).export(folder / "rod.stl")
    trimesh.creation.box((0.05, 0.06, 0.07)).export(folder / "box.stl")
    return folder


def _recorded(folder: Path) -> int:
    try:
        return len(json.loads((folder / "manifest.json").read_text()).get("experiences", []))
    except (OSError, ValueError):
        return 0


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_data_make_leaves_no_process_behind(tmp_path, sig):
    out = tmp_path / "data"
    args = [sys.executable, "-m", "nicag.cli.main", "data", "make", "--hand", "dlr_hit2", "--objects", "folder",
            "--objects-path", str(_meshes(tmp_path / "meshes")), "--synthesizer", "sample_and_close",
            "--objects-limit", "4", "--grasps", "20", "--min-grasps", "1", "--workers", "2", "--out", str(out)]
    process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    children = set()
    try:
        deadline = time.time() + 180
        # workers at work (two, the manager and the tracker) and the manifest written
        while time.time() < deadline and process.poll() is None:
            children |= descendants(process.pid)
            if len(children) >= 4 and (out / "manifest.json").is_file():
                break
            time.sleep(0.1)
        assert process.poll() is None, "the run ended before it could be stopped"
        children |= descendants(process.pid)
        os.kill(process.pid, sig)
        code = process.wait(30)
        assert wait_gone(children) == set(), "processes left behind"
        if sig == signal.SIGTERM:
            assert code == 143 and "nicag: terminated" in process.stderr.read()
            dataset = open_dataset(out)  # what was finished is committed and sound
            assert not dataset.complete and len(dataset) == _recorded(out)
            assert all("no experiences" in problem for problem in validate_dataset(out))
    finally:
        process.kill()
        kill_all(children)
