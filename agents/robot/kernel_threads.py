"""The threads the robot's compiled kernels run on: one per usable core.

The scan matcher's kernels (``match_kernel``) share out poses, the map update's
(``map_kernel``) share out particles; every kernel releases the GIL, and each share
writes only its own part of the output, so the result does not depend on the number
of threads. ``JISA_MATCH_THREADS`` sets that number (1: everything in the calling
thread).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from typing import TypeVar

THREADS_ENV = "JISA_MATCH_THREADS"

T = TypeVar("T")

# The pool (made on first use, grown when more threads are asked for) and its size;
# a forked child starts without it (its threads are not copied by fork).
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()


def _forget_pool() -> None:
    global _pool, _pool_size, _pool_lock
    _pool, _pool_size, _pool_lock = None, 0, threading.Lock()


os.register_at_fork(after_in_child=_forget_pool)


def workers(k: int) -> ThreadPoolExecutor:
    """A pool of at least ``k`` threads."""
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < k:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool, _pool_size = ThreadPoolExecutor(max_workers=k,
                                                   thread_name_prefix="kernel"), k
        return _pool


def threads() -> int:
    """Threads the kernels run on: ``$JISA_MATCH_THREADS``, else the usable cores."""
    override = os.environ.get(THREADS_ENV)
    if override:
        return max(1, int(override))
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else os.cpu_count() or 1)


def run_all(jobs: Sequence[Callable[[], T]]) -> list[T]:
    """Every job's result, in order: the first in this thread, the others on the pool.

    Returns (or raises the first job's error) only when every job has ended, so that no
    job still writes into shared outputs after a failure."""
    if len(jobs) <= 1:
        return [job() for job in jobs]
    pool = workers(len(jobs) - 1)
    pending = [pool.submit(job) for job in jobs[1:]]
    try:
        first = jobs[0]()
    finally:
        wait(pending)
    return [first, *(p.result() for p in pending)]


def shares(n: int, k: int) -> list[tuple[int, int]]:
    """``[0, n)`` cut into at most ``k`` contiguous, nearly equal, non-empty ranges."""
    k = max(1, min(k, n))
    cuts = [n * i // k for i in range(k + 1)]
    return [(cuts[i], cuts[i + 1]) for i in range(k) if cuts[i + 1] > cuts[i]]
