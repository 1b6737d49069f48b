"""The one place that decides how hot-path functions are compiled, and where they are cached.

Every piece of mathematics on the simulation or control hot path is a plain Python function
decorated with :data:`njit` in this subpackage. The compiled function *is* the implementation:
tests call it directly, there is no separate reference copy. ``cache=True`` stores the machine
code on disk, so only the first import on a machine pays the compile time.

Cache location. Numba's cache checks only the source file of each function, not the files of
the functions it calls, so an edit to one kernel could leave a stale compiled caller behind.
The cache directory is therefore keyed by a hash of every module of this subpackage (and by
the checked-views mode): any change starts a fresh cache. In order of preference:
``NUMBA_CACHE_DIR`` (the user's), ``$XDG_CACHE_HOME/coopmanip/numba/<key>``,
``~/.cache/coopmanip/numba/<key>``, then a per-user folder in the system's temporary directory;
the first that can be written is used. If none can (a read-only machine), kernels are compiled
in memory without a cache, and one warning says so (import still works: every process then
pays the compile time).

``NUMBA_DISABLE_JIT=1`` runs everything as plain Python (debugging, coverage, and the checked
runs of the kernels' unit tests); ``COOPMANIP_CHECKED_VIEWS=1`` compiles range-checked scratch
views (:mod:`coopmanip_env.compiled.views`).
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import tempfile
import warnings

import numba

def _source_key() -> str:
    """Hash of every module of this subpackage (all compiled code lives here)."""
    root = pathlib.Path(__file__).resolve().parent
    h = hashlib.sha1()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


#: True when scratch views check their ranges in compiled code (``COOPMANIP_CHECKED_VIEWS=1``).
CHECKED_VIEWS = os.environ.get("COOPMANIP_CHECKED_VIEWS", "").strip() not in ("", "0")


def _candidates() -> list[pathlib.Path]:
    """Cache folders to try, best first (see the module docstring)."""
    key = _source_key() + ("-checked" if CHECKED_VIEWS else "")
    out = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        out.append(pathlib.Path(os.environ["NUMBA_CACHE_DIR"]))
    if os.environ.get("XDG_CACHE_HOME"):
        out.append(pathlib.Path(os.environ["XDG_CACHE_HOME"]) / "coopmanip" / "numba" / key)
    try:
        out.append(pathlib.Path.home() / ".cache" / "coopmanip" / "numba" / key)
    except (RuntimeError, KeyError):  # no HOME and no password entry
        pass
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    out.append(pathlib.Path(tempfile.gettempdir()) / f"coopmanip-numba-{uid}" / key)
    return out


def _writable(folder: pathlib.Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
        return True
    except OSError:
        return False


def cache_dir() -> pathlib.Path | None:
    """Where this version of the sources keeps its compiled kernels (None: no writable place)."""
    return next((c for c in _candidates() if _writable(c)), None)


_CACHE_DIR = cache_dir()
if _CACHE_DIR is not None:
    numba.config.CACHE_DIR = str(_CACHE_DIR)
    if os.environ.get("NUMBA_CACHE_DIR") and str(_CACHE_DIR) != os.environ["NUMBA_CACHE_DIR"]:
        warnings.warn(f"coopmanip: NUMBA_CACHE_DIR={os.environ['NUMBA_CACHE_DIR']!r} is not writable; compiled kernels "
                      f"are cached in {_CACHE_DIR}", RuntimeWarning, stacklevel=2)
else:
    warnings.warn("coopmanip: no writable folder for the compiled-kernel cache (tried NUMBA_CACHE_DIR, XDG_CACHE_HOME, "
                  "~/.cache and the temporary directory); kernels are compiled in memory for this process only",
                  RuntimeWarning, stacklevel=2)
_CACHE = _CACHE_DIR is not None

#: Decorator for hot-path kernels: nopython, cached on disk, no fastmath (bit-for-bit
#: reproducibility matters more than the last few percent of speed).
njit = numba.njit(cache=_CACHE, nogil=True, error_model="numpy")

#: Decorator for the smallest kernels (a few lines of scalar arithmetic on the innermost loops):
#: as :data:`njit`, and inlined into their compiled callers at numba IR level. A call between
#: compiled functions costs ~50-150 ns (array arguments are reference counted on entry and exit),
#: more than the arithmetic of such a kernel; inlining removes it. Keep these few and small (each
#: call site compiles its own copy).
njit_inline = numba.njit(cache=_CACHE, nogil=True, inline="always", error_model="numpy")

__all__ = ["njit", "njit_inline", "cache_dir", "CHECKED_VIEWS"]
