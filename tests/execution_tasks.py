"""Tasks the execution tests hand to worker processes (importable by them, as tasks must be)."""

from __future__ import annotations

import os
from pathlib import Path


def square_with_progress(x: int, sender=None) -> tuple[int, int]:
    if sender is not None:
        sender.put(x)
    return x, x * x


def dies_on_first_try(x: int, marker: str) -> tuple[int, int]:
    """Kill the worker process the first time item x runs; the next run returns x squared."""
    flag = Path(marker) / f"ran_{x}"
    if not flag.exists():
        flag.write_text(str(os.getpid()))
        os._exit(17)
    return x, x * x


def always_dies(x: int) -> int:
    os._exit(17)


def raises(x: int) -> int:
    raise ValueError(f"bad item {x}")


def make_dies_once(obj, marker):
    """A copy of GraspObject obj whose first unpickling in another process kills that
    process (as the OOM killer would), before its task can start."""
    copy = DiesOnceObject.__new__(DiesOnceObject)
    copy.__dict__.update(obj.__dict__)
    copy.__dict__.update(_marker=str(marker), _home=os.getpid())
    return copy


from nicag.objects import GraspObject  # noqa: E402 - the class the copies are


class DiesOnceObject(GraspObject):
    def __setstate__(self, state):
        self.__dict__.update(state)
        flag = Path(state["_marker"])
        if os.getpid() != state["_home"] and not flag.exists():
            flag.write_text(str(os.getpid()))
            os._exit(17)


def sleep_span(seconds: float) -> tuple[float, float]:
    """(start, end) wall-clock times of a sleep, to see which tasks ran at once."""
    import time

    start = time.time()
    time.sleep(seconds)
    return start, time.time()
