"""The one place that decides how hot-path functions are compiled.

Every piece of mathematics on the simulation or control hot path is a plain Python function
decorated with :data:`njit`. The compiled function *is* the implementation: tests call it
directly, there is no separate reference copy. ``cache=True`` stores the machine code beside
the sources, so only the first import on a machine pays the compile time.

Set ``NUMBA_DISABLE_JIT=1`` to run everything as plain Python (for debugging or coverage).
"""

from __future__ import annotations

import numba

#: Decorator for hot-path kernels: nopython, cached on disk, no fastmath (bit-for-bit
#: reproducibility matters more than the last few percent of speed).
njit = numba.njit(cache=True, nogil=True)

__all__ = ["njit"]
