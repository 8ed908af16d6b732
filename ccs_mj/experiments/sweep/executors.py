"""Where jobs run: in this process, on a local process pool, or on a Dask cluster.

All three are a :class:`concurrent.futures.Executor` (Dask's through
``distributed.Client.get_executor``), wrapped in :class:`SweepExecutor`, which adds what the
sweep driver needs: how many jobs to keep in flight, a restart after a worker process died,
and a hard stop on interruption.

A process that runs jobs has :data:`~ccs_mj.experiments.sweep.jobs.WORKER_ENV` set (and a Dask worker
is recognised as such): a sweep started there runs its jobs inline and never starts a pool
of its own, so the machine's cores are not oversubscribed.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from ccs_mj.core.workers import in_worker
from ccs_mj.experiments.sweep.jobs import WORKER_ENV
from ccs_mj.experiments.sweep.project import UserError

DASK_MISSING = ("--dask needs Dask distributed, which is not installed: pip install 'ccs-mj[dask]' "
                "(or pip install 'dask[distributed]')")


class InlineExecutor(cf.Executor):
    """Runs each job at submission, in this process (``workers = 1``); Ctrl-C interrupts the job."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future:
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as exc:  # KeyboardInterrupt and SystemExit propagate to the driver
            fut.set_exception(exc)
        return fut


def init_worker() -> None:
    """Pool worker initializer: mark the process, leave Ctrl-C to the parent (it stops the pool).

    SIGTERM gets its default action back: a forked worker inherits the driver's handler, and the
    pool ends its workers with SIGTERM. A thread ends the worker when the sweep process dies.
    """
    os.environ[WORKER_ENV] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), name="sweep-parent-watch", daemon=True).start()


def _exit_with_parent(parent: int, period_s: float = 0.5) -> None:
    """End this worker when the sweep process is gone (SIGKILL of the parent leaves no one to stop it:
    the pool's queue never reports end-of-file, because the workers hold its pipe too)."""
    while os.getppid() == parent:
        time.sleep(period_s)
    os._exit(1)


class SweepExecutor:
    """An executor with its in-flight capacity, ownership (close it or not) and restart/stop hooks."""

    def __init__(self, executor: cf.Executor, description: str, capacity: Callable[[], int], *, owned: bool,
                 restart: Callable[[], cf.Executor] | None = None, stop: Callable[[], None] | None = None,
                 close: Callable[[], None] | None = None) -> None:
        self.executor = executor
        self.description = description
        self._capacity = capacity
        self._cap_cache: tuple[float, int] = (-1e9, 1)
        self.owned = owned
        self._restart = restart
        self._stop = stop
        self._close = close

    def capacity(self) -> int:
        """How many jobs to keep submitted (re-read every 5 s: a cluster may grow)."""
        t, n = self._cap_cache
        if time.monotonic() - t > 5.0:
            n = max(1, int(self._capacity()))
            self._cap_cache = (time.monotonic(), n)
        return n

    @property
    def can_restart(self) -> bool:
        return self._restart is not None

    def restart(self) -> None:
        """A fresh pool after a worker died (the old one is broken for good)."""
        if self._restart is None:
            raise RuntimeError("this executor cannot be restarted")
        self.executor.shutdown(wait=False, cancel_futures=True)
        self.executor = self._restart()

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        return self.executor.submit(fn, *args)

    def stop(self) -> None:
        """Interrupted: drop queued jobs and end running ones now (their rows are not written)."""
        if self._stop is not None:
            self._stop()
        elif self.owned:
            self.executor.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        """Normal end: release what this object started (never a user's own executor)."""
        if not self.owned:
            return
        if self._close is not None:
            self._close()
        else:
            self.executor.shutdown(wait=True)

    def __enter__(self) -> SweepExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def inline() -> SweepExecutor:
    return SweepExecutor(InlineExecutor(), "in-process (1 worker)", lambda: 1, owned=True)


def process_pool(workers: int) -> SweepExecutor:
    """``workers`` local processes (``concurrent.futures.ProcessPoolExecutor``)."""
    def new() -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(max_workers=workers, initializer=init_worker)

    holder = SweepExecutor(new(), f"process pool ({workers} workers)", lambda: 2 * workers, owned=True,
                           restart=new)

    def stop() -> None:
        pool = holder.executor
        procs = list(getattr(pool, "_processes", {}).values())  # private, but the only way to end them now
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()

    holder._stop = stop
    return holder


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise UserError(DASK_MISSING) from None
    return distributed


# A Dask worker runs jobs in a thread, not the main thread: glibc then gives it a malloc arena of
# its own, which made a closed-loop run about 6 % slower (CPU) than in a pool process; a single
# arena removes that. The statistical profiler samples the job's stack every 10 ms (≈ 2-3 %).
# `ccs-mj bench --only sweep` (200 paper runs, 2 workers): Dask 0.93x the pool with these.
LOCAL_CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False,
                        "distributed.nanny.pre-spawn-environ.MALLOC_ARENA_MAX": 1}


def dask(address: str, workers: int = 2) -> SweepExecutor:
    """A Dask cluster: ``local`` starts a LocalCluster of ``workers`` single-threaded processes.

    The local cluster's workers use one malloc arena and no statistical profiler
    (:data:`LOCAL_CLUSTER_CONFIG`); for workers you start yourself, the README shows the same
    (``MALLOC_ARENA_MAX=1 dask worker ...``).
    """
    distributed = _distributed()
    cluster = None
    try:
        if address == "local":
            import dask as dask_core

            with dask_core.config.set(LOCAL_CLUSTER_CONFIG):
                # a free port, localhost only; the workers log errors only (a Ctrl-C reaches them too, and
                # each would print its cancelled task's warning over the resume hint)
                cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                   dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
            client = distributed.Client(cluster)
        else:
            client = distributed.Client(address, timeout="20s")
    except OSError as exc:
        raise UserError(f"--dask {address}: cannot connect to a Dask scheduler ({exc}). Start one with "
                        "'dask scheduler' and workers with 'dask worker tcp://HOST:8786 --nthreads 1', or use "
                        "--dask local") from None
    where = f"Dask LocalCluster ({workers} workers)" if cluster else f"Dask scheduler {address}"
    return from_client(client, where, owned_cluster=cluster, owned_client=True)


@contextlib.contextmanager
def _dask_muted() -> Iterator[None]:
    """Dask distributed's loggers in this process show nothing but critical errors meanwhile."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


def _kill_workers(cluster: Any) -> None:
    """SIGKILL the worker processes of a LocalCluster (their nannies run in this process) after telling
    each nanny not to restart its worker: their running jobs' rows are lost anyway."""
    for nanny in list(getattr(cluster, "workers", {}).values()):
        with contextlib.suppress(Exception):  # a nanny already gone, or an in-process worker (no pid)
            nanny.close_gracefully(reason="sweep interrupted")
            pid = nanny.pid
            if pid:
                os.kill(pid, signal.SIGKILL)


def from_client(client: Any, description: str = "Dask client", *, owned_cluster: Any = None,
                owned_client: bool = False) -> SweepExecutor:
    """A ``distributed.Client`` as a sweep executor (in flight: twice the cluster's threads)."""
    ex = client.get_executor(pure=False)

    def capacity() -> int:
        return max(4, 2 * sum(client.nthreads().values()))

    def close() -> None:
        ex.shutdown(wait=False)
        if owned_client:
            client.close()
        if owned_cluster is not None:
            owned_cluster.close()

    def stop() -> None:
        # Interrupted: a local cluster's workers are ended before their jobs are cancelled, and Dask's
        # own shutdown chatter (cancelled tasks, nannies killing workers that are mid-job: tens of log
        # lines and tracebacks) is muted, so the sweep's one-line resume hint is what the user reads.
        with _dask_muted():
            if owned_cluster is not None:
                _kill_workers(owned_cluster)
            ex.shutdown(wait=False)  # cancels the submitted futures
            close()

    owned = owned_client or owned_cluster is not None
    return SweepExecutor(ex, description, capacity, owned=owned, stop=stop if owned else None,
                         close=close if owned else None)


def wrap(executor: Any) -> SweepExecutor:
    """A user's executor: a SweepExecutor as is, a ``distributed.Client``, or any concurrent.futures.Executor."""
    if isinstance(executor, SweepExecutor):
        return executor
    if hasattr(executor, "get_executor") and hasattr(executor, "nthreads"):
        return from_client(executor)
    if isinstance(executor, cf.Executor):
        n = int(getattr(executor, "_max_workers", None) or os.cpu_count() or 2)
        return SweepExecutor(executor, type(executor).__name__, lambda: 2 * n, owned=False)
    raise TypeError(f"executor must be a concurrent.futures.Executor or a distributed.Client, got {executor!r}")


def make(workers: int = 1, dask_address: str | None = None) -> SweepExecutor:
    """The executor of ``--workers N`` / ``--dask ADDRESS|local``; inline inside a worker."""
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if in_worker():
        if workers > 1 or dask_address:
            print("ccs-mj sweep: running inside a sweep worker, so the jobs run in this process "
                  "(no nested pool)", file=sys.stderr)
        return inline()
    if dask_address:
        return dask(dask_address, workers)
    return inline() if workers == 1 else process_pool(workers)
