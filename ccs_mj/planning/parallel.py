"""The preoperative plan's trees on the machine's cores (``[planner] parallel_trees = true``).

Tree j draws from its own generator, ``rng.spawn(n)[j]``, so what it grows depends on the seed and
j only, not on how the trees are spread over processes: the plan is the same on one core as on
many (``tests/test_planning_parallel.py``). It is another random stream than the default's one
generator shared by all trees in turn (the paper reproduction), so it makes other plans for the
same seed. The pool is forked once per process and kept; inside a sweep's worker
(:func:`ccs_mj.core.workers.in_worker`) or on one core the trees grow here, one after another.
"""

from __future__ import annotations

import atexit
import concurrent.futures as cf
import math
import multiprocessing as mp
from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from ccs_mj.core.workers import available_cores, in_worker

T = TypeVar("T")
_POOL: cf.ProcessPoolExecutor | None = None
_POOL_SIZE = 0


def workers_for(n_items: int) -> int:
    """How many processes may grow ``n_items`` trees here: 1 inside a sweep's worker, else the cores."""
    return 1 if in_worker() else max(1, min(available_cores(), n_items))


def _pool(n: int) -> cf.ProcessPoolExecutor:
    global _POOL, _POOL_SIZE
    if _POOL is None or _POOL_SIZE != n:
        if _POOL is not None:
            _POOL.shutdown(wait=False, cancel_futures=True)
        # fork: the children start with the planner already imported (spawn would re-import it)
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        _POOL, _POOL_SIZE = cf.ProcessPoolExecutor(n, mp_context=ctx), n
    return _POOL


def _close() -> None:
    if _POOL is not None:
        _POOL.shutdown(wait=False, cancel_futures=True)


atexit.register(_close)


def map_chunks(fn: Callable[..., list[T]], items: Sequence[Any], args: tuple, workers: int) -> list[T]:
    """``fn(*args, chunk)`` over consecutive chunks of ``items``, results concatenated in order.

    With ``workers`` > 1, ``workers`` − 1 pool processes take the last chunks while this process
    grows the first one (one chunk each: the trees cost alike, and every chunk costs a pickled
    problem); a pool that broke is dropped and its chunks run here, so a dead child costs time,
    never the plan.
    """
    global _POOL
    if workers <= 1 or len(items) <= 1:
        return fn(*args, items)
    size = math.ceil(len(items) / workers)
    chunks = [items[i:i + size] for i in range(0, len(items), size)]
    try:
        futs = [_pool(workers - 1).submit(fn, *args, c) for c in chunks[1:]]
    except BrokenProcessPool:
        _POOL, futs = None, []
    out = list(fn(*args, chunks[0]))
    for c, f in zip(chunks[1:], futs or [None] * (len(chunks) - 1), strict=True):
        try:
            out.extend(f.result() if f is not None else fn(*args, c))
        except BrokenProcessPool:
            _POOL = None
            out.extend(fn(*args, c))
    return out
