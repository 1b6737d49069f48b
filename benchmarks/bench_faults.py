"""What faults cost on the compiled runner: real-time factor of one run with and without them.

    python benchmarks/bench_faults.py [--scenario paper-2] [--controller indirect] [--repeats 5]

Runs ``controllers.runner.simulate`` (kernels compiled and cached first, by a warm-up run of
each case) on the scenario as given (its own faults: paper-2's loss of effectiveness), with no
faults at all, and with one fault of every kind of docs/faults.md added (a stuck actuator, a
bias, a grasp slip, sensor bias, drift and freeze, a random intermittent loss), and prints the
median over ``--repeats`` runs of simulated seconds per wall second. The machine is shared:
compare figures from the same run.
"""

from __future__ import annotations

import argparse

import numpy as np
from timing import wall_times

import coopmanip_env as cm
from controllers.runner import simulate


def every_kind(base_faults: tuple, duration: float) -> tuple:
    """The scenario's faults plus one of every kind, spread over the run."""
    t = duration
    return tuple(base_faults) + (
        cm.StuckActuator(0.2 * t, 0, axes=(2,), until=0.6 * t),
        cm.WrenchBias(0.3 * t, 2, (0.01, 0.0, -0.01, 0.0, 0.002, 0.0)),
        cm.GraspSlip(0.4 * t, 2, (0.0, 0.02, 0.0), duration=5.0),
        cm.SensorBias(0.25 * t, "p", bias=1e-3),
        cm.SensorBias(0.35 * t, "v", drift=(1e-5, 0.0, 0.0)),
        cm.SensorFreeze(0.5 * t, "w", until=0.5 * t + 0.5),
        cm.IntermittentFault(cm.FaultEvent(0.45 * t, 0, 0.5, until=0.9 * t), period=2.0, duty=0.3, mode="random", seed=1),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-2")
    ap.add_argument("--controller", default="indirect")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    base = cm.make_scenario(args.scenario)
    cases = {"as given": base, "no faults": base.replace(faults=()),
             "every kind": base.replace(faults=every_kind(base.faults, base.duration))}
    print(f"{args.scenario}, {args.controller}, {base.duration:g} s per run, median of {args.repeats}")
    for name, cfg in cases.items():
        res = simulate(cfg, args.controller, seed=0)  # warm-up (compilation, caches)
        walls = wall_times(lambda cfg=cfg: simulate(cfg, args.controller, seed=0), args.repeats)
        rtf = res.steps * cfg.dt / float(np.median(walls))
        outcome = "kept" if not res.diverged else f"lost at step {res.steps}"
        print(f"  {name:<11} {rtf:8.0f} x real time  ({outcome}, {len(cfg.faults)} faults)")


if __name__ == "__main__":
    main()
