"""Wall-clock timing shared by the benchmark scripts (imported as ``timing``: a script's own folder is on ``sys.path``)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def wall_times(fn: Callable[[], object], repeats: int) -> np.ndarray:
    """(repeats,) wall times [s] of ``fn()``, one call each (time.perf_counter); warm up before calling."""
    out = np.empty(repeats)
    for r in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[r] = time.perf_counter() - t0
    return out
