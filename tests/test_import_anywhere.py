"""The package imports and runs on a machine where it cannot write where it would like to.

A service account or a cluster node: the installed package folder is read-only and HOME is
read-only or missing. Then the compiled-kernel cache goes to a private folder in the temporary
directory, or, if nothing can be written at all, the kernels are compiled in memory; either
way with exactly one warning, the environment resets and steps, and the controllers import.

The read-only situation is real, not simulated: as root, the subprocess runs in its own mount
namespace (``unshare -m``) with every mount it could write to remounted read-only (root ignores
permission bits, not a read-only mount); as an ordinary user, permission bits suffice. The
subprocess first tries to write to each place that must be read-only and reports what
happened, so the test fails (instead of passing vacuously) if the sandbox did not hold.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("coopmanip_env", "controllers")

#: Run in the subprocess: write probes, then import, reset + 10 steps, import the controllers
#: (which decorates, and so locates the cache of, every controller kernel), recording every
#: warning. Prints one JSON line.
PROBE = r"""
import json, os, sys, tempfile, warnings

def can_write(folder):
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder):
            pass
        return True
    except OSError:
        return False

must_be_read_only = json.loads(sys.argv[1])
report = {"writable": {p: can_write(p) for p in must_be_read_only}}
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import numpy as np
    import coopmanip_env
    from coopmanip_env.compiled import jit
    env = coopmanip_env.parallel_env("paper-1", sensor_noise_std=0.0)
    env.reset(seed=0)
    for _ in range(10):
        env.step({a: np.zeros(env.action_space(a).shape, dtype=env.action_space(a).dtype) for a in env.agents})
    import controllers.runner
hits = misses = 0
for name, mod in list(sys.modules.items()):
    if name.startswith("coopmanip_env.compiled") or name.startswith("controllers"):
        for obj in vars(mod).values():
            stats = getattr(obj, "stats", None)
            if hasattr(stats, "cache_hits"):
                hits += sum(stats.cache_hits.values())
                misses += sum(stats.cache_misses.values())
cache = jit.cache_dir()
report.update(package=coopmanip_env.__file__, cache=None if cache is None else str(cache), cached=jit._CACHE,
              warnings=[f"{w.category.__name__}: {w.message}" for w in caught], cache_hits=hits, cache_misses=misses)
print("REPORT " + json.dumps(report))
"""


def _copy_read_only(dest: Path) -> Path:
    """A copy of the source packages (no bytecode), with every write bit removed."""
    src = dest / "site"
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    (src / "probe.py").write_text(PROBE)
    for p in [src, *src.rglob("*")]:
        p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    return src


def _make_writable(root: Path) -> None:
    for p in [root, *root.rglob("*")]:
        if not p.is_symlink():
            p.chmod(p.stat().st_mode | stat.S_IWUSR)


def _namespace_works() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("findmnt") is None:
        return False
    try:
        out = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", "mount -o remount,bind,ro / && echo ok"],
                             capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.stdout.strip() == "ok"


def _quoted(args: list[str]) -> str:
    return " ".join("'" + a.replace("'", "'\\''") + "'" for a in args)


def _run(tmp_path: Path, *, home: str, tmpdir_writable: bool, runs: int) -> list[dict]:
    """Run the probe ``runs`` times, one process after the other, in one read-only sandbox."""
    site = _copy_read_only(tmp_path)
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    if home != "/nonexistent":
        Path(home).mkdir()
    root = os.geteuid() == 0
    if root and not _namespace_works():
        pytest.skip("running as root, and no private mount namespace (unshare -m) to make folders read-only in: "
                    "root ignores permission bits, so the read-only situation cannot be made here")
    if not root and not tmpdir_writable:
        pytest.skip("not root: the system temporary directories (/tmp, /var/tmp) cannot be made read-only here")
    # The places that must refuse a write (the probe checks each before anything else).
    read_only = [str(site), str(Path(home) / ".cache")]
    if not tmpdir_writable:
        read_only += [str(tmpdir), "/tmp", "/var/tmp", "/usr/tmp"]
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "COOPMANIP_CHECKED_VIEWS", "NUMBA_DISABLE_JIT")}
    env.update(HOME=home, TMPDIR=str(tmpdir), PYTHONPATH=str(site), MPLBACKEND="Agg")
    python = [sys.executable, str(site / "probe.py"), json.dumps(read_only)]
    lines = [_quoted(python) + " || exit $?"] * runs
    if root:
        # Remount read-only every mount holding one of those places (and, for a missing HOME, the
        # root file system, where it could be created). A writable TMPDIR is first made its own bind
        # mount, which the remounts around it leave alone.
        holders = [str(site), home if Path(home).exists() else "/", "/tmp", "/var/tmp", str(tmpdir)]
        setup = [f"mount --bind {_quoted([str(tmpdir)])} {_quoted([str(tmpdir)])} || exit 96"] if tmpdir_writable else []
        setup.append(f"for p in {_quoted([h for h in holders if h != str(tmpdir) or not tmpdir_writable])}; do "
                     '[ -e "$p" ] || continue; m=$(findmnt -n -o TARGET --target "$p") && '
                     'mount -o remount,bind,ro "$m" || exit 97; done')
        cmd = ["unshare", "-m", "--propagation", "private", "sh", "-c", "\n".join(setup + lines)]
    else:  # an ordinary user: permission bits are enough
        Path(home).chmod(0o555)
        cmd = ["sh", "-c", "\n".join(lines)]
    try:
        out = subprocess.run(cmd, cwd=site, env=env, capture_output=True, text=True, timeout=1500)
    finally:
        _make_writable(tmp_path)
    assert out.returncode == 0, f"exit {out.returncode}\nstdout:\n{out.stdout[-3000:]}\nstderr:\n{out.stderr[-6000:]}"
    reports = [json.loads(line[len("REPORT "):]) for line in out.stdout.splitlines() if line.startswith("REPORT ")]
    assert len(reports) == runs, out.stdout
    assert out.stderr.strip() == "", f"unexpected output on stderr:\n{out.stderr[-3000:]}"
    for r in reports:
        assert not any(r["writable"].values()), f"the sandbox did not make these read-only: {r['writable']}"
        assert Path(r["package"]).is_relative_to(site), f"imported {r['package']}, not the read-only copy"
    return reports


@pytest.mark.slow
def test_nothing_writable_compiles_in_memory_with_one_warning(tmp_path):
    """No HOME, no writable temporary folder: in-memory compilation, one warning, env and controllers work."""
    (r,) = _run(tmp_path, home="/nonexistent", tmpdir_writable=False, runs=1)
    assert r["cache"] is None and r["cached"] is False
    assert len(r["warnings"]) == 1, r["warnings"]
    assert "compiled in memory" in r["warnings"][0] and "RuntimeWarning" in r["warnings"][0]
    assert r["cache_hits"] == 0


@pytest.mark.slow
def test_read_only_home_caches_in_the_temporary_folder_with_one_warning(tmp_path):
    """Read-only HOME: the cache goes to TMPDIR (one warning), and a second process loads it instead of compiling."""
    first, second = _run(tmp_path, home=str(tmp_path / "home"), tmpdir_writable=True, runs=2)
    tmpdir = tmp_path / "tmp"
    for r in (first, second):
        assert r["cached"] is True and Path(r["cache"]).is_relative_to(tmpdir), r["cache"]
        assert len(r["warnings"]) == 1, r["warnings"]
        assert "cannot write the compiled-kernel cache in ~/.cache" in r["warnings"][0]
        assert str(tmpdir) in r["warnings"][0]
    assert first["cache_misses"] > 0 and any(Path(first["cache"]).rglob("*.nbi"))
    assert second["cache_hits"] > 0 and second["cache_misses"] == 0
    cache_root = Path(first["cache"]).parent  # the per-user folder: private to its owner
    assert cache_root.stat().st_uid == os.getuid() and not cache_root.stat().st_mode & 0o077


def test_cache_folder_in_a_shared_temporary_directory_must_be_private(tmp_path):
    """A per-user folder that another user could write is refused: numba's cache files are pickles that get run."""
    from coopmanip_env.compiled import jit

    shared = tmp_path / f"coopmanip-numba-{os.getuid()}"
    shared.mkdir(mode=0o777)
    shared.chmod(0o777)
    assert not jit._writable(shared / "key", private=True)
    shared.chmod(0o700)
    assert jit._writable(shared / "key", private=True)


RELOAD_PROBE = r"""
import json, os
import numba
from numba.core import config
from coopmanip_env.compiled import jit

os.environ["NUMBA_COOPMANIP_TEST_RELOAD"] = "1"  # any change of a NUMBA_ variable makes numba re-read its config
config.reload_config()

@jit.njit
def late(x):
    return x + 1.0

late(1.0)

@numba.njit(cache=True)
def not_ours(x):
    return x + 2.0

print("REPORT " + json.dumps({"ours": late.stats.cache_path, "chosen": str(jit.cache_dir()),
                              "numba_cache_dir": config.CACHE_DIR, "not_ours": not_ours._cache._cache_path}))
"""


def test_kernels_decorated_after_a_numba_config_reload_keep_the_keyed_folder(tmp_path):
    """Numba re-reads its config (resetting its CACHE_DIR) when a NUMBA_ variable changes; the locator does not care.

    Only the kernels decorated by coopmanip's ``njit`` use the keyed folder: another library's
    cached functions keep numba's own locations.
    """
    script = tmp_path / "reload_probe.py"
    script.write_text(RELOAD_PROBE)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "COOPMANIP_CHECKED_VIEWS", "NUMBA_DISABLE_JIT")}
    env.update(XDG_CACHE_HOME=str(tmp_path / "xdg"), PYTHONPATH=os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stderr.strip() == "", out.stderr[-3000:]  # the preferred folder was used: no warning
    r = json.loads(next(line[len("REPORT "):] for line in out.stdout.splitlines() if line.startswith("REPORT ")))
    assert Path(r["chosen"]).is_relative_to(tmp_path / "xdg" / "coopmanip" / "numba")
    assert Path(r["ours"]).is_relative_to(r["chosen"])
    assert r["numba_cache_dir"] == ""  # numba's global setting is not ours to change
    assert not Path(r["not_ours"]).is_relative_to(r["chosen"])
