"""One job holds a folder: an exclusive OS lock on `DIR/.nicag.lock` for as long as a job
writes DIR.

The lock is flock(2) on that file, and the file says who holds it (pid, host, command line,
start time) as JSON. A second job on a held folder is refused naming the holder
(FolderInUseError) before it does anything else. The kernel releases a flock when its
holder ends, however it ends, so a lock file that can be locked but still names a holder
was left by a process that died (SIGKILL, a crash, a lost node): it is taken over, and that
is said. On release the file is removed again, with the folder when the lock made it and
nothing else was put in it. Within one process the lock is re-entrant: a job that runs
another job on the same folder shares its hold.
"""

from __future__ import annotations

import datetime
import fcntl
import functools
import inspect
import json
import os
import shlex
import socket
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from nicag.errors import FolderInUseError, JobError

LOCK_FILE = ".nicag.lock"
_OPEN_TRIES = 20  # a holder may remove the file (or the folder) just as it is opened
_READ_WAIT = 1.0  # seconds a refused job waits for a new holder to finish writing its record
_LOOK_TRIES = 5  # tries of the lock 20 ms apart: lock_holder holds it shared for a moment to look
_COMMAND_SHOWN = 200  # characters of the holder's command line a message shows


@dataclass
class _Hold:
    fd: int | None  # None: the file system cannot lock, the job runs unlocked
    path: Path
    made: list[Path] = field(default_factory=list)  # folders made for the hold, innermost first
    depth: int = 1
    pid: int = field(default_factory=os.getpid)


_holds: dict[tuple[int, int], _Hold] = {}  # (st_dev, st_ino) of a held folder -> its hold
_holds_guard = threading.Lock()


def folder_contents(folder: str | Path) -> list[Path]:
    """The entries of `folder`, its lock file left out (what a job's checks of "empty" see)."""
    return [p for p in Path(folder).iterdir() if p.name != LOCK_FILE]


def lock_holder(folder: str | Path) -> dict | None:
    """The record of the process that holds `folder` now, or None when none does."""
    path = Path(folder) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read_record(fd, wait=_READ_WAIT) or {}
        return None
    finally:
        os.close(fd)


@contextmanager
def hold_folder(folder: str | Path, say: Callable[[str], None] | None = None):
    """Hold `folder` for the block: made first when missing, then locked; FolderInUseError
    (one line naming the holder) when another process holds it. `say` gets the line that
    says a dead holder's lock was taken over (default: stderr)."""
    folder = Path(folder)
    say = say or _to_stderr
    made = _make_folder(folder)
    key = _folder_key(folder)
    with _holds_guard:
        hold = _holds.get(key)
        if hold is not None and hold.pid == os.getpid():
            hold.depth += 1
        else:
            hold = None
    if hold is None:
        try:
            hold = _acquire(folder, made, say)
        except BaseException:
            _remove_made(made)
            raise
        key = _folder_key(folder)  # the folder may have been made again while trying
        with _holds_guard:
            _holds[key] = hold
    try:
        yield folder
    finally:
        _release(key, hold)


def holds_folder(folder_arg: str, report_arg: str | None = None):
    """Decorate a job function so that it runs holding the folder given as its argument
    `folder_arg` (hold_folder); a takeover is said through its argument `report_arg`."""

    def decorate(function):
        signature = inspect.signature(function)

        @functools.wraps(function)
        def holding(*args, **kwargs):
            bound = signature.bind(*args, **kwargs)
            bound.apply_defaults()
            say = bound.arguments.get(report_arg) if report_arg else None
            with hold_folder(bound.arguments[folder_arg], say=say):
                return function(*args, **kwargs)

        return holding

    return decorate


# ---- taking and giving back ----------------------------------------------------------------------
def _acquire(folder: Path, made: list[Path], say) -> _Hold:
    path = folder / LOCK_FILE
    for _ in range(_OPEN_TRIES):
        made += _make_folder(folder)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except FileNotFoundError:  # the folder was removed by a holder ending just now
            continue
        except OSError as exc:
            raise _named(exc, f"cannot make the lock file {LOCK_FILE} in folder {folder}") from None
        try:
            _lock_now(fd)
        except BlockingIOError:
            record = _read_record(fd, wait=_READ_WAIT)
            os.close(fd)
            raise FolderInUseError(_refusal(folder, record), record) from None
        except OSError as exc:  # a file system without flock: run, and say it is unguarded
            os.close(fd)
            say(f"{folder}: cannot be locked on this file system ({exc.strerror or exc}); "
                "nothing stops another job from writing it at the same time")
            return _Hold(None, path, made)
        if not _same_file(fd, path):  # its holder removed it as we opened it: open the new one
            os.close(fd)
            continue
        left = _read_record(fd)
        data = (json.dumps(_own_record()) + "\n").encode()
        os.pwrite(fd, data, 0)
        os.ftruncate(fd, len(data))
        if left is not None:
            say(f"{folder}: took over the lock left by {_describe(left)}, which ended without giving it back")
        return _Hold(fd, path, made)
    raise JobError(f"{folder}: its lock file kept changing while it was taken; try again")


def _lock_now(fd: int) -> None:
    """flock(fd) exclusively without waiting for a holder (BlockingIOError while one holds
    it); a moment's shared lock taken by lock_holder to look is waited out."""
    for attempt in range(_LOOK_TRIES):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if attempt == _LOOK_TRIES - 1:
                raise
            time.sleep(0.02)


def _release(key, hold: _Hold) -> None:
    with _holds_guard:
        hold.depth -= 1
        if hold.depth:
            return
        if _holds.get(key) is hold:
            del _holds[key]
    if hold.fd is not None:
        try:
            if _same_file(hold.fd, hold.path):  # not a file another job made after this folder was emptied
                hold.path.unlink(missing_ok=True)
        finally:
            os.close(hold.fd)  # the lock goes with the last descriptor
    _remove_made(hold.made)


def _make_folder(folder: Path) -> list[Path]:
    """Make `folder` and its missing parents; returns those made, innermost first."""
    missing = []
    for path in (folder, *folder.parents):
        if path.exists():
            if not path.is_dir():
                raise JobError(f"{path} is a file, not a folder")
            break
        missing.append(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise JobError(f"{folder} is a file, not a folder") from None
    except OSError as exc:
        raise _named(exc, f"cannot make folder {folder}") from None
    return missing


def _remove_made(made: list[Path]) -> None:
    for path in made:
        try:
            path.rmdir()  # only when empty: what a job put in it stays
        except OSError:
            return


def _folder_key(folder: Path) -> tuple[int, int]:
    info = folder.stat()
    return info.st_dev, info.st_ino


def _same_file(fd: int, path: Path) -> bool:
    try:
        there = path.stat()
    except OSError:
        return False
    here = os.fstat(fd)
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)


def _named(exc: OSError, what: str) -> OSError:
    error = type(exc)(f"{what}: {exc.strerror or exc}")
    error.errno = exc.errno
    return error


# ---- the record in the lock file --------------------------------------------------------------
def _own_record() -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(), "command": _command_line(),
            "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}


def _command_line() -> str:
    """This process's command as typed: `nicag run --out x`, `python -m nicag.cli.main ...`."""
    argv = list(sys.argv)
    if not argv or argv[0] in ("", "-c") or argv[0].endswith(".py"):
        argv = list(getattr(sys, "orig_argv", None) or [sys.executable, *argv])
    if argv:
        argv[0] = os.path.basename(argv[0])
    return shlex.join(argv)


def _read_record(fd: int, wait: float = 0.0) -> dict | None:
    """The holder's record from the lock file (None: empty or unreadable). A holder that
    has only just taken the lock may not have written it yet: wait up to `wait` seconds."""
    deadline = time.monotonic() + wait
    while True:
        try:
            text = os.pread(fd, 1 << 16, 0).decode("utf-8", "replace")
            record = json.loads(text) if text.strip() else None
        except (OSError, ValueError):
            record = None
        if isinstance(record, dict) or time.monotonic() >= deadline:
            return record if isinstance(record, dict) else None
        time.sleep(0.02)


def _describe(record: dict | None) -> str:
    if not record:
        return "a process that has not said who it is"
    parts = [f"pid {record.get('pid', '?')}"]
    host = record.get("host")
    if host and host != socket.gethostname():
        parts.append(f"on {host}")
    details = []
    if record.get("command"):
        command = " ".join(str(record["command"]).split())  # one line, however it was typed
        details.append(f"`{command if len(command) <= _COMMAND_SHOWN else command[:_COMMAND_SHOWN - 3] + '...'}`")
    if record.get("started"):
        details.append(f"started {record['started']}")
    return " ".join(parts) + (f" ({', '.join(details)})" if details else "")


def _refusal(folder: Path, record: dict | None) -> str:
    return (f"{folder}: in use by another job, {_describe(record)}; wait for it to end or stop it, "
            "then run again")


def _to_stderr(message: str) -> None:
    print(f"nicag: {message}", file=sys.stderr)

