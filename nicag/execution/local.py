"""The local backend: worker processes on this machine, or this process for one worker.

Workers are spawned (no state forked from the parent), end with the parent
(nicag.processes), and when one dies the pool is replaced and every task it was running is
submitted again. Tasks are submitted again from one thread of the backend's own, which
lives as long as the backend: a worker is started by the thread that submits to its pool,
and Linux ends a worker whose starting thread ends (the parent-death signal follows that
thread), so the short-lived thread that reports a broken pool must not start the new one's.
"""

from __future__ import annotations

import os
import queue
import struct
import threading
from concurrent.futures import Future, InvalidStateError
from dataclasses import dataclass, field

from nicag.errors import WorkerLostError


def describe_task(function, args) -> str:
    """A short name for a task in messages: the function and its first argument."""
    name = getattr(function, "__qualname__", repr(function))
    first = getattr(args[0], "name", None) if args else None
    return f"{name}({first!r})" if isinstance(first, str) else name


def _settle(outer: Future, inner: Future) -> None:
    """Hand inner's outcome to outer unless outer was cancelled meanwhile."""
    try:
        error = inner.exception()
        if error is None:
            outer.set_result(inner.result())
        else:
            outer.set_exception(error)
    except InvalidStateError:
        pass


def done_future(function, args) -> Future:
    """A Future holding function(*args), run now in this process."""
    future = Future()
    try:
        future.set_result(function(*args))
    except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
        future.set_exception(exc)
    return future


class DirectSender:
    """A progress sender for tasks run in this process: each item goes straight to the callback."""

    def __init__(self, callback):
        self.callback = callback

    def put(self, item) -> None:
        self.callback(item)


class Channel:
    """Progress from tasks to this process: tasks call `sender.put(item)`; `pump()` hands
    what has arrived to the callback, here, in the caller's thread."""

    def __init__(self, callback, queue=None, empty=Exception, close=None):
        self.callback = callback
        self.queue = queue
        self.sender = queue if queue is not None else DirectSender(callback)
        self._empty = empty
        self._close = close

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        """Deliver what is left and release the queue."""
        self.pump()
        if self._close is not None:
            self._close()
            self._close = None

    def pump(self) -> None:
        if self.queue is None:
            return
        while True:
            try:
                item = self.queue.get_nowait()
            except self._empty:
                return
            self.callback(item)


@dataclass
class _Attempt:
    function: object
    args: tuple
    outer: Future
    id: int = 0
    tries: int = 0  # runs lost with a worker this task was running in
    requeued: int = 0  # runs lost with a pool that broke before this task started
    launch: int = 0  # which submission of the task is under way (reports name it)
    inner: Future | None = field(default=None, repr=False)


# in a worker: the pipe on which each task says which process runs it, before it starts
_reports = None
# one report: attempt id, launch, worker pid. A pipe write of at most PIPE_BUF bytes is
# atomic, so workers share the pipe without a lock: a lock (as multiprocessing's queues
# hold while writing) would stay held forever by a worker killed while writing, and every
# later report would wait for it
_REPORT = struct.Struct("<qqq")


def _start_tracked_worker(reports, initializer, initargs) -> None:
    global _reports
    _reports = reports
    if initializer is not None:
        initializer(*initargs)


def _tracked(attempt_id: int, launch: int, function, *args):
    # one write: the report is in the pipe even if the task then kills the process
    _reports.send_bytes(_REPORT.pack(attempt_id, launch, os.getpid()))
    return function(*args)


class LocalBackend:
    """Processes on this machine (see nicag.execution.make_backend).

    When a worker dies the pool breaks and every task in it fails. The backend knows which
    worker each task started in, so only a task that was running in the dead worker is
    charged a try; the others, and those still waiting, are submitted again to a new pool.
    """

    name = "local"

    def __init__(self, config, workers=None, initializer=None, initargs=()):
        self.config = config
        self.workers = int(workers or max(1, os.cpu_count() or 1))
        self.parallel = self.workers
        self.initializer, self.initargs = initializer, tuple(initargs)
        self._pool = None
        self._manager = None
        self._lock = threading.RLock()
        self._closing = False
        self._next_id = 0
        # (attempt id, launch): worker pid, for tasks started in a worker. The launch tells a
        # report of this submission from a late one of an earlier submission, which a worker
        # of a breaking pool can still pick up and start after its future has failed
        self._started: dict[tuple[int, int], int] = {}

    # -- the context -----------------------------------------------------------------------------
    def __enter__(self):
        if self.workers > 1:
            import multiprocessing

            self._context = multiprocessing.get_context("spawn")
            self._report_reader, self._reports = self._context.Pipe(duplex=False)
            self._pool = self._new_pool()
            self._relaunches = queue.SimpleQueue()
            self._relauncher = threading.Thread(target=self._relaunch_loop, name="nicag-relaunch", daemon=True)
            self._relauncher.start()
        elif self.initializer is not None:
            self._restore = _ThreadState()
            self.initializer(*self.initargs)
        return self

    def __exit__(self, kind, exc, traceback):
        self.close(abort=exc is not None)
        return False

    def close(self, abort: bool = False) -> None:
        """Wait for the running tasks (abort: end them now) and stop the workers."""
        from nicag.processes import stop_pool

        self._closing = True
        pool, self._pool = self._pool, None
        if pool is not None:
            if abort:
                stop_pool(pool)
            else:
                pool.shutdown(wait=True)
        if getattr(self, "_relauncher", None) is not None:
            self._relaunches.put(None)
            self._relauncher.join()
            self._relauncher = None
        with self._lock:  # late callbacks of broken pools read no closed pipe
            for end in (getattr(self, "_report_reader", None), getattr(self, "_reports", None)):
                if end is not None:
                    end.close()
            self._report_reader = self._reports = None
        if self._manager is not None:
            self._manager.shutdown()
            self._manager = None
        if getattr(self, "_restore", None) is not None:
            self._restore.restore()
            self._restore = None

    def _new_pool(self):
        from nicag.processes import new_pool

        return new_pool(self.workers, self._context, _start_tracked_worker,
                        (self._reports, self.initializer, self.initargs))

    # -- tasks -------------------------------------------------------------------------------------
    def submit(self, function, *args) -> Future:
        """function(*args) in a worker (picklable, importable by a spawned process)."""
        if self._pool is None and not self._closing and self.workers == 1:
            return done_future(function, args)
        if self._pool is None:
            raise RuntimeError("the backend is not open: use it in a `with` block")
        with self._lock:
            self._next_id += 1
            attempt = _Attempt(function, tuple(args), Future(), self._next_id)
        attempt.outer.add_done_callback(lambda outer: outer.cancelled() and attempt.inner and attempt.inner.cancel())
        self._launch(attempt)
        return attempt.outer

    def _launch(self, attempt: _Attempt) -> None:
        from concurrent.futures.process import BrokenProcessPool

        with self._lock:
            attempt.launch += 1
            pool = self._pool
            try:
                attempt.inner = pool.submit(_tracked, attempt.id, attempt.launch, attempt.function, *attempt.args)
            except BrokenProcessPool:  # it broke before this task reached it
                pool = self._replace(pool)
                attempt.inner = pool.submit(_tracked, attempt.id, attempt.launch, attempt.function, *attempt.args)
        attempt.inner.add_done_callback(lambda inner: self._finished(attempt, pool, inner))

    def _finished(self, attempt: _Attempt, pool, inner: Future) -> None:
        from concurrent.futures.process import BrokenProcessPool

        if inner.cancelled():
            attempt.outer.cancel()
            return
        lost = isinstance(inner.exception(), BrokenProcessPool)
        with self._lock:
            self._read_reports()
            pid = self._started.pop((attempt.id, attempt.launch), None)
            for key in [k for k in self._started if k[0] == attempt.id and k[1] < attempt.launch]:
                del self._started[key]  # late reports of its earlier submissions
            if not lost or self._closing or attempt.outer.cancelled():
                _settle(attempt.outer, inner)
                return
            if pid is not None and _died(pool, pid):
                attempt.tries += 1
            else:
                attempt.requeued += 1
            if attempt.tries > self.config.retries or attempt.requeued > self.config.retries + 1:
                try:
                    attempt.outer.set_exception(WorkerLostError(
                        f"a worker process died running {describe_task(attempt.function, attempt.args)} "
                        f"({attempt.tries + attempt.requeued} times; killed, out of memory, or started from a main "
                        "module that worker processes cannot import, such as stdin?); "
                        "what was committed is kept: run again, or with fewer workers"))
                except InvalidStateError:
                    pass
                return
            self._replace(pool)
        self._relaunches.put(attempt)  # submitted by the relaunch thread, which outlives this one

    def _relaunch_loop(self) -> None:
        while (attempt := self._relaunches.get()) is not None:
            try:
                self._launch(attempt)
            except Exception as exc:  # noqa: BLE001 - the backend closed meanwhile, or a new pool failed
                try:
                    attempt.outer.set_exception(WorkerLostError(
                        f"a worker process died running {describe_task(attempt.function, attempt.args)} and it "
                        f"could not be submitted again: {exc}"))
                except InvalidStateError:
                    pass

    def _read_reports(self) -> None:
        reader = getattr(self, "_report_reader", None)
        while reader is not None and reader.poll():
            attempt_id, launch, pid = _REPORT.unpack(reader.recv_bytes())
            self._started[(attempt_id, launch)] = pid

    def _replace(self, broken):
        """The pool in use, a new one if `broken` is still it (called with the lock held).

        The broken pool is left to its own thread, which ends its processes: shutting it
        down from here would forget which of them died."""
        if self._pool is broken and not self._closing:
            self._pool = self._new_pool()
        return self._pool

    def channel(self, callback) -> Channel:
        """A progress channel to `callback` (see Channel)."""
        if self._pool is None:
            return Channel(callback)
        import queue

        from nicag.processes import watched_manager

        with self._lock:
            if self._manager is None:
                self._manager = watched_manager(self._context)
        return Channel(callback, self._manager.Queue(), queue.Empty)


def _died(pool, pid: int) -> bool:
    """Whether worker `pid` of a broken pool has ended (its other workers are still alive
    while the pool fails its futures). A worker's sentinel is closed as it exits, a moment
    before `is_alive()` can tell, and it is what told the pool: ask the sentinel."""
    from multiprocessing.connection import wait

    processes = getattr(pool, "_processes", None) or {}
    process = next((p for p in processes.values() if p.pid == pid), None)
    return process is None or bool(wait([process.sentinel], timeout=0))


class _ThreadState:
    """torch's thread count, put back after one-worker tasks ran in this process."""

    def __init__(self):
        import torch

        self.threads = torch.get_num_threads()

    def restore(self) -> None:
        import torch

        torch.set_num_threads(self.threads)
