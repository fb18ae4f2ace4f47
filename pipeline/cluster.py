"""Where runs execute: in this process (``sync``) or on Dask (local, an address, SLURM or PBS).

Each executor maps a function over tasks and yields batches of ``(index, result, error)`` as they
finish, so the single writer in the driver can store runs as soon as they complete. Workers are processes
with one thread each; the numba kernels are compiled once per worker by a plugin before any run
(a restarted worker compiles again), not inside every task.
"""

import contextlib
import logging
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from pipeline.settings import ClusterConfig

log = logging.getLogger(__name__)

#: what an executor yields per task: its index, its result or None, and the error it raised
Outcome = tuple[int, Any, BaseException | None]


def warm_up(models: Sequence[str] = ("boucwen",)) -> None:
    """Compile (or load from numba's cache) the kernels of ``models`` before any run needs them."""
    import numpy as np

    from pipeline.models import get_model

    u = np.zeros(16)
    for name in models:
        m = get_model(name)
        m.cost(np.ones((1, m.n_params)), u, np.arange(16.0), 0.004)


class SyncExecutor:
    """Runs every task in order in this process; for tests and debugging."""

    dashboard_link = None

    def map_batches(self, fn: Callable, items: Sequence[tuple[int, Any]]) -> Iterator[list[Outcome]]:
        for index, item in items:
            try:
                yield [(index, fn(item), None)]
            except Exception as err:  # a failed run is recorded, the sweep goes on
                yield [(index, None, err)]


class DaskExecutor:
    """Submits every task to a ``distributed.Client`` and yields them as they complete."""

    def __init__(self, client):
        self.client = client
        self.dashboard_link = client.dashboard_link

    def map_batches(self, fn: Callable, items: Sequence[tuple[int, Any]]) -> Iterator[list[Outcome]]:
        from distributed import as_completed

        # explicit keys: identical-looking arguments must never be merged into one task
        futures = {}
        for index, item in items:
            fut = self.client.submit(fn, item, key=f"run-{index}-{getattr(item, 'key', index)}", pure=False)
            futures[fut] = index
        # batches(): whatever has finished since the last batch, so the writer keeps up in bulk
        for batch in as_completed(futures).batches():
            outcomes = []
            for fut in batch:
                index = futures.pop(fut)
                try:
                    outcomes.append((index, fut.result(), None))
                except Exception as err:
                    outcomes.append((index, None, err))
                fut.release()
            yield outcomes


def _warmup_plugin(models: Sequence[str]):
    from distributed.diagnostics.plugin import WorkerPlugin

    class Warmup(WorkerPlugin):
        name = "pipeline-warmup"

        def setup(self, worker):  # runs on every worker, including ones started later
            warm_up(models)

    return Warmup()


def jobqueue_cluster(cfg: ClusterConfig, scheduler_options: dict | None = None):
    """A dask-jobqueue cluster object (not yet scaled) for ``slurm`` or ``pbs``; its scheduler runs
    here and must be reachable from the compute nodes (``scheduler_options`` to choose where)."""
    import dask_jobqueue

    cls = {"slurm": dask_jobqueue.SLURMCluster, "pbs": dask_jobqueue.PBSCluster}[cfg.kind]
    kwargs: dict[str, Any] = {
        "cores": cfg.threads_per_worker,
        "processes": 1,
        "memory": cfg.memory,
        "walltime": cfg.walltime,
        "job_extra_directives": list(cfg.job_extra_directives),
        # the same interpreter and environment on the compute nodes as here
        "python": sys.executable,
    }
    if scheduler_options:
        kwargs["scheduler_options"] = scheduler_options
    if cfg.queue:
        kwargs["queue"] = cfg.queue
    if cfg.account:
        kwargs["account"] = cfg.account
    return cls(**kwargs)


@contextlib.contextmanager
def executor(
    cfg: ClusterConfig, models: Sequence[str] = ("boucwen",)
) -> Iterator[SyncExecutor | DaskExecutor]:
    """The executor ``cfg`` asks for, its workers' kernels for ``models`` compiled; a Dask cluster
    it starts is closed on exit."""
    if cfg.kind == "sync":
        warm_up(models)
        yield SyncExecutor()
        return
    from distributed import Client, LocalCluster

    # the scheduler's routine INFO lines would bury the progress bar and the results
    logging.getLogger("distributed").setLevel(logging.WARNING)
    cluster = None
    if cfg.kind == "local":
        # numba and BLAS each think they own the machine: one thread per worker process
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        cluster = LocalCluster(
            n_workers=cfg.n_workers,
            threads_per_worker=cfg.threads_per_worker,
            processes=True,
            dashboard_address=":0",
        )
        client = Client(cluster)
    elif cfg.kind == "address":
        client = Client(cfg.address, timeout="30s")
    else:
        cluster = jobqueue_cluster(cfg)
        cluster.scale(jobs=cfg.n_workers)
        client = Client(cluster)
    try:
        client.register_plugin(_warmup_plugin(tuple(models)))
        with contextlib.suppress(Exception):  # older schedulers cannot forward logs
            client.forward_logging()
        yield DaskExecutor(client)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
