"""The one place that decides how hot-path functions are compiled.

Every piece of mathematics on the simulation or control hot path is a plain Python function
decorated with :data:`njit`. The compiled function *is* the implementation: tests call it
directly, there is no separate reference copy. ``cache=True`` stores the machine code on disk,
so only the first import on a machine pays the compile time.

Numba's cache checks only the source file of each function, not the files of the functions it
calls, so an edit to one kernel could leave a stale compiled caller behind. The cache directory
is therefore keyed by a hash of every module that holds compiled code: any change to one of
them starts a fresh cache. ``NUMBA_CACHE_DIR`` set by the user wins. Set ``NUMBA_DISABLE_JIT=1`` to run
everything as plain Python (debugging, coverage).
"""

from __future__ import annotations

import hashlib
import os
import pathlib

import numba

def _source_key() -> str:
    """Hash of every module of this subpackage (all compiled code lives here)."""
    root = pathlib.Path(__file__).resolve().parent
    h = hashlib.sha1()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> pathlib.Path:
    """Where this version of the sources keeps its compiled kernels."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return pathlib.Path(os.environ["NUMBA_CACHE_DIR"])
    base = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache")
    return base / "coopmanip" / "numba" / _source_key()


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = str(cache_dir())

#: Decorator for hot-path kernels: nopython, cached on disk, no fastmath (bit-for-bit
#: reproducibility matters more than the last few percent of speed).
njit = numba.njit(cache=True, nogil=True, error_model="numpy")

#: Decorator for the smallest kernels (a few lines of scalar arithmetic on the innermost loops):
#: as :data:`njit`, and inlined into their compiled callers at numba IR level. A call between
#: compiled functions costs ~50-150 ns (array arguments are reference counted on entry and exit),
#: more than the arithmetic of such a kernel; inlining removes it. Keep these few and small (each
#: call site compiles its own copy).
njit_inline = numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")

__all__ = ["njit", "njit_inline", "cache_dir"]
