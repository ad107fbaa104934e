"""The Ray backend: tasks on a Ray cluster, or on a Ray instance started on this machine.

Ray runs a task again when its worker process dies (`max_retries`); an exception the task
raises itself is not retried, as a seeded task would only raise it again.
"""

from __future__ import annotations

import os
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
        self._running: dict = {}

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
        ray = getattr(self, "_ray", None)
        if ray is None:
            return
        for ref, future in list(self._running.items()):
            if abort:
                ray.cancel(ref, force=True)
            elif not future.done():
                future.exception()  # waits; the caller already has the outcome
        self._running.clear()
        self._leave(ray)
        self._ray = None

    def _leave(self, ray) -> None:
        if self._owns:
            ray.shutdown()
            self._owns = False

    def submit(self, function, *args) -> Future:
        """function(*args) as a Ray task (function importable by the workers: a module's)."""
        if getattr(self, "_ray", None) is None:
            raise RuntimeError("the backend is not open: use it in a `with` block")
        ref = self._remote.remote(self.initializer, self.initargs, function, *args)
        inner = ref.future()
        outer = Future()
        self._running[ref] = outer
        what = describe_task(function, args)

        def settle(done: Future) -> None:
            self._running.pop(ref, None)
            if outer.cancelled():
                return
            error = done.exception() if not done.cancelled() else None
            if done.cancelled():
                outer.cancel()
            elif error is None:
                outer.set_result(done.result())
            else:
                outer.set_exception(_unwrapped(error, what, self.config.retries))

        def cancel(future: Future) -> None:
            if future.cancelled() and ref in self._running:
                self._ray.cancel(ref, force=True)

        outer.add_done_callback(cancel)
        inner.add_done_callback(settle)
        return outer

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
