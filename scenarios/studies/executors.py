"""Where a study's runs execute: this process, a local process pool, or a Dask cluster.

An executor maps a picklable module-level function over jobs and yields ``(job, result)`` pairs
in the order the runs finish; a job whose worker raised (or was lost) yields the exception
instead of a result, so the caller records what finished and leaves the rest for ``--resume``.

- ``local``: ``jobs = 1`` runs in this process; more use a process pool with the *spawn* start
  method (a forked child of a process holding CasADi or MuJoCo state is not safe).
- ``dask``: Dask distributed, a ``LocalCluster`` of ``jobs`` single-threaded worker processes,
  or the existing cluster whose scheduler is at ``scheduler`` (``tcp://host:8786``).

Ctrl-C stops this process only (the workers it starts ignore SIGINT): it stops the pool or
closes the cluster without waiting for the runs in flight; every run already returned is kept.
A Dask worker that dies is restarted by its nanny and its run is given to a worker again.

A worker process keeps the controller's compiled problem in memory after its first run
(``mpcc.controller._get_problem``) and loads it from the code cache on disk the first time
(``$MPCC_TESTBED_CACHE`` or ``~/.cache/mpcc-testbed``): on a cluster, point every worker's
``MPCC_TESTBED_CACHE`` at one shared directory (builds are atomic, concurrent builds are safe)
or let each machine build once into its own.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

EXECUTORS = ("local", "dask")


class ExecutorError(RuntimeError):
    """The executor could not start (Dask missing, scheduler unreachable)."""


def run_local(
    fn: Callable[[Any], Any], jobs: Sequence[Any], n_jobs: int = 1
) -> Iterator[tuple[Any, Any]]:
    """``fn`` over ``jobs`` here (``n_jobs = 1``) or in a spawned process pool."""
    if n_jobs <= 1:
        for job in jobs:
            yield job, fn(job)  # an exception here is a bug of this process: let it show
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")  # no fork of a process holding casadi/mujoco state
    pool = ProcessPoolExecutor(max_workers=n_jobs, mp_context=ctx)
    finished = False
    try:
        with _workers_ignore_ctrl_c():  # the workers start at submit
            futures = {pool.submit(fn, job): job for job in jobs}
        for future in as_completed(futures):
            try:
                yield futures[future], future.result()
            except Exception as exc:  # a worker died (BrokenProcessPool) or raised
                yield futures[future], exc
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:  # Ctrl-C or the caller stopped: do not wait for the runs already queued
            processes = list(getattr(pool, "_processes", {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                process.terminate()


def run_dask(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    n_jobs: int = 1,
    scheduler: str | None = None,
) -> Iterator[tuple[Any, Any]]:
    """``fn`` over ``jobs`` on a Dask cluster: a new LocalCluster, or the one at ``scheduler``."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise ExecutorError(
            f"--executor dask needs dask[distributed] (pip install 'dask[distributed]'): {exc}"
        ) from None
    cluster = None
    try:
        if scheduler:
            client = Client(scheduler, timeout="10s")
        else:
            with _workers_ignore_ctrl_c():
                cluster = LocalCluster(
                    n_workers=n_jobs,
                    threads_per_worker=1,  # one run per process: the loop is single-threaded
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            client = Client(cluster)
    except OSError as exc:  # unreachable scheduler, port in use
        if cluster is not None:
            cluster.close()
        raise ExecutorError(f"cannot reach the Dask scheduler {scheduler!r}: {exc}") from None
    try:
        _check_one_thread_per_worker(client)
        futures = {client.submit(fn, job, pure=False): job for job in jobs}
        for future in as_completed(futures):
            try:
                yield futures[future], future.result()
            except Exception as exc:  # KilledWorker, a raised run: not a row
                yield futures[future], exc
    finally:
        if "futures" in locals():
            client.cancel(list(futures))
        _close_dask(client, cluster)


def _quiet_worker_shutdown() -> None:
    """Run on each worker of a cluster we started, just before closing it: a worker whose
    heartbeat meets the scheduler already closed logs a CommClosedError traceback at ERROR
    (dask/distributed#9032; seen at the end of a 600-run study that had finished cleanly).
    Errors during the runs are still logged; only the shutdown is quiet."""
    for name in ("distributed.worker", "distributed.core", "distributed.comm"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _close_dask(client: Any, cluster: Any) -> None:
    """Close the client, then the cluster if we started it (its workers told to be quiet
    first: :func:`_quiet_worker_shutdown`); a remote scheduler's workers are left alone."""
    if cluster is not None:
        with contextlib.suppress(Exception):  # a worker already gone: nothing to quiet
            client.run(_quiet_worker_shutdown)
    client.close()
    if cluster is not None:
        cluster.close()


def _check_one_thread_per_worker(client: Any) -> None:
    """Refuse workers with several threads: two runs in one process would share the
    controller's compiled problem and solver (cached per process), which are not thread-safe."""
    threads = client.nthreads()
    crowded = sorted(addr for addr, n in threads.items() if n > 1)
    if crowded:
        raise ExecutorError(
            f"Dask worker {crowded[0]} runs {threads[crowded[0]]} threads: start the workers with "
            "one thread each (dask worker SCHEDULER --nthreads 1 --nworkers N)"
        )


@contextlib.contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """Processes started inside ignore SIGINT (inherited through spawn): on Ctrl-C only this
    process stops, cancels the runs and closes the cluster, without a traceback per worker."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def execute(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    *,
    executor: str = "local",
    n_jobs: int = 1,
    scheduler: str | None = None,
) -> Iterator[tuple[Any, Any]]:
    """Dispatch to :func:`run_local` or :func:`run_dask`."""
    if executor == "local":
        if scheduler:
            raise ExecutorError("--scheduler needs --executor dask")
        return run_local(fn, jobs, n_jobs)
    if executor == "dask":
        return run_dask(fn, jobs, n_jobs, scheduler)
    raise ExecutorError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")


class WorkerPool:
    """One set of workers for many batches of runs (a tune's trials): a spawned process pool,
    a Dask ``LocalCluster`` or an existing cluster, started on :meth:`__enter__` and closed on
    :meth:`__exit__`. Each worker process keeps the controllers it built (``_get_problem``'s
    per-process cache) from one batch to the next; ``local`` with ``n_jobs = 1`` runs here.

    :meth:`map` yields ``(job, result or exception)`` as runs finish, like :func:`execute`;
    closing its iterator early (Ctrl-C) cancels that batch's runs still queued.
    """

    def __init__(self, executor: str = "local", n_jobs: int = 1, scheduler: str | None = None):
        if executor not in EXECUTORS:
            raise ExecutorError(
                f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}"
            )
        if executor == "local" and scheduler:
            raise ExecutorError("--scheduler needs --executor dask")
        self.executor, self.n_jobs, self.scheduler = executor, n_jobs, scheduler
        self._pool: Any = None
        self._client: Any = None
        self._cluster: Any = None

    def __enter__(self) -> WorkerPool:
        if self.executor == "local" and self.n_jobs > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            ctx = mp.get_context("spawn")  # no fork of a process holding casadi/mujoco state
            with _workers_ignore_ctrl_c():  # inherited by the workers started later too
                self._pool = ProcessPoolExecutor(max_workers=self.n_jobs, mp_context=ctx)
        elif self.executor == "dask":
            self._start_dask()
        return self

    def _start_dask(self) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:
            raise ExecutorError(
                f"--executor dask needs dask[distributed] (pip install 'dask[distributed]'): {exc}"
            ) from None
        try:
            if self.scheduler:
                self._client = Client(self.scheduler, timeout="10s")
            else:
                with _workers_ignore_ctrl_c():
                    self._cluster = LocalCluster(
                        n_workers=self.n_jobs,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                self._client = Client(self._cluster)
        except OSError as exc:
            self.__exit__(None, None, None)
            raise ExecutorError(
                f"cannot reach the Dask scheduler {self.scheduler!r}: {exc}"
            ) from None
        try:
            _check_one_thread_per_worker(self._client)
        except ExecutorError:
            self.__exit__(None, None, None)
            raise

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[tuple[Any, Any]]:
        """``fn`` over ``jobs`` on the pool's workers, yielded as they finish."""
        if self._client is not None:
            return self._map_dask(fn, jobs)
        if self._pool is not None:
            return self._map_local(fn, jobs)
        return ((job, fn(job)) for job in jobs)

    def _map_local(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[Any]:
        from concurrent.futures import as_completed

        with _workers_ignore_ctrl_c():  # the pool starts its processes at the first submit
            futures = {self._pool.submit(fn, job): job for job in jobs}
        try:
            for future in as_completed(futures):
                try:
                    yield futures[future], future.result()
                except Exception as exc:  # a worker died (BrokenProcessPool) or raised
                    yield futures[future], exc
        finally:
            for future in futures:
                future.cancel()

    def _map_dask(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> Iterator[Any]:
        from dask.distributed import as_completed

        futures = {self._client.submit(fn, job, pure=False): job for job in jobs}
        try:
            for future in as_completed(futures):
                try:
                    yield futures[future], future.result()
                except Exception as exc:  # KilledWorker, a raised run: not a row
                    yield futures[future], exc
        finally:
            self._client.cancel(list(futures))

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if self._pool is not None:
            processes = list(getattr(self._pool, "_processes", {}).values())
            clean = exc_type is None
            self._pool.shutdown(wait=clean, cancel_futures=not clean)
            if not clean:  # Ctrl-C: do not wait for the runs in flight
                for process in processes:
                    process.terminate()
            self._pool = None
        if self._client is not None:
            _close_dask(self._client, self._cluster)
            self._client = None
        elif self._cluster is not None:
            self._cluster.close()
        self._cluster = None
