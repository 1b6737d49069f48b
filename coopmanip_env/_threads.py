"""Run a compiled batch kernel on contiguous chunks of its leading axis, one thread per chunk.

Used by the batched simulator (:class:`coopmanip_env.simulator.BatchedSimulator`) and the batched
closed-loop runner (:func:`controllers.runner.simulate_batch`). The kernels are compiled with
``nogil=True``, so Python threads run them truly in parallel.

Why not ``numba.prange``: inside one parallel kernel every copy's array views update the
reference counts of the *same* arrays from every thread, and on the 2-core machine this project
is measured on that cache-line traffic cancelled the whole gain (no speed-up at all). Here each
chunk is passed as its own array objects (views of the caller's arrays, so results land in
place), hence its own reference counts: the threads share nothing they write.
"""

from __future__ import annotations

import inspect
import itertools
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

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


def _parameter_names(kernel: Callable) -> list[str]:
    fn = getattr(kernel, "py_func", kernel)  # a numba dispatcher keeps the Python function
    return list(inspect.signature(fn).parameters)


class ChunkRunner:
    """Runs a kernel on contiguous chunks of its array arguments, one chunk per thread.

    ``kernel(*args)`` is called on ``n_threads`` contiguous chunks of the first axis of every
    array argument, except:

    - ``shared``: small arrays every chunk needs whole and writes (scratch) or reads: each chunk
      gets a fresh copy per call, so no two threads hold the same array object;
    - ``whole``: read-only arrays passed as they are to every chunk (the kernel must read them
      through unchecked views, :mod:`coopmanip_env.compiled.views`, which carry no reference
      count; e.g. a table every copy indexes).

    Both name the kernel's parameters, by name (resolved from its signature) or by position.
    Non-array arguments (scalars) are passed as they are. Returns the kernels' results in chunk
    order.

    ``min_chunk``: fewest items per thread; fewer threads are used for small batches, where
    handing work to a thread costs more than it saves (measured for the batched environment:
    2 threads are slower than 1 below a few hundred copies).

    The worker threads start on the first call; :meth:`close` stops them (a later call starts
    them again). A pickled or copied runner has no threads until its first call.
    """

    def __init__(self, kernel: Callable, n_items: int, n_threads: int, shared: Sequence[int | str] = (),
                 min_chunk: int = 1, whole: Sequence[int | str] = ()) -> None:
        if n_threads < 1:
            raise ValueError(f"n_threads must be >= 1, got {n_threads}")
        self.kernel = kernel
        self.n_threads = max(1, min(int(n_threads), int(n_items) // max(1, int(min_chunk))))
        self.shared = self._positions(shared)
        self.whole = self._positions(whole)
        bounds = np.linspace(0, n_items, self.n_threads + 1).astype(int)
        self.chunks = [slice(int(lo), int(hi)) for lo, hi in itertools.pairwise(bounds)]
        self._pool: ThreadPoolExecutor | None = None

    def _positions(self, which: Sequence[int | str]) -> frozenset:
        names = None
        out = set()
        for w in which:
            if isinstance(w, str):
                if names is None:
                    names = _parameter_names(self.kernel)
                if w not in names:
                    raise ValueError(f"{getattr(self.kernel, '__name__', self.kernel)!r} has no parameter {w!r}; "
                                     f"parameters: {names}")
                out.add(names.index(w))
            else:
                out.add(int(w))
        return frozenset(out)

    def _chunk_args(self, args: tuple, sl: slice) -> tuple:
        return tuple(a if not isinstance(a, np.ndarray) or j in self.whole else a.copy() if j in self.shared else a[sl]
                     for j, a in enumerate(args))

    def __call__(self, *args: Any) -> list:
        if self.n_threads == 1:
            return [self.kernel(*args)]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.n_threads, thread_name_prefix="coopmanip")
        return list(self._pool.map(lambda sl: self.kernel(*self._chunk_args(args, sl)), self.chunks))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_pool"] = None  # threads are not copied; the copy starts its own on first use
        return state
