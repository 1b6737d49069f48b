"""Run a compiled batch kernel on contiguous chunks of its leading axis, one thread per chunk.

Used by the batched environment (:mod:`coopmanip_env.vector`) and the batched closed-loop runner
(:func:`controllers.runner.simulate_batch`). The kernels are compiled with ``nogil=True``, so
Python threads run them truly in parallel.

Why not ``numba.prange``: inside one parallel kernel every copy's array views update the
reference counts of the *same* arrays from every thread, and on the 2-core machine this project
is measured on that cache-line traffic cancelled the whole gain (no speed-up at all). Here each
chunk is passed as its own array objects (views of the caller's arrays, so results land in
place), hence its own reference counts: the threads share nothing they write.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["thread_count", "ChunkRunner"]


def thread_count(parallel: Any) -> int:
    """Threads for a ``parallel`` argument: False/None -> 1, True -> the CPUs this process may
    use, a positive int k -> k. Raises ValueError for anything else."""
    if parallel is True:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        return max(1, cpus)
    if parallel is False or parallel is None:
        return 1
    if isinstance(parallel, (int, np.integer)) and parallel >= 1:
        return int(parallel)
    raise ValueError(f"parallel must be a bool or a positive number of threads, got {parallel!r}")


class ChunkRunner:
    """Calls ``kernel(*args)`` on ``n_threads`` contiguous chunks of the first axis of every
    array argument except those at positions ``shared`` (read-only arrays, passed whole as a
    fresh copy per chunk, so no two threads hold the same array object); other arguments
    (scalars) are passed as they are. Returns the kernels' results in chunk order.

    ``min_chunk``: fewest items per thread; fewer threads are used for small batches, where
    handing work to a thread costs more than it saves (measured for the batched environment:
    2 threads are slower than 1 below a few hundred copies).

    The worker threads start on the first call; :meth:`close` stops them (a later call starts
    them again).
    """

    def __init__(self, kernel: Callable, n_items: int, n_threads: int, shared: Sequence[int] = (), min_chunk: int = 1) -> None:
        if n_threads < 1:
            raise ValueError(f"n_threads must be >= 1, got {n_threads}")
        self.kernel = kernel
        self.n_threads = max(1, min(int(n_threads), int(n_items) // max(1, int(min_chunk))))
        self.shared = frozenset(shared)
        bounds = np.linspace(0, n_items, self.n_threads + 1).astype(int)
        self.chunks = [slice(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:])]
        self._pool: ThreadPoolExecutor | None = None

    def __call__(self, *args: Any) -> list:
        if self.n_threads == 1:
            return [self.kernel(*args)]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.n_threads, thread_name_prefix="coopmanip")

        def run(sl: slice) -> Any:
            return self.kernel(*(a if not isinstance(a, np.ndarray) else a.copy() if j in self.shared else a[sl]
                                 for j, a in enumerate(args)))

        return list(self._pool.map(run, self.chunks))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
