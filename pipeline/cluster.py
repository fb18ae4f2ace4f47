"""Where tasks execute: in this process (``sync``) or on Dask (local, an address, SLURM or PBS).

An executor maps a function over tasks and yields ``(index, result, error)`` as each finishes. A
task here is a block of runs that writes its own results into the store, so what comes back is a
few numbers, never run data. Workers are processes with one thread each; the numba kernels are
compiled once per worker by a plugin before any task (a restarted worker compiles again).

A cluster is checked before the sweep creates anything: an address must answer as a Dask scheduler
within :data:`CONNECT_TIMEOUT` seconds, and at least one worker must join within
``cluster.worker_timeout``; either failure is one line (:class:`ClusterError`).
"""

import asyncio
import concurrent.futures
import contextlib
import logging
import os
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from pipeline.settings import ClusterConfig

log = logging.getLogger(__name__)

#: what an executor yields per task: its index, its result or None, and the error it raised
Outcome = tuple[int, Any, BaseException | None]

#: seconds an address has to answer as a Dask scheduler
CONNECT_TIMEOUT = 10.0
#: tasks in flight per worker: enough that no worker waits for the driver, few enough that the
#: scheduler and the driver hold a bounded number whatever the size of the sweep
TASKS_IN_FLIGHT_PER_WORKER = 4


class ClusterError(RuntimeError):
    """The cluster cannot run the sweep (no scheduler, no workers); nothing was written."""


def warm_up(models: Sequence[str] = ("boucwen",)) -> None:
    """Compile (or load from numba's cache) the kernels of ``models`` before any run needs them."""
    import numpy as np

    from pipeline.de import differential_evolution
    from pipeline.models import get_model
    from pipeline.sweep import run_block  # noqa: F401  (the task's module, imported once here)

    u = np.zeros(16)
    for name in models:
        m = get_model(name)
        m.cost(np.ones((1, m.n_params)), u, np.arange(16.0), 0.004)
    # the compiled DE loop (its draws and generation step), for every strategy a sweep may use
    for strategy in ("rand1bin", "best1bin", "jde"):
        differential_evolution(
            lambda pop: pop[:, 0] ** 2,
            np.zeros(2),
            np.ones(2),
            pop_size=4,
            generations=2,
            rng=0,
            strategy=strategy,
        )


class SyncExecutor:
    """Runs every task in order in this process; for tests and debugging."""

    dashboard_link = None
    n_workers = 1

    def map(self, fn: Callable, tasks: Iterable[tuple]) -> Iterator[Outcome]:
        for index, args in enumerate(tasks):
            try:
                result = fn(*args)
            except Exception as err:  # a failed task is recorded, the sweep goes on
                yield index, None, err
            else:
                yield index, result, None


class DaskExecutor:
    """Submits tasks to a ``distributed.Client``, a bounded number at a time, and yields them as
    they complete."""

    def __init__(self, client, n_workers: int):
        self.client = client
        self.n_workers = n_workers
        self.dashboard_link = client.dashboard_link
        self._submitted = 0

    def map(self, fn: Callable, tasks: Iterable[tuple]) -> Iterator[Outcome]:
        from distributed import as_completed

        pending = iter(enumerate(tasks))
        futures = {}
        # results come back with the completion, in batches, not one request per task
        done = as_completed(with_results=True, raise_errors=False)

        def submit_next() -> None:
            item = next(pending, None)
            if item is None:
                return
            index, args = item
            self._submitted += 1
            # explicit keys: identical-looking arguments must never be merged into one task
            fut = self.client.submit(fn, *args, key=f"{fn.__name__}-{self._submitted}", pure=False)
            futures[fut] = index
            done.add(fut)

        try:
            for _ in range(TASKS_IN_FLIGHT_PER_WORKER * max(self.n_workers, 1)):
                submit_next()
            for fut, result in done:
                index = futures.pop(fut)
                failed = fut.status == "error"
                fut.release()
                submit_next()
                if failed:  # raise_errors=False gives (type, exception, traceback)
                    yield index, None, result[1] if isinstance(result, tuple) else result
                else:
                    yield index, result, None
        finally:  # interrupted: nothing more should start
            if futures:
                self.client.cancel(list(futures))


def _warmup_plugin(models: Sequence[str]):
    from distributed.diagnostics.plugin import WorkerPlugin

    class Warmup(WorkerPlugin):
        name = "pipeline-warmup"

        def setup(self, worker):  # runs on every worker, including ones started later
            # tasks cancelled at shutdown are routine, not worth a warning per task
            logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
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


def probe_scheduler(address: str, timeout: float = CONNECT_TIMEOUT) -> dict:
    """The identity of the Dask scheduler at ``address``, or :class:`ClusterError` within
    ``timeout`` seconds if nothing there answers as one (nothing listening, or a server that
    accepts the connection but speaks no Dask)."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.core import rpc

    scheme, location = parse_address(address)
    if scheme in ("tcp", "tls"):
        # nothing listening refuses the connection at once, where Dask's rpc would retry it until
        # the timeout: say so now
        try:
            host_port = parse_host_port(location)
        except ValueError as err:
            raise ClusterError(f"cluster.address={address}: {err}; give it as tcp://HOST:PORT") from None
        try:
            socket.create_connection(host_port, timeout=timeout).close()
        except OSError as err:
            raise ClusterError(
                f"no Dask scheduler answers at cluster.address={address} ({type(err).__name__}: "
                f"{err.strerror or err}); start one with `dask scheduler` or fix the address"
            ) from None

    async def ask() -> dict:
        r = rpc(address, timeout=timeout)
        try:
            return await r.identity()
        finally:
            await r.close_rpc()

    def in_thread() -> dict:  # its own event loop, whatever runs in the caller's thread
        return asyncio.run(asyncio.wait_for(ask(), timeout))

    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        try:
            identity = pool.submit(in_thread).result(timeout + 5)
        except Exception as err:
            raise ClusterError(
                f"no Dask scheduler answers at cluster.address={address} within {timeout:g} s "
                f"({type(err).__name__}); start one with `dask scheduler` or fix the address"
            ) from None
    if identity.get("type") != "Scheduler":
        raise ClusterError(f"cluster.address={address} answers but is no Dask scheduler")
    return identity


def wait_for_workers(client, where: str, timeout: float, minimum: int = 1) -> int:
    """The number of workers, once at least ``minimum`` have joined; :class:`ClusterError` after
    ``timeout`` seconds without. Says once that it waits, so that a silent cluster is not mistaken
    for a slow sweep."""
    n = len(client.scheduler_info().get("workers", {}))
    if n >= minimum:
        return n
    log.warning("waiting for workers at %s (cluster.worker_timeout=%g s) ...", where, timeout)
    try:
        client.wait_for_workers(minimum, timeout=timeout)
    except TimeoutError:
        raise ClusterError(
            f"no worker joined the scheduler at {where} within cluster.worker_timeout={timeout:g} s; "
            "start workers with `dask worker ADDRESS`, or raise cluster.worker_timeout"
        ) from None
    return len(client.scheduler_info().get("workers", {}))


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Worker processes started in here ignore Ctrl-C (an ignored signal stays ignored in a child),
    so that Ctrl-C reaches only the driver, which closes them in order instead of every process
    printing its own traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def executor(
    cfg: ClusterConfig, models: Sequence[str] = ("boucwen",)
) -> Iterator[SyncExecutor | DaskExecutor]:
    """The executor ``cfg`` asks for, checked to work and its workers' kernels for ``models``
    compiled; a Dask cluster it starts is closed on exit, also on Ctrl-C."""
    if cfg.kind == "sync":
        warm_up(models)
        yield SyncExecutor()
        return
    from distributed import Client, LocalCluster

    # the scheduler's routine lines (and the nannies' at shutdown) would bury the progress bar
    logging.getLogger("distributed").setLevel(logging.ERROR)
    cluster = client = None
    try:
        if cfg.kind == "local":
            # numba and BLAS each think they own the machine: one thread per worker process
            os.environ.setdefault("OMP_NUM_THREADS", "1")
            # a worker killed at Ctrl-C leaves a semaphore that multiprocessing's resource tracker
            # then removes, with a warning that is no use to anyone
            os.environ["PYTHONWARNINGS"] = ",".join(
                filter(None, [os.environ.get("PYTHONWARNINGS"), "ignore:resource_tracker:UserWarning"])
            )
            with _sigint_ignored():
                cluster = LocalCluster(
                    n_workers=cfg.n_workers,
                    threads_per_worker=cfg.threads_per_worker,
                    processes=True,
                    dashboard_address=":0",
                )
            client = Client(cluster)
            where = "the local cluster"
        elif cfg.kind == "address":
            probe_scheduler(cfg.address)
            client = Client(cfg.address, timeout=CONNECT_TIMEOUT)
            where = cfg.address
        else:
            with _sigint_ignored():
                cluster = jobqueue_cluster(cfg)
                cluster.scale(jobs=cfg.n_workers)
            client = Client(cluster)
            where = f"{cluster.scheduler_address} ({cfg.n_workers} {cfg.kind.upper()} jobs submitted)"
        n_workers = wait_for_workers(client, where, cfg.worker_timeout)
        if cfg.kind in ("local", "slurm", "pbs"):
            n_workers = max(n_workers, cfg.n_workers)  # the rest are on their way
        client.register_plugin(_warmup_plugin(tuple(models)))
        with contextlib.suppress(Exception):  # older schedulers cannot forward logs
            client.forward_logging()
        yield DaskExecutor(client, n_workers)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
