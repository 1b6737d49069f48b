"""The kernels' unit tests, rerun where every scratch view checks its range.

The fast compiled views (:mod:`coopmanip_env.compiled.views`) do not check offsets: a wrong
offset reads or writes a neighbouring block silently. So the unit tests of the kernels (the
tests marked ``kernel``) run twice more, each in a fresh process, since both modes are chosen at
import: as plain Python (``NUMBA_DISABLE_JIT=1``, where every view is an ordinary checked
slice) and compiled with checked views (``COOPMANIP_CHECKED_VIEWS=1``). An offset past the end
of its buffer then raises IndexError and fails a test.

To put a test file in the subset, mark it ``pytestmark = pytest.mark.kernel`` (or mark single
tests). Keep the subset fast as plain Python: a plain-Python kernel is ~100-1000x slower.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
KERNEL_TEST_DIRS = ("tests/coopmanip_env", "tests/controllers")

#: Long integrations (1e5-1e6 RK4 steps: minutes as plain Python); they run compiled, with checked views too.
TOO_LONG_AS_PLAIN_PYTHON = (
    "tests/coopmanip_env/test_dynamics.py::test_free_tumble_conserves_energy_and_momenta",
    "tests/coopmanip_env/test_dynamics.py::test_attitude_stays_on_SO3_over_a_million_steps",
)

MODES = {
    "plain-python": {"NUMBA_DISABLE_JIT": "1"},
    "checked-views": {"COOPMANIP_CHECKED_VIEWS": "1"},
}


def _env(mode: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_DISABLE_JIT", "COOPMANIP_CHECKED_VIEWS")}
    env.update(MODES[mode], MPLBACKEND="Agg")
    return env


def _kernel_test_files() -> list[str]:
    """The test files that mark some of their tests ``kernel``."""
    files = sorted(p for d in KERNEL_TEST_DIRS for p in (REPO / d).glob("test_*.py") if "mark.kernel" in p.read_text())
    return [p.relative_to(REPO).as_posix() for p in files]


def test_the_kernel_subset_covers_the_plant_kernels():
    files = _kernel_test_files()
    for name in ("test_so3.py", "test_dynamics.py", "test_actuation.py"):
        assert f"tests/coopmanip_env/{name}" in files, files


@pytest.mark.slow
@pytest.mark.parametrize("mode", sorted(MODES))
def test_kernel_unit_tests_pass_with_checked_views(mode):
    args = [sys.executable, "-m", "pytest", "-q", "-p", "no:randomly", "-p", "no:cacheprovider", "-n", "0",
            "-m", "kernel", *_kernel_test_files()]
    if mode == "plain-python":
        args += [f"--deselect={t}" for t in TOO_LONG_AS_PLAIN_PYTHON]
    out = subprocess.run(args, cwd=REPO, env=_env(mode), capture_output=True, text=True, timeout=1200)
    tail = out.stdout[-6000:] + out.stderr[-3000:]
    assert out.returncode == 0, f"kernel unit tests failed in mode {mode}:\n{tail}"
    passed = re.search(r"(\d+) passed", out.stdout)
    assert passed and int(passed.group(1)) >= 40, f"too few kernel tests ran in mode {mode}:\n{tail}"


#: Kernels whose views leave their buffer of 9 numbers (each should raise IndexError when
#: checked), and one in-range use (checks the views still read the right numbers).
WRONG_OFFSETS = textwrap.dedent("""
    import json, sys
    import numpy as np
    from coopmanip_env.compiled.jit import njit
    from coopmanip_env.compiled.layout import Block
    from coopmanip_env.compiled.views import block_matrix, matrix_view, row_view, vector_view

    PAST_END = Block(4, 6, 2, 3)  # [4, 10) of a buffer of 9

    @njit
    def matrix_past_end(buf):
        return matrix_view(buf, 4, 2, 3)[1, 2]

    @njit
    def negative_offset(buf):
        return vector_view(buf, -1, 3)[0]

    @njit
    def vector_past_end(buf):
        return vector_view(buf, 7, 3)[0]

    @njit
    def block_past_end(buf):
        return block_matrix(buf, PAST_END)[0, 0]

    @njit
    def row_past_end(A):
        return row_view(A, 3)[0]

    @njit
    def in_range(buf):
        return matrix_view(buf, 3, 2, 3)[1, 2] + vector_view(buf, 8, 1)[0]

    buf = np.arange(9.0)
    A = buf.reshape(3, 3)
    out = {"in_range": in_range(buf)}
    for name, f, arg in [("matrix_past_end", matrix_past_end, buf), ("negative_offset", negative_offset, buf),
                         ("vector_past_end", vector_past_end, buf), ("block_past_end", block_past_end, buf),
                         ("row_past_end", row_past_end, A)]:
        try:
            out[name] = repr(f(arg))
        except IndexError as e:
            out[name] = "IndexError: " + str(e)
    print("REPORT " + json.dumps(out))
""")


@pytest.mark.parametrize("mode", sorted(MODES))
def test_a_view_past_its_buffer_raises_index_error(mode, tmp_path):
    import json

    script = tmp_path / "wrong_offsets.py"
    script.write_text(WRONG_OFFSETS)
    env = _env(mode)
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")  # these throwaway kernels stay out of the project's cache
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(next(line[len("REPORT "):] for line in out.stdout.splitlines() if line.startswith("REPORT ")))
    assert report.pop("in_range") == 8.0 + 8.0  # buf[3 + 1 * 3 + 2] + buf[8]
    for name, result in report.items():
        assert result.startswith("IndexError"), f"{mode}: {name} returned {result} instead of raising IndexError"
