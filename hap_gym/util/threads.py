"""One shared thread pool for compiled kernels that release the GIL (`nogil=True`)."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numba

_POOL: tuple[int, ThreadPoolExecutor] | None = None  # (workers, pool), made on first use


def pool(workers: int) -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None or _POOL[0] != workers:
        _POOL = (workers, ThreadPoolExecutor(max_workers=workers, thread_name_prefix="hap"))
    return _POOL[1]


def in_threads(n: int, run: Callable[[slice], None], parallel: bool, rows: int = 256) -> None:
    """run(slice) over [0, n): inline, or (`parallel` and n ≥ 2 `rows`) as tasks of `rows` rows
    on `numba.get_num_threads()` threads. `run` must write disjoint rows per slice (then the
    result does not depend on the split) and call kernels that release the GIL."""
    workers = numba.get_num_threads()
    if not parallel or workers <= 1 or n < 2 * rows:
        run(slice(0, n))
        return
    list(pool(workers).map(lambda a: run(slice(a, min(a + rows, n))), range(0, n, rows)))
