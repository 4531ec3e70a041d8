"""Where the runs execute: a local process pool, or an existing Dask cluster.

Both take plain top-level functions and picklable tasks (hil.matrix.runner) and give
futures that call back when done; nothing else of the executor shows in the
results. Dask workers must have this project installed (the same checkout and
dependencies): the tasks name its functions, not its code.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Protocol


class Future(Protocol):
    def result(self) -> Any: ...

    def add_done_callback(self, fn: Callable[[Any], None]) -> None: ...

    def cancel(self) -> Any: ...


class Executor(Protocol):
    description: str

    def submit(self, fn: Callable[[Any], Any], task: Any) -> Future: ...

    def close(self) -> None: ...


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class PoolExecutor:
    """`workers` local processes, started by a fork server (no threads or open
    files of the caller leak into them) and reused for every task. They ignore
    SIGINT: a Ctrl-C reaches the whole process group, and only the caller acts on
    it (it stops taking results and shuts the pool down)."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"--workers must be >= 1, got {workers}")
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["hil.matrix.runner"])
        self._pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=_ignore_sigint
        )
        self.description = f"process pool, {workers} worker(s)"

    def submit(self, fn: Callable[[Any], Any], task: Any) -> Future:
        return self._pool.submit(fn, task)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """A client of the Dask scheduler at `address` (e.g. tcp://10.0.0.5:8786)."""

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - a pinned dependency
            raise ValueError(f"--dask needs the distributed package: {exc}") from None
        try:
            self._client = Client(address, set_as_default=False, timeout=10)
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--dask {address}: cannot reach the scheduler: {exc}") from None
        n = len(self._client.scheduler_info().get("workers", {}))
        self.description = f"Dask scheduler {address}, {n} worker(s)"

    def submit(self, fn: Callable[[Any], Any], task: Any) -> Future:
        return self._client.submit(fn, task, pure=False)  # type: ignore[no-any-return]

    def close(self) -> None:
        """Closing the client releases every task it still wanted."""
        self._client.close()


# For `dask worker`: its profiler thread takes CPU from a pure-Python run.
WORKER_ENV = "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False"


def make_executor(workers: int | None, dask: str | None) -> Executor:
    if dask:
        return DaskExecutor(dask)
    return PoolExecutor(workers or default_workers())


@contextlib.contextmanager
def local_cluster(n_workers: int) -> Iterator[str]:
    """A Dask cluster of `n_workers` single-threaded worker processes on this machine,
    every server (scheduler, workers, nannies, HTTP) on loopback and a free port;
    yields the scheduler's address and shuts everything down on exit. For tests and
    benchmarks; a real cluster is `dask scheduler` and `dask worker ADDRESS`. The
    workers' statistical profiler (a thread sampling the stack every 10 ms, CPU a
    pure-Python run would use) is off, as WORKER_ENV sets it for a real worker."""
    import dask.config
    from distributed import LocalCluster

    with (
        dask.config.set({"distributed.worker.profile.enabled": False}),
        LocalCluster(
            host="127.0.0.1",
            scheduler_port=0,
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.ERROR,
        ) as cluster,
    ):
        yield cluster.scheduler_address
