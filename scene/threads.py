"""The process's worker threads for the GIL-free stages of the feature table: Embree queries, the numba
``nogil`` kernels and large numpy steps. One thread per core this process may run on; threads share the
scene and the tables, so a split costs no copies. One pool for Embree and the kernels alike, rather than
numba's parallel pool beside it.
"""
from __future__ import annotations

import functools
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np

PREFIX = "vantage-worker"
Part = TypeVar("Part")


def workers() -> int:
    return max(len(os.sched_getaffinity(0)), 1)


@functools.cache
def _pool() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=workers(), thread_name_prefix=PREFIX)


def map_ranges(function: Callable[[int, int], Part], n: int, minimum: int = 2) -> list[Part]:
    """``function(start, stop)`` over contiguous ranges that split ``range(n)`` among the workers, in
    order. One call on this thread when ``n < minimum``, with one core, or on a worker already: a split
    there would wait for workers that are all busy waiting."""
    parts = min(workers(), n)
    if n < max(minimum, 2) or parts < 2 or threading.current_thread().name.startswith(PREFIX):
        return [function(0, n)]
    bounds = np.linspace(0, n, parts + 1).astype(np.int64)
    return list(_pool().map(lambda k: function(int(bounds[k]), int(bounds[k + 1])), range(parts)))
