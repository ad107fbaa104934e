"""One job per folder: a command that writes a run or dataset folder records what made it
in `job.json`, and a later command continues that folder only if it is the same job.

    job.json   command, inputs (each a path and its sha256), options, code (nicag version,
               git commit where known), argv and the time it started

The same job continues ("resuming at ..."); anything else is refused with the difference
named and the flag that starts over. A folder nicag did not make, or one inside another
job's folder, is never written into. While a job runs it holds its folder
(nicag.folder_lock); the lock file it keeps there is no part of the folder's contents.
"""

from __future__ import annotations

import datetime
import json
import shutil
import subprocess
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from nicag.errors import JobError
from nicag.folder_lock import LOCK_FILE, folder_contents

JOB_FILE = "job.json"
FORMAT = "nicag-job"
# files that mark a folder as some job's output even without a job.json (a dataset made
# by `nicag data import`, or before job records existed)
MARKERS = {"manifest.json": "a nicag dataset"}


def input_record(path: str | Path, sha256: str) -> dict:
    """An entry of Job.inputs: the input's absolute path and the digest of its contents."""
    return {"path": str(Path(path).resolve()), "sha256": sha256}


def code_version() -> dict:
    """The code that runs a job: nicag's version and, in a git checkout, its commit."""
    from nicag import __version__

    return {"nicag": __version__, "commit": _git_commit()}


def _git_commit() -> str | None:
    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return None
    try:
        done = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if done.returncode != 0:
        return None
    return done.stdout.strip() or None


@dataclass(frozen=True)
class Job:
    """What a folder's output is made from. Two jobs are the same when command, inputs,
    options and nicag version agree (the git commit and argv are recorded, not compared)."""

    command: str  # e.g. "nicag train"
    inputs: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    options: Mapping[str, Any] = field(default_factory=dict)

    def record(self) -> dict:
        """The contents of job.json for this job, started now."""
        return {"format": FORMAT, "command": self.command, "inputs": _plain(self.inputs),
                "options": _plain(self.options), "code": code_version(), "argv": list(sys.argv),
                "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}

    def differences(self, record: Mapping[str, Any]) -> list[str]:
        """How a recorded job differs from this one, one phrase per difference."""
        out = []
        if record.get("command") != self.command:
            out.append(f"command {record.get('command')!r}, now {self.command!r}")
        for group in ("inputs", "options"):
            out.extend(_differing(record.get(group) or {}, _plain(getattr(self, group)),
                                  "" if group == "options" else "input "))
        version = (record.get("code") or {}).get("nicag")
        if version != code_version()["nicag"]:
            out.append(f"nicag version {version}, now {code_version()['nicag']}")
        return out


def _differing(old: Mapping, new: Mapping, prefix: str) -> list[str]:
    # a nested option (the training loop's fields) is named down to the field that differs
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        if isinstance(a, Mapping) and isinstance(b, Mapping) and "sha256" not in a:
            out.extend(_differing(a, b, f"{prefix}{key}."))
        else:
            out.append(f"{prefix}{key}: {_show(a)}, now {_show(b)}")
    return out


def _plain(value):
    return json.loads(json.dumps(value, default=str))


def _show(value) -> str:
    if value is None:
        return "none"
    if isinstance(value, Mapping) and set(value) == {"path", "sha256"}:
        return f"{value['path']} (sha256 {str(value['sha256'])[:12]}...)"
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 80 else text[:77] + "..."


def read_job(folder: str | Path) -> dict | None:
    """The job recorded in `folder`, or None when it has none."""
    path = Path(folder) / JOB_FILE
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise JobError(f"{path}: unreadable job record ({exc}); move the folder away to start over") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise JobError(f"{path}: not a nicag job record")
    return record


@dataclass
class Claim:
    """A folder claimed for a job: `resuming` when it already holds this job's output."""

    folder: Path
    job: Job
    resuming: bool

    @contextmanager
    def writing(self):
        """Record the job (when new) and yield; a failure that leaves nothing but the record
        removes the folder again, so a failed start leaves no empty folder behind."""
        created = not self.folder.exists()
        if not self.resuming:
            from nicag.io import write_text_atomic

            write_text_atomic(self.folder / JOB_FILE, json.dumps(self.job.record(), indent=1) + "\n")
        try:
            yield self
        except BaseException:
            if not self.resuming and _holds_only_the_record(self.folder):
                shutil.rmtree(self.folder) if created else (self.folder / JOB_FILE).unlink(missing_ok=True)
            raise


def _holds_only_the_record(folder: Path) -> bool:
    return all(p.name in (JOB_FILE, LOCK_FILE) or p.is_dir() or p.stat().st_size == 0 for p in folder.rglob("*"))


def _empty(folder: Path) -> None:
    """Delete what `folder` holds, but not the lock of the job that empties it."""
    for entry in folder_contents(folder):
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


def claim_folder(folder: str | Path, job: Job, restart: bool = False, restart_flag: str = "--restart",
                 adopt: Callable[[Path], bool] | None = None) -> Claim:
    """Check that `folder` may hold `job`'s output; nothing is written yet (see Claim.writing).

    A missing or empty folder is new. One holding the same job resumes. One holding another
    job of the same command is refused naming the differences; with `restart`, one holding
    a job of the same command is deleted and started over. Anything else (another command's output, a folder nicag did not
    make, a folder inside another job's) is refused. `adopt(folder)` may accept a folder
    made before job records existed (it checks the job its own way, or raises).
    """
    folder = Path(folder)
    for parent in folder.resolve().parents:
        if (parent / JOB_FILE).is_file() or any((parent / m).is_file() for m in MARKERS):
            raise JobError(f"{folder} is inside {parent}, the output of another job; choose a folder outside it")
    if folder.exists() and not folder.is_dir():
        raise JobError(f"{folder} is a file, not a folder")
    record = read_job(folder)
    if record is None:
        if not folder.exists() or not folder_contents(folder):
            return Claim(folder, job, resuming=False)
        if adopt is not None and adopt(folder):
            from nicag.io import write_text_atomic

            write_text_atomic(folder / JOB_FILE, json.dumps(job.record(), indent=1) + "\n")
            return Claim(folder, job, resuming=True)
        what = next((text for marker, text in MARKERS.items() if (folder / marker).is_file()), None)
        raise JobError(f"{folder}: exists and is not the output of `{job.command}`"
                       f"{' (it is ' + what + ')' if what else ''}; choose an empty or new folder")
    if record.get("command") != job.command:
        raise JobError(f"{folder}: holds the output of `{record.get('command')}`, not of `{job.command}`; "
                       "choose another folder")
    if restart:
        _empty(folder)
        return Claim(folder, job, resuming=False)
    differences = job.differences(record)
    if not differences:
        return Claim(folder, job, resuming=True)
    raise JobError(f"{folder}: holds another `{job.command}` job ({'; '.join(differences)}); run it with the same "
                   f"inputs and options to continue it, or give {restart_flag} to delete it and start over")
