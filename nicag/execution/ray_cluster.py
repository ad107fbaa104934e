"""The Ray backend: tasks on a Ray cluster, or on a Ray instance started on this machine.

Ray runs a task again when its worker process dies (`max_retries`); an exception the task
raises itself is not retried, as a seeded task would only raise it again.
"""

from __future__ import annotations

import os
import threading
from collections import deque
from concurrent.futures import Future

from nicag.errors import InputError, WorkerLostError
from nicag.execution.local import Channel, describe_task

INSTALL_HINT = 'pip install -e ".[ray]" in a clone of nicag, or pip install "ray>=2.9,<3"'


def import_ray():
    """The ray module, or an InputError that says how to install it."""
    try:
        import ray
    except ImportError:
        raise InputError(f"the ray backend needs Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


def check_reachable(address: str | None, timeout: float = 5.0) -> None:
    """An InputError now when a HOST:PORT cluster address does not answer: ray.init would
    wait minutes for it. ("auto" and None are left to Ray, which says at once.)"""
    if address is None or address == "auto" or address.startswith("ray://"):
        return
    import socket

    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise InputError(f"Ray cluster address {address!r}: expected 'auto' or HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise InputError(f"no Ray cluster answers at {address!r} ({exc.strerror or type(exc).__name__}); start one "
                         f"with `ray start --head` there, or check the address") from None


_initialized = False


def _call(initializer, initargs, function, *args):
    """function(*args) in a Ray worker, after the backend's initializer (once per worker)."""
    global _initialized
    if initializer is not None and not _initialized:
        initializer(*initargs)
        _initialized = True
    return function(*args)


class RayBackend:
    """Tasks on Ray (see nicag.execution.make_backend). On entry it joins a running Ray
    (one this process started, or the cluster at config.address) or starts a local
    instance with `workers` CPUs; on exit it stops only an instance it started."""

    name = "ray"

    def __init__(self, config, workers=None, initializer=None, initargs=()):
        self.config = config
        self.workers = workers
        self.initializer, self.initargs = initializer, tuple(initargs)
        self.parallel = workers or 1
        self._owns = False
        self._running: dict = {}  # ObjectRef: the Future handed out, for tasks on Ray
        self._waiting: deque = deque()  # (Future, function, args) not yet handed to Ray
        self._lock = threading.RLock()
        self._ray = None

    def __enter__(self):
        ray = import_ray()
        if not ray.is_initialized():
            options = dict(include_dashboard=False, logging_level="WARNING", configure_logging=True)
            if self.config.address is not None:
                try:
                    ray.init(address=self.config.address, **options)
                except (ConnectionError, RuntimeError, ValueError) as exc:
                    raise InputError(f"could not join the Ray cluster at {self.config.address!r}: "
                                     f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
            else:
                ray.init(num_cpus=self.workers or os.cpu_count() or 1, **options)
            self._owns = True
        cpus = float(ray.cluster_resources().get("CPU", 1.0))
        if cpus < self.config.cpus_per_task:
            self._leave(ray)
            raise InputError(f"cpus_per_task {self.config.cpus_per_task} is more than the Ray cluster's {cpus:g} CPUs")
        self.parallel = self.workers or max(1, int(cpus // self.config.cpus_per_task))
        self._remote = ray.remote(_call).options(num_cpus=self.config.cpus_per_task,
                                                 max_retries=self.config.retries, retry_exceptions=False)
        self._ray = ray
        return self

    def __exit__(self, kind, exc, traceback):
        self.close(abort=exc is not None)
        return False

    def close(self, abort: bool = False) -> None:
        """Wait for the running tasks (abort: cancel them) and leave Ray."""
        ray = self._ray
        if ray is None:
            return
        if abort:
            with self._lock:
                waiting, self._waiting = list(self._waiting), deque()
            for outer, _, _ in waiting:
                outer.cancel()
            for ref in list(self._running):
                ray.cancel(ref, force=True)
        else:
            while True:  # wait for every task, those still waiting here included
                with self._lock:
                    pending = [f for f in list(self._running.values()) + [w[0] for w in self._waiting] if not f.done()]
                if not pending:
                    break
                pending[0].exception()
        with self._lock:
            self._running.clear()
            self._ray = None
        self._leave(ray)

    def _leave(self, ray) -> None:
        if self._owns:
            ray.shutdown()
            self._owns = False

    def submit(self, function, *args) -> Future:
        """function(*args) as a Ray task (function importable by the workers: a module's).

        At most `parallel` tasks are on Ray at once, as a pool has at most its workers
        busy: the others wait here, in submission order."""
        if self._ray is None:
            raise RuntimeError("the backend is not open: use it in a `with` block")
        outer = Future()
        with self._lock:
            self._waiting.append((outer, function, args))
        self._start_waiting()
        return outer

    def _start_waiting(self) -> None:
        while True:
            with self._lock:
                if not self._waiting or len(self._running) >= self.parallel or self._ray is None:
                    return
                outer, function, args = self._waiting.popleft()
                if outer.cancelled():
                    continue
                ref = self._remote.remote(self.initializer, self.initargs, function, *args)
                self._running[ref] = outer
            self._watch(ref, outer, describe_task(function, args))

    def _watch(self, ref, outer: Future, what: str) -> None:
        def settle(done: Future) -> None:
            with self._lock:
                self._running.pop(ref, None)
            if not outer.cancelled():
                if done.cancelled():
                    outer.cancel()
                elif done.exception() is None:
                    outer.set_result(done.result())
                else:
                    outer.set_exception(_unwrapped(done.exception(), what, self.config.retries))
            self._start_waiting()

        def cancel(future: Future) -> None:
            if future.cancelled() and ref in self._running and self._ray is not None:
                self._ray.cancel(ref, force=True)

        outer.add_done_callback(cancel)
        ref.future().add_done_callback(settle)

    def channel(self, callback) -> Channel:
        """A progress channel to `callback`: a Ray queue actor that reserves no CPU."""
        from ray.util.queue import Empty, Queue

        queue = Queue(actor_options={"num_cpus": 0})
        return Channel(callback, queue, Empty, close=lambda: queue.shutdown())


def _unwrapped(error: BaseException, what: str, retries: int) -> BaseException:
    """The task's own exception as it raised it; a worker lost past its retries as WorkerLostError."""
    import ray.exceptions as rex

    if isinstance(error, (rex.WorkerCrashedError, rex.NodeDiedError, rex.OutOfMemoryError)):
        return WorkerLostError(f"a Ray worker died {retries + 1} times running {what} (killed, or out of memory?): "
                               f"{type(error).__name__}")
    if isinstance(error, rex.RayTaskError):
        cause = getattr(error, "cause", None)
        if isinstance(cause, BaseException):
            return cause
    return error
