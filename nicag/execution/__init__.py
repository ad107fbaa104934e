"""Where parallel work runs: local processes (the default) or a Ray cluster.

Work that splits naturally (the objects of `nicag data make`, chunks of grasps to
simulate, the cells of `nicag bench`, the objects `nicag run` judges) is handed to a
backend as pure, seeded tasks, so a result depends neither on the backend nor on the
number of workers. Both backends give `concurrent.futures.Future` objects, and both run a
task again when its worker process dies (killed, out of memory): `retries` times, then a
WorkerLostError names the task. The caller commits results, in its own order, so a task
run twice is never counted twice.

    with make_backend("ray", workers=4) as backend:
        futures = [backend.submit(work, item) for item in items]

Ray is an optional dependency (`pip install -e ".[ray]"`), imported only when asked for.
"""

from __future__ import annotations

from dataclasses import dataclass

from nicag.errors import InputError

BACKENDS = ("local", "ray")
DEFAULT_RETRIES = 2


@dataclass(frozen=True)
class ExecutionConfig:
    """backend: "local" (processes on this machine) or "ray". address: the Ray cluster to
    join ("auto", "HOST:PORT"; None starts a local Ray instance). cpus_per_task: CPUs Ray
    reserves for each task. retries: runs more of a task whose worker died."""

    backend: str = "local"
    address: str | None = None
    cpus_per_task: float = 1.0
    retries: int = DEFAULT_RETRIES

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise InputError(f"unknown backend {self.backend!r}; backends: {', '.join(BACKENDS)}")
        if self.address is not None and (not isinstance(self.address, str) or not self.address.strip()):
            raise InputError(f"address must be 'auto' or HOST:PORT, got {self.address!r}")
        if self.address is not None and self.backend != "ray":
            raise InputError("address is a Ray cluster's: give it with backend 'ray'")
        if (isinstance(self.cpus_per_task, bool) or not isinstance(self.cpus_per_task, (int, float))
                or not self.cpus_per_task > 0):
            raise InputError(f"cpus_per_task must be a positive number, got {self.cpus_per_task!r}")
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) or self.retries < 0:
            raise InputError(f"retries must be a non-negative integer, got {self.retries!r}")


def execution_config(spec=None) -> ExecutionConfig:
    """An ExecutionConfig from None (local), a backend name or an ExecutionConfig."""
    if spec is None:
        return ExecutionConfig()
    if isinstance(spec, ExecutionConfig):
        return spec
    if isinstance(spec, str):
        return ExecutionConfig(backend=spec)
    raise InputError(f"backend must be a name ({', '.join(BACKENDS)}) or an ExecutionConfig, got {spec!r}")


def available_config(spec=None) -> ExecutionConfig:
    """execution_config(spec), after checking the backend can run here (Ray installed, a
    cluster address answering): for commands to refuse before they write anything."""
    config = execution_config(spec)
    if config.backend == "ray":
        from nicag.execution.ray_cluster import check_reachable, import_ray

        import_ray()
        check_reachable(config.address)
    return config


def make_backend(spec=None, workers: int | None = None, initializer=None, initargs=()):
    """A backend (a context manager) for `spec` (see execution_config).

    workers: local processes (None: every core; 1 runs each task in this process as it is
    submitted), or with Ray the tasks kept in flight (None: the cluster's CPUs divided by
    cpus_per_task). initializer(*initargs) runs once in every worker before its first task.
    """
    config = execution_config(spec)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    if config.backend == "ray":
        from nicag.execution.ray_cluster import RayBackend

        return RayBackend(config, workers, initializer, tuple(initargs))
    from nicag.execution.local import LocalBackend

    return LocalBackend(config, workers, initializer, tuple(initargs))


def set_single_thread() -> None:
    """A worker initializer: one torch thread, as each worker has one core to itself."""
    import torch

    torch.set_num_threads(1)


__all__ = ["BACKENDS", "ExecutionConfig", "available_config", "execution_config", "make_backend", "set_single_thread"]
