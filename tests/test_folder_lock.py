"""One job holds a folder (nicag.folder_lock): a second process on a held folder is refused
naming the holder, a dead holder's lock is taken over and that is said, and each command
that writes a folder is refused before it does any work."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nicag.cli.main import main
from nicag.errors import FolderInUseError, JobError
from nicag.folder_lock import LOCK_FILE, hold_folder, lock_holder

# holds every folder named on its command line until its stdin is closed
HOLDER = """
import sys
from contextlib import ExitStack
from nicag.folder_lock import hold_folder
with ExitStack() as stack:
    for folder in sys.argv[1:]:
        stack.enter_context(hold_folder(folder))
    print("held", flush=True)
    sys.stdin.read()
"""

# tries to hold the folder: exit 0 having held it, 3 refused (the message on stderr)
SECOND = """
import sys
from nicag.errors import FolderInUseError
from nicag.folder_lock import hold_folder
try:
    with hold_folder(sys.argv[1]):
        print("held")
except FolderInUseError as exc:
    print(exc, file=sys.stderr)
    sys.exit(3)
"""


class Holder:
    """A real process holding folders through the public function."""

    def __init__(self, *folders: Path):
        self.process = subprocess.Popen([sys.executable, "-c", HOLDER, *map(str, folders)], stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.process.stdout.readline()
        assert line == "held\n", self.process.stderr.read()
        self.pid = self.process.pid

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.stdin.close()
            self.process.wait(timeout=30)

    def kill(self) -> None:
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=30)
        self.process.stdin.close()


@pytest.fixture
def holder_of():
    holders = []

    def start(*folders):
        holders.append(Holder(*folders))
        return holders[-1]

    yield start
    for h in holders:
        if h.process.poll() is None:
            h.kill()


def _snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_second_process_on_a_held_folder_is_refused_naming_the_holder(tmp_path, holder_of):
    folder = tmp_path / "run"
    holder = holder_of(folder)
    record = json.loads((folder / LOCK_FILE).read_text())
    assert record["pid"] == holder.pid and record["host"] == os.uname().nodename
    assert record["command"].startswith("python") and "hold_folder" in record["command"]
    assert lock_holder(folder)["pid"] == holder.pid
    before = _snapshot(folder)

    second = subprocess.run([sys.executable, "-c", SECOND, str(folder)], capture_output=True, text=True, timeout=60)
    assert second.returncode == 3 and second.stdout == ""
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1, second.stderr
    assert lines[0].startswith(f"{folder}: in use by another job, pid {holder.pid} (`python")
    assert f"started {record['started']}" in lines[0]
    assert _snapshot(folder) == before  # the refused process wrote nothing

    holder.stop()  # given back on a normal end: the file goes, and the folder the lock made
    assert not folder.exists() and lock_holder(folder) is None
    again = subprocess.run([sys.executable, "-c", SECOND, str(folder)], capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and again.stdout == "held\n" and again.stderr == ""


def test_the_lock_of_a_killed_holder_is_taken_over_and_said(tmp_path, holder_of):
    folder = tmp_path / "data"
    folder.mkdir()
    (folder / "manifest.json").write_text("{}")
    holder = holder_of(folder)
    holder.kill()
    left = json.loads((folder / LOCK_FILE).read_text())
    assert left["pid"] == holder.pid  # SIGKILL left the file; the kernel released the flock
    assert lock_holder(folder) is None

    said = []
    with hold_folder(folder, say=said.append):
        assert len(said) == 1 and said[0].startswith(f"{folder}: took over the lock left by pid {holder.pid} (`python")
        assert "ended without giving it back" in said[0]
        assert json.loads((folder / LOCK_FILE).read_text())["pid"] == os.getpid()
        second = subprocess.run([sys.executable, "-c", SECOND, str(folder)], capture_output=True, text=True,
                                timeout=60)
        assert second.returncode == 3 and f"pid {os.getpid()}" in second.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["manifest.json"]  # the job's files stay, the lock goes


def test_a_takeover_is_said_through_the_commands_report(tmp_path, holder_of, capsys):
    folder = tmp_path / "run"
    holder = holder_of(folder)
    holder.kill()
    # the takeover happens first; the missing dataset is refused after it
    assert main(["train", "--data", str(tmp_path / "no_data"), "--out", str(folder)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2, err
    assert err[0].startswith(f"{folder}: took over the lock left by pid {holder.pid}")
    assert err[1].startswith("nicag: error:") and "no_data" in err[1]
    assert list(folder.iterdir()) == []  # nothing was written, and the stale lock file went with the failed start


def test_the_lock_is_released_on_an_exception_and_is_reentrant_in_one_process(tmp_path):
    folder = tmp_path / "a" / "b" / "run"
    with pytest.raises(RuntimeError, match="boom"):
        with hold_folder(folder):
            with hold_folder(folder):  # a job that runs another job on its folder shares its hold
                assert lock_holder(folder)["pid"] == os.getpid()
            assert lock_holder(folder)["pid"] == os.getpid()  # still held after the inner job ended
            raise RuntimeError("boom")
    assert not (tmp_path / "a").exists()  # the folders it made, empty, are removed again
    with hold_folder(folder):
        (folder / "result.txt").write_text("kept")
    assert [p.name for p in folder.iterdir()] == ["result.txt"]


def test_a_file_is_not_taken_for_a_folder(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("mine")
    with pytest.raises(JobError, match="is a file, not a folder"):
        with hold_folder(path / "run"):
            pass
    with pytest.raises(JobError, match="is a file, not a folder"):
        with hold_folder(path):
            pass
    assert path.read_text() == "mine"


def test_a_restart_empties_the_folder_but_keeps_holding_it(tmp_path):
    from nicag.jobs import Job, claim_folder

    folder = tmp_path / "run"
    job = Job("nicag train", options={"epochs": 1})
    with hold_folder(folder):
        claim = claim_folder(folder, job)
        assert not claim.resuming  # the lock file alone is not someone's output
        with claim.writing():
            (folder / "model.pt").write_bytes(b"weights")
        claim = claim_folder(folder, Job("nicag train", options={"epochs": 2}), restart=True)
        assert not claim.resuming and sorted(p.name for p in folder.iterdir()) == [LOCK_FILE]
        assert lock_holder(folder)["pid"] == os.getpid()
    with hold_folder(folder):
        with pytest.raises(RuntimeError):
            with claim_folder(folder, job).writing():
                raise RuntimeError("a failed start")
    assert not folder.exists()  # it held nothing but the record: removed, lock and all


def test_a_look_at_the_holder_does_not_refuse_a_job_starting_then(tmp_path):
    import fcntl
    import threading

    folder = tmp_path / "run"
    folder.mkdir()
    fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_SH)  # as lock_holder does for a moment
    threading.Timer(0.03, os.close, (fd,)).start()
    with hold_folder(folder):
        assert lock_holder(folder)["pid"] == os.getpid()


def test_a_folder_digest_is_the_same_while_a_job_holds_the_folder(tmp_path):
    from nicag.checksum import folder_digest

    folder = tmp_path / "meshes"
    folder.mkdir()
    (folder / "a.stl").write_bytes(b"solid a")
    free = folder_digest(folder)
    with hold_folder(folder):
        assert folder_digest(folder) == free
        (folder / "b.stl").write_bytes(b"solid b")
        assert folder_digest(folder) != free


# holds the folder with the command line's SIGTERM handling (nicag.cli.main) until stopped
TERMINATED = """
import signal, sys, time
from nicag.cli.main import _on_sigterm
from nicag.folder_lock import hold_folder
signal.signal(signal.SIGTERM, _on_sigterm)
try:
    with hold_folder(sys.argv[1]):
        (__import__("pathlib").Path(sys.argv[1]) / "partial.txt").write_text("a finished part")
        print("held", flush=True)
        time.sleep(60)
except KeyboardInterrupt:
    sys.exit(143)
"""


def test_sigterm_gives_the_lock_back(tmp_path):
    out = tmp_path / "data"
    process = subprocess.Popen([sys.executable, "-c", TERMINATED, str(out)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        assert process.stdout.readline() == "held\n"
        assert lock_holder(out)["pid"] == process.pid
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 143, stderr
    assert lock_holder(out) is None and [p.name for p in out.iterdir()] == ["partial.txt"]


# ---- every command that writes a folder: refused at once, before its inputs are read ----------------------
COMMANDS = {
    "run": lambda tmp, out: ["run", "--objects", "household/no_such_object", "--out", str(out)],
    "run --resume": lambda tmp, out: ["run", "--out", str(out), "--resume"],
    "bench": lambda tmp, out: ["bench", "--data", str(tmp / "no_data"), "--out", str(out)],
    "train": lambda tmp, out: ["train", "--data", str(tmp / "no_data"), "--out", str(out)],
    "data make": lambda tmp, out: ["data", "make", "--hand", "no_such_hand", "--out", str(out)],
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_command_on_a_held_folder_is_refused_before_any_work(command, tmp_path, holder_of, capsys):
    out = tmp_path / "out"
    holder = holder_of(out)
    before = _snapshot(out)
    start = time.perf_counter()
    # the inputs are bad too: the holder is named, not them, so the lock came first
    assert main(COMMANDS[command](tmp_path, out)) == 1
    seconds = time.perf_counter() - start
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err and captured.out == "", err
    assert err.startswith(f"nicag: error: {out}: in use by another job, pid {holder.pid} (`python"), err
    assert seconds < 30, seconds  # the parser's imports, on a busy machine; no synthesis, training or judging
    assert _snapshot(out) == before
