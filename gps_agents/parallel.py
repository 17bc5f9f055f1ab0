"""Per-condition work in threads.

An LQR-FLM update is independent across conditions (each has its own samples, prior, dynamics and η), and
its heavy parts (BLAS, scikit-learn's EM, numba kernels compiled with ``nogil``) release the GIL. Threads,
not processes: the arrays stay shared and nothing is pickled. Each item touches only its own state, so the
result is the serial loop's whatever the scheduling.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")


def condition_map(fn: Callable[[int], T], count: int) -> list[T]:
    """``[fn(0), ..., fn(count - 1)]``, on one thread per core (at most one per item).

    :param fn: the work of one condition; it must touch only that condition's state.
    :param count: number of conditions.
    :raises Exception: the first item's exception, as the serial loop would.
    """
    workers = min(count, os.cpu_count() or 1)
    if workers <= 1:
        return [fn(i) for i in range(count)]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(fn, range(count)))
