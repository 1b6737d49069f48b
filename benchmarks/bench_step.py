"""Time one ``env.step()`` of the paper-1 environment (N = 4, random actions).

    python benchmarks/bench_step.py [--steps 20000] [--warmup 500] [--seed 0] [--cold]

Prints the median and the 10th / 90th percentiles of the wall time of a single ``step`` call
(actions sampled from the action space beforehand, so sampling is not timed; the episode is
reset, untimed, whenever it ends), then the first-call time of ``reset`` + ``step`` in a fresh
Python process (import excluded: numba compiles or loads its on-disk cache on that first call).
With ``--cold`` it also measures a cold start: the fresh process gets an empty temporary
``NUMBA_CACHE_DIR``, so everything is compiled (the project's own cache is not touched).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

FIRST_CALL = r"""
import time
t0 = time.perf_counter()
import coopmanip_env
t1 = time.perf_counter()
env = coopmanip_env.parallel_env("paper-1", n_agents=4)
t2 = time.perf_counter()
obs, infos = env.reset(seed=0)
t3 = time.perf_counter()
env.step({a: env.action_space(a).sample() * 0.01 for a in env.agents})
t4 = time.perf_counter()
print(f"{t1 - t0:.4f} {t2 - t1:.4f} {t3 - t2:.4f} {t4 - t3:.4f}")
"""


def first_call_times(cache_dir: str | None = None) -> tuple[float, float, float, float]:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", FIRST_CALL], check=True, capture_output=True, text=True, env=env)
    return tuple(float(v) for v in out.stdout.split())  # type: ignore[return-value]


def step_times(n_steps: int, warmup: int, seed: int) -> np.ndarray:
    import coopmanip_env

    env = coopmanip_env.parallel_env("paper-1", n_agents=4)
    env.reset(seed=seed)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(seed + i)
    # raw action boxes are unbounded, so sample() draws N(0, 1) wrenches [N, N m]: scale them to
    # keep the object near the reference for the whole benchmark (fewer untimed resets)
    acts = [{a: 0.05 * env.action_space(a).sample() for a in env.possible_agents} for _ in range(n_steps + warmup)]
    times = np.empty(n_steps)
    perf = time.perf_counter
    for k, act in enumerate(acts):
        if not env.agents:
            env.reset()
        t0 = perf()
        env.step(act)
        t1 = perf()
        if k >= warmup:
            times[k - warmup] = t1 - t0
    return times


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--warmup", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cold", action="store_true", help="also time a cold start (compile everything, ~30-60 s)")
    args = ap.parse_args(argv)

    t = step_times(args.steps, args.warmup, args.seed) * 1e6
    p10, p50, p90 = np.percentile(t, [10, 50, 90])
    print(f"paper-1, N = 4, {args.steps} timed steps after {args.warmup} warm-up steps")
    print(f"  env.step(): median {p50:.1f} us   p10 {p10:.1f} us   p90 {p90:.1f} us   "
          f"(mean {t.mean():.1f} us, {1e6 / p50:.0f} steps/s, {1e6 / p50 * 0.01:.0f}x real time at dt = 0.01 s)")
    runs = [("fresh process, numba cache as found on disk", None)]
    tmp = tempfile.TemporaryDirectory() if args.cold else None
    if tmp is not None:
        runs.append(("fresh process, empty numba cache (cold compile)", tmp.name))
    for label, cache_dir in runs:
        imp, ctor, reset, step = first_call_times(cache_dir)
        print(f"{label}:")
        print(f"  import {imp * 1e3:.0f} ms, construct {ctor * 1e3:.1f} ms, first reset {reset * 1e3:.1f} ms, "
              f"first step {step * 1e3:.1f} ms  (reset + step: {(reset + step) * 1e3:.1f} ms)")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
