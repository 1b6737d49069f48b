"""Time ``controllers.runner.simulate`` on a full paper run, without and with monitors.

    python benchmarks/bench_monitors.py [--scenario paper-3] [--controller indirect] [--repeats 5]

Prints the median and the spread of the wall time of ``simulate(scenario, controller)`` (the
default run: compiled loop, traces, metrics) and, when this version of the runner has them,
of ``simulate(..., monitors=True)`` (the same run plus the monitor traces of
:mod:`controllers.monitors`, computed after the run). One untimed call first compiles or loads
the kernels.
"""

from __future__ import annotations

import argparse
import inspect

import numpy as np
from timing import wall_times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-3")
    ap.add_argument("--controller", default="indirect")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    from controllers.runner import simulate

    runs = {"default": lambda: simulate(a.scenario, a.controller)}
    if "monitors" in inspect.signature(simulate).parameters:
        runs["monitors=True"] = lambda: simulate(a.scenario, a.controller, monitors=True)
    for fn in runs.values():
        fn()  # compile or load the kernels
    steps = simulate(a.scenario, a.controller).steps
    print(f"simulate({a.scenario!r}, {a.controller!r}): {steps} steps, {a.repeats} repeats")
    for name, fn in runs.items():
        t = wall_times(fn, a.repeats)
        print(f"  {name:14s} median {np.median(t) * 1e3:8.1f} ms  (min {t.min() * 1e3:.1f}, max {t.max() * 1e3:.1f})")


if __name__ == "__main__":
    main()
