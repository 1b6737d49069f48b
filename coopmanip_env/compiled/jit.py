"""The one place that decides how hot-path functions are compiled, and where they are cached.

Every piece of mathematics on the simulation or control hot path is a plain Python function
decorated with :func:`njit` in this subpackage. The compiled function *is* the implementation:
tests call it directly, there is no separate reference copy. The machine code is cached on
disk, so only the first import on a machine pays the compile time.

Cache location. Numba's cache checks only the source file of each function, not the files of
the functions it calls, so an edit to one kernel could leave a stale compiled caller behind.
The cache directory is therefore keyed by a hash of every module of this subpackage (and by
the checked-views mode): any change starts a fresh cache. In order of preference:
``NUMBA_CACHE_DIR`` (the user's, used as given), ``$XDG_CACHE_HOME/coopmanip/numba/<key>``,
``~/.cache/coopmanip/numba/<key>``, then a private per-user folder in the system's temporary
directory; the first that can be written is used. If none can (a read-only machine), kernels
are compiled in memory without a cache (import still works: every process then pays the
compile time). Whenever a preferred place was passed over, one warning says what was tried
and what is used instead.

The folder is given to numba through a cache locator that serves only the functions decorated
here, so numba's global ``config.CACHE_DIR`` (and the caches of other libraries) are left
alone, and a later reload of numba's configuration cannot send a kernel to a folder that
cannot be written.

``NUMBA_DISABLE_JIT=1`` runs everything as plain Python (debugging, coverage, and the checked
runs of the kernels' unit tests); ``COOPMANIP_CHECKED_VIEWS=1`` compiles range-checked scratch
views (:mod:`coopmanip_env.compiled.views`).
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import stat
import tempfile
import warnings
from collections.abc import Callable
from typing import Any, TypeVar

import numba

_F = TypeVar("_F", bound=Callable[..., Any])

#: Attribute set on every Python function decorated by :func:`njit` / :func:`njit_inline`; the
#: cache locator serves exactly the functions that carry it.
_TAG = "_coopmanip_cached_kernel"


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


def _candidates() -> list[tuple[str, pathlib.Path, bool]]:
    """Cache folders to try, best first: (what it is, folder, must be private to this user)."""
    key = _source_key() + ("-checked" if CHECKED_VIEWS else "")
    out = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        out.append(("NUMBA_CACHE_DIR", pathlib.Path(os.environ["NUMBA_CACHE_DIR"]), False))
    if os.environ.get("XDG_CACHE_HOME"):
        out.append(("XDG_CACHE_HOME", pathlib.Path(os.environ["XDG_CACHE_HOME"]) / "coopmanip" / "numba" / key, False))
    try:
        out.append(("~/.cache", pathlib.Path.home() / ".cache" / "coopmanip" / "numba" / key, False))
    except (RuntimeError, KeyError):  # no HOME and no password entry
        pass
    try:
        tmp = tempfile.gettempdir()
    except OSError:  # no usable temporary directory at all (tempfile raises FileNotFoundError)
        pass
    else:
        uid = os.getuid() if hasattr(os, "getuid") else "user"
        out.append(("the temporary directory", pathlib.Path(tmp) / f"coopmanip-numba-{uid}" / key, True))
    return out


def _private(folder: pathlib.Path) -> bool:
    """True if ``folder`` belongs to this user and nobody else can write to it.

    Why: numba's cache files are pickles, loaded and run on import. A folder in a shared
    temporary directory that another user created (or can write) could hand us their code.
    """
    if not hasattr(os, "getuid"):
        return True
    st = folder.stat()
    return st.st_uid == os.getuid() and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)


def _writable(folder: pathlib.Path, private: bool = False) -> bool:
    """True if a file can be created in ``folder`` (created if missing; ``private``: see :func:`_private`)."""
    try:
        if private:
            folder.parent.mkdir(mode=0o700, exist_ok=True)
            if not _private(folder.parent):
                return False
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
        return True
    except OSError:
        return False


def _choose() -> tuple[pathlib.Path | None, str | None]:
    """The cache folder (None: none can be written) and the warning to give (None: the preferred one is used)."""
    candidates = _candidates()
    for i, (_, folder, private) in enumerate(candidates):
        if _writable(folder, private):
            if i == 0:
                return folder, None
            passed = ", ".join(f"{what} ({path})" for what, path, _ in candidates[:i])
            return folder, f"coopmanip: cannot write the compiled-kernel cache in {passed}; it is kept in {folder}"
    tried = ", ".join(f"{what} ({path})" for what, path, _ in candidates) or "nothing"
    return None, (f"coopmanip: no writable folder for the compiled-kernel cache (tried {tried}); kernels are compiled "
                  "in memory for this process only")


def cache_dir() -> pathlib.Path | None:
    """Where this process caches its compiled kernels: the folder chosen at import (None: in memory only)."""
    return _CACHE_DIR


def _install_locator(folder: pathlib.Path) -> bool:
    """Serve the tagged functions' cache from ``folder`` through a numba cache locator; False if numba moved it."""
    try:
        from numba.core import caching
        from numba.core.caching import _CacheLocator, _SourceFileBackedLocatorMixin
    except ImportError:
        return False
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)  # renamed in numba 0.68

    class _KeyedCacheLocator(_SourceFileBackedLocatorMixin, _CacheLocator):
        """numba cache locator for the kernels decorated here: the keyed folder chosen at import."""

        def __init__(self, py_func: Callable[..., Any], py_file: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = os.path.join(str(folder), self.get_suitable_cache_subpath(py_file))

        def get_cache_path(self) -> str:
            return self._cache_path

        @classmethod
        def from_function(cls, py_func: Callable[..., Any], py_file: str) -> _KeyedCacheLocator | None:
            if not getattr(py_func, _TAG, False):
                return None  # not ours: numba's own locators decide
            return super().from_function(py_func, py_file)

    classes = getattr(impl, "_locator_classes", None)
    if not isinstance(classes, list):
        return False
    classes[:] = [c for c in classes if c.__name__ != "_KeyedCacheLocator"]  # a re-import replaces its locator
    classes.insert(0, _KeyedCacheLocator)
    return True


_CACHE_DIR, _WARNING = _choose()
if _CACHE_DIR is not None and not _install_locator(_CACHE_DIR):
    numba.config.CACHE_DIR = str(_CACHE_DIR)  # a numba without the locator list: its own user-folder setting
if _WARNING is not None:
    warnings.warn(_WARNING, RuntimeWarning, stacklevel=2)
_CACHE = _CACHE_DIR is not None

_compile = numba.njit(cache=_CACHE, nogil=True, error_model="numpy")
_compile_inline = numba.njit(cache=_CACHE, nogil=True, inline="always", error_model="numpy")


def njit(fn: _F) -> _F:
    """Compile a hot-path kernel: nopython, cached on disk (see the module docstring), no fastmath.

    No fastmath: bit-for-bit reproducibility matters more than the last few percent of speed.
    """
    setattr(fn, _TAG, True)
    return _compile(fn)


def njit_inline(fn: _F) -> _F:
    """As :func:`njit`, and inlined into its compiled callers at numba IR level.

    For the smallest kernels (a few lines of scalar arithmetic on the innermost loops). A call
    between compiled functions costs ~50-150 ns (array arguments are reference counted on entry
    and exit), more than the arithmetic of such a kernel; inlining removes it. Keep these few
    and small (each call site compiles its own copy).
    """
    setattr(fn, _TAG, True)
    return _compile_inline(fn)


__all__ = ["njit", "njit_inline", "cache_dir", "CHECKED_VIEWS"]
