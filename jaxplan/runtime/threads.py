"""The worker threads every batched runner uses, with one default-worker rule.

XLA releases the GIL while a compiled program runs, so programs on several threads use
several cores. :func:`default_workers` is the rule for how many (one per core this process
may run on) for trials (:mod:`jaxplan.experiment`), sweep items (:mod:`jaxplan.sweep`) and
query chunks (:mod:`jaxplan.query.runner`); :func:`map_threads` runs ``fn(0..n-1)`` on them.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor


def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def map_threads(fn: Callable[[int], object], n: int, workers: int | None = None) -> None:
    """``fn(j)`` for ``j`` in ``0..n-1`` on ``workers`` threads (default
    :func:`default_workers`; one: in order, on this thread). An exception (an interrupt
    included) cancels the items not started and is raised."""
    workers = max(1, min(workers or default_workers(), max(n, 1)))
    if workers == 1:
        for j in range(n):
            fn(j)
        return
    with ThreadPoolExecutor(workers) as ex:
        futures = [ex.submit(fn, j) for j in range(n)]
        try:
            for f in futures:
                f.result()
        except BaseException:  # interrupted: do not start the pending items
            for f in futures:
                f.cancel()
            raise
