"""Worker processes that end with their parent, whatever ends the parent.

A pool's workers, its manager and the resource tracker outlive a parent killed by
SIGKILL or SIGTERM: nothing tells them. `die_with_parent(pid)`, run first in each
worker, asks Linux to kill the worker when its parent dies (PR_SET_PDEATHSIG) and, for
other systems and as a second guard, watches the parent's pid from a thread.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager

POLL_SECONDS = 0.5
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """End this process as soon as process `parent` (the one that started it) is gone."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    threading.Thread(target=_watch, args=(parent,), name="nicag-parent-watch", daemon=True).start()


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(POLL_SECONDS)
    os._exit(1)


def watched_manager(context):
    """A started multiprocessing manager (for queues to workers) that ends with this process."""
    from multiprocessing.managers import SyncManager

    manager = SyncManager(ctx=context)
    manager.start(die_with_parent, (os.getpid(),))
    return manager


def stop_pool(pool, timeout: float = 5.0) -> None:
    """Stop a ProcessPoolExecutor now: running work is abandoned, its processes ended.

    For an interrupted run: shutdown(wait=True) would wait for every running task.
    """
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    deadline = time.monotonic() + timeout
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()


def _start_worker(parent: int, initializer, initargs) -> None:
    die_with_parent(parent)
    if initializer is not None:
        initializer(*initargs)


def new_pool(workers: int, context, initializer=None, initargs=()):
    """A ProcessPoolExecutor whose workers end with this process (die_with_parent)."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_start_worker,
                               initargs=(os.getpid(), initializer, tuple(initargs)))


@contextmanager
def worker_pool(workers: int, context, initializer=None, initargs=()):
    """A ProcessPoolExecutor whose workers end with this process, and which an exception
    (Ctrl-C, SIGTERM as nicag.cli.main raises it) stops at once instead of waiting for
    the running tasks."""
    pool = new_pool(workers, context, initializer, initargs)
    try:
        yield pool
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)
