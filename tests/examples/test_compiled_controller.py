"""examples/compiled_controller.py: a user's compiled controller through the compiled runner."""

from __future__ import annotations

import importlib.util
import pathlib
import sys

import numpy as np

from controllers.runner import simulate, simulate_api
from coopmanip_env.compiled.control.closed_loop import law_loop

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _load():
    """The example as a module (registered under its name, as an import would: the runner's
    generated loop imports the law's functions by module path, and is then cached on disk)."""
    name = "compiled_controller"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


def test_the_example_runs_and_prints_its_metrics(capsys):
    m = _load().main(["--duration", "5"])
    out = capsys.readouterr().out
    assert "computed torque, paper-1, 500 steps: mean position error" in out and "ran to the end" in out
    assert m["position_error_mm"] < 20.0  # tracks: the reference moves by metres


def test_the_users_law_runs_compiled_and_equals_the_public_api():
    mod = _load()
    kw = dict(duration=2.0)
    fast = simulate("paper-3", mod.ComputedTorque, seed=1, **kw)
    slow = simulate_api("paper-3", mod.ComputedTorque, seed=1, **kw)
    assert fast.steps == slow.steps == 200 and not fast.diverged
    for key in ("commanded", "produced", "delivered", "position_error", "wrench"):
        assert np.array_equal(fast.traces[key], slow.traces[key]), key
    # the law's state is what it commanded: the trace of its state is the commanded wrench
    assert np.array_equal(fast.traces["wrench"], fast.traces["commanded"])
    assert law_loop(mod.update, mod.command).path is not None  # a cached module, not compiled in memory
    # a heavier mass estimate changes the run (the estimate is the law's constant)
    heavy = simulate("paper-3", mod.ComputedTorque.from_env(mod.CoopManipEnv("paper-3"), mass=200.0), seed=1, **kw)
    assert not np.array_equal(heavy.traces["commanded"], fast.traces["commanded"])
