"""Which processes may start process pools of their own, and how many cores they have.

A sweep's worker (our process pool, a Dask worker, or a job running inline) already has a core:
a pool started there (e.g. a preoperative plan's parallel trees) would oversubscribe the machine,
so such code asks :func:`in_worker` first. :data:`WORKER_ENV` is set in every process that runs
sweep jobs (:mod:`ccs_mj.experiments.sweep`); a Dask worker is recognised as such.
"""

from __future__ import annotations

import os
import sys

WORKER_ENV = "CCS_MJ_SWEEP_WORKER"  # set in every process that runs jobs: a sweep there runs inline


def in_worker() -> bool:
    """True inside a process that runs sweep jobs (our pool, a Dask worker, an inline job)."""
    if os.environ.get(WORKER_ENV):
        return True
    if "distributed" in sys.modules:
        try:
            from distributed import get_worker

            get_worker()
            return True
        except (ValueError, ImportError):
            return False
    return False


def available_cores() -> int:
    """The cores this process may use (its CPU affinity, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1
