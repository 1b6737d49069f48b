"""Output folders that are complete or say they are not.

Every file a command writes goes to a temporary name in the same folder and is renamed over its
final name when it is whole (``os.replace`` is atomic on one file system), so a reader never sees
half a file. Beside the files, ``manifest.json`` records the command, the configuration, the
package versions, the git revision, every file written with its size and SHA-256, and a status:

======================  ==================================================================
``status``              meaning
======================  ==================================================================
``running``             the command has not finished (or was killed without a chance to say so)
``complete``            every output of the command is written
``partial``             interrupted (Ctrl-C, SIGTERM) or failed: ``files`` lists what was written,
                        ``stale`` what an earlier run left that this one did not rewrite
======================  ==================================================================

Only ``complete`` means complete. A folder that held an earlier run's outputs is marked
``running`` before anything is rewritten, so an interrupted run cannot leave the old
``results.json`` looking like the answer to the new command.

Usage::

    with OutputFolder(out, command=sys.argv, config={"seeds": 3}) as out:
        out.write_json("results.json", records)
        out.save_figure("tracking.png", fig)
        with out.target("model.zip") as tmp:   # for writers that want a path
            model.save(tmp)
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import math
import os
import pathlib
import platform
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from importlib import metadata
from typing import IO, Any

__all__ = ["MANIFEST", "OutputFolder", "atomic_target", "git_revision", "package_versions", "read_manifest"]

MANIFEST = "manifest.json"
#: distributions whose versions a manifest records (those installed)
PACKAGES = ("coopmanip", "numpy", "numba", "scipy", "matplotlib", "gymnasium", "pettingzoo", "torch",
            "stable-baselines3", "ray")


def package_versions(packages: Sequence[str] = PACKAGES) -> dict[str, str]:
    """``{distribution: version}`` for the installed ones among ``packages``, plus ``python``."""
    out = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def git_revision(where: pathlib.Path | None = None) -> dict[str, Any] | None:
    """``{"commit": sha, "dirty": bool}`` of the checkout holding this package (or ``where``);
    None when it is not a git checkout (an installed wheel) or git is missing."""
    root = pathlib.Path(where) if where is not None else pathlib.Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": sha, "dirty": bool(dirty)}


def _jsonable(obj: Any) -> Any:
    """``obj`` as JSON values: numpy scalars and arrays as numbers and lists, non-finite floats as
    strings (JSON has no NaN), paths and other objects by ``str``."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy arrays and scalars
        return _jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)


def _temp_name(path: pathlib.Path) -> pathlib.Path:
    # same folder (same file system, so the rename is atomic) and same suffix (writers such as
    # matplotlib and stable-baselines3 read the format from it)
    return path.with_name(f".{path.stem}.partial-{os.getpid()}{path.suffix}")


@contextlib.contextmanager
def atomic_target(path: str | os.PathLike) -> Iterator[pathlib.Path]:
    """A temporary path to write ``path`` through: renamed onto ``path`` when the block ends
    normally, deleted when it raises (``path`` itself is then untouched)."""
    final = pathlib.Path(path)
    tmp = _temp_name(final)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"nothing was written to {tmp} for {final}")
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()


def _digest(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_manifest(folder: str | os.PathLike) -> dict | None:
    """The manifest of ``folder`` (None if it has none or it is unreadable)."""
    try:
        return json.loads((pathlib.Path(folder) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None


class OutputFolder:
    """The outputs of one command in ``folder``, written atomically, with a manifest.

    ``command``: the command line (default ``sys.argv``); ``config``: what the outputs depend on
    (JSON-able after conversion of numpy values). Use as a context manager: entering marks the
    folder ``running``; leaving normally marks it ``complete``; an exception (Ctrl-C included)
    marks it ``partial``, says so on standard error and propagates.
    """

    def __init__(self, folder: str | os.PathLike, command: Sequence[str] | None = None,
                 config: Mapping[str, Any] | None = None) -> None:
        self.path = pathlib.Path(folder)
        self.command = list(sys.argv if command is None else command)
        self.config = dict(config or {})
        self.files: dict[str, dict[str, Any]] = {}
        self._earlier: list[str] = []
        self._manifest: dict[str, Any] = {}

    # -- the manifest ---------------------------------------------------------------------
    def _write_manifest(self) -> None:
        with atomic_target(self.path / MANIFEST) as tmp:
            tmp.write_text(json.dumps(_jsonable(self._manifest), indent=2) + "\n")

    def _update(self, **fields: Any) -> None:
        stale = [f for f in self._earlier if f not in self.files]
        self._manifest.update(fields, files=self.files, stale=stale)
        self._write_manifest()

    def __enter__(self) -> OutputFolder:
        self.path.mkdir(parents=True, exist_ok=True)
        earlier = read_manifest(self.path)
        if earlier is not None:
            self._earlier = sorted(set(earlier.get("files", {})) | set(earlier.get("stale", [])))
        else:  # files of a folder written before manifests existed, or by hand
            self._earlier = sorted(p.name for p in self.path.iterdir() if p.is_file() and not p.name.startswith("."))
        self._manifest = {
            "status": "running",
            "command": self.command,
            "config": self.config,
            "versions": package_versions(),
            "git": git_revision(),
            "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        }
        try:
            self._update()
        except BaseException as exc:  # e.g. Ctrl-C just after "running" was written: __exit__ would not run
            self.__exit__(type(exc), exc, exc.__traceback__)
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: Any) -> None:
        finished = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        if exc_type is None:
            self._update(status="complete", finished=finished)
            return
        why = "interrupted" if issubclass(exc_type, KeyboardInterrupt) else f"failed: {exc_type.__name__}: {exc}"
        self._update(status="partial", finished=finished, reason=why)
        stale = self._manifest["stale"]
        print(f"\n{why}; {self.path}/ is PARTIAL: {len(self.files)} file(s) written"
              + (f", {len(stale)} left from an earlier run ({', '.join(stale[:5])}{' ...' if len(stale) > 5 else ''})"
                 if stale else "")
              + f" (see {self.path / MANIFEST})", file=sys.stderr, flush=True)

    # -- writing ----------------------------------------------------------------------------
    def _record(self, name: str) -> pathlib.Path:
        final = self.path / name
        self.files[name] = {"bytes": final.stat().st_size, "sha256": _digest(final)}
        self._update()
        return final

    def record(self, name: str) -> pathlib.Path:
        """Record ``name``, a file the command wrote in place rather than through :meth:`target`
        (e.g. a log appended while it runs, so that it can be watched), with its size and digest now."""
        if not (self.path / name).is_file():
            raise FileNotFoundError(f"OutputFolder.record: {self.path / name} is not a file")
        return self._record(name)

    @contextlib.contextmanager
    def target(self, name: str) -> Iterator[pathlib.Path]:
        """A temporary path for ``name`` (a file in the folder, subfolders allowed): renamed and
        recorded when the block ends normally."""
        final = self.path / name
        final.parent.mkdir(parents=True, exist_ok=True)
        with atomic_target(final) as tmp:
            yield tmp
        self._record(name)

    @contextlib.contextmanager
    def open(self, name: str, mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
        """``open`` on a temporary file, renamed onto ``name`` when the block ends normally."""
        if not any(m in mode for m in "wx"):
            raise ValueError(f"OutputFolder.open writes a new file: mode must contain 'w' or 'x', got {mode!r}")
        with self.target(name) as tmp, open(tmp, mode, **kwargs) as fh:
            yield fh

    def write_text(self, name: str, text: str) -> pathlib.Path:
        """Write ``text`` to ``name``; returns its final path."""
        with self.target(name) as tmp:
            tmp.write_text(text)
        return self.path / name

    def write_json(self, name: str, obj: Any, indent: int | None = 2) -> pathlib.Path:
        """Write ``obj`` as JSON (numpy values converted) to ``name``; returns its final path."""
        return self.write_text(name, json.dumps(_jsonable(obj), indent=indent) + "\n")

    def save_figure(self, name: str, fig: Any, **savefig_kwargs: Any) -> pathlib.Path:
        """``fig.savefig`` to ``name`` (format from its suffix); returns its final path. The
        figure is not closed."""
        with self.target(name) as tmp:
            fig.savefig(tmp, **savefig_kwargs)
        return self.path / name
