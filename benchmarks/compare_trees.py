"""Side-by-side benchmark of two checkouts of the project on this machine, in one run.

    python benchmarks/compare_trees.py OLD_TREE [NEW_TREE] [--rounds 2] [--no-ppo] [--json PATH]

Runs ``benchmarks/bench_all.py --no-cold --json ...`` of each tree in a fresh process, with that
tree first on ``PYTHONPATH`` (so its own packages are imported, whatever is installed), the two
trees alternating for ``--rounds`` rounds (old, new, old, new, ...) so that a change of load on
a shared machine hits both alike. For every figure that both trees report it prints the median
over the rounds of each, and new / old. NEW_TREE defaults to this checkout.

Each tree's kernels are compiled once before the first round (a warm-up process), so the
figures are those of cached kernels.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent

#: The figures compared: (path in bench_all's JSON, label, unit, "higher" or "lower" is better).
FIGURES = [
    (("pettingzoo_step_us", "median"), "PettingZoo step(), N = 4", "us", "lower"),
    (("batched", "serial", "1", "steps_per_s"), "batched env, 1 thread, B = 1", "steps/s", "higher"),
    (("batched", "serial", "64", "steps_per_s"), "batched env, 1 thread, B = 64", "steps/s", "higher"),
    (("batched", "serial", "1024", "steps_per_s"), "batched env, 1 thread, B = 1024", "steps/s", "higher"),
    (("batched", "serial", "4096", "steps_per_s"), "batched env, 1 thread, B = 4096", "steps/s", "higher"),
    (("batched", "parallel", "1024", "steps_per_s"), "batched env, parallel, B = 1024", "steps/s", "higher"),
    (("batched", "parallel", "4096", "steps_per_s"), "batched env, parallel, B = 4096", "steps/s", "higher"),
    (("closed_loop", "indirect", "api", "rtf"), "paper-3 indirect, user loop", "x real time", "higher"),
    (("closed_loop", "indirect", "api_recorded", "rtf"), "paper-3 indirect, simulate_api", "x real time", "higher"),
    (("closed_loop", "indirect", "compiled", "rtf"), "paper-3 indirect, simulate", "x real time", "higher"),
    (("closed_loop", "indirect", "batch", "rtf_per_core"), "paper-3 indirect, simulate_batch per core", "x real time", "higher"),
    (("closed_loop", "direct", "api", "rtf"), "paper-3 direct, user loop", "x real time", "higher"),
    (("closed_loop", "direct", "api_recorded", "rtf"), "paper-3 direct, simulate_api", "x real time", "higher"),
    (("closed_loop", "direct", "compiled", "rtf"), "paper-3 direct, simulate", "x real time", "higher"),
    (("closed_loop", "direct", "batch", "rtf_per_core"), "paper-3 direct, simulate_batch per core", "x real time", "higher"),
    (("closed_loop_parallel_batch", "indirect", "rtf"), "simulate_batch(parallel), indirect", "x real time", "higher"),
    (("closed_loop_parallel_batch", "direct", "rtf"), "simulate_batch(parallel), direct", "x real time", "higher"),
    (("ppo", "coopmanip_steps_per_s"), "SB3 PPO steps/s, ours", "steps/s", "higher"),
    (("ppo", "null_env_steps_per_s"), "SB3 PPO steps/s, null VecEnv", "steps/s", "higher"),
    (("ppo", "pendulum_steps_per_s"), "SB3 PPO steps/s, Pendulum-v1", "steps/s", "higher"),
    (("peers", "numpy_rk4", "rk4_step_us", "median"), "numpy peer, one body per RK4 step", "us", "lower"),
]


def _get(d: dict, path: tuple) -> float | None:
    for key in path:
        if not isinstance(d, dict) or key not in d:
            return None
        d = d[key]
    return float(d) if isinstance(d, (int, float)) else None


def _run(tree: pathlib.Path, extra: list[str], out: pathlib.Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, str(tree / "benchmarks" / "bench_all.py"), "--no-cold", "--parallel", "--json", str(out), *extra]
    subprocess.run(cmd, env=env, cwd=str(tree), check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


def main(argv: list[str] | None = None) -> int:
    """Run both trees' benchmarks alternately and print the comparison table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=pathlib.Path, help="the checkout to compare against")
    ap.add_argument("new", type=pathlib.Path, nargs="?", default=HERE.parent, help="default: this checkout")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds (default 2)")
    ap.add_argument("--no-ppo", action="store_true", help="skip the SB3 PPO figures")
    ap.add_argument("--quick", action="store_true", help="bench_all's shorter runs")
    ap.add_argument("--json", type=pathlib.Path, default=None, help="write every round's figures here")
    ap.add_argument("--new-results", type=pathlib.Path, default=None,
                    help="also write the new tree's last bench_all results (its results.json) here")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error("--rounds must be >= 1")
    trees = {"old": args.old.resolve(), "new": args.new.resolve()}
    for name, tree in trees.items():
        if not (tree / "benchmarks" / "bench_all.py").is_file():
            ap.error(f"{name} tree {tree} has no benchmarks/bench_all.py")
    extra = (["--no-ppo"] if args.no_ppo else []) + (["--quick"] if args.quick else [])
    runs: dict[str, list[dict]] = {"old": [], "new": []}
    with tempfile.TemporaryDirectory() as tmp:
        for name, tree in trees.items():  # warm-up: compile each tree's kernels into its cache
            print(f"warm-up {name} ({tree})", file=sys.stderr, flush=True)
            _run(tree, ["--quick", "--no-ppo"], pathlib.Path(tmp) / f"warm-{name}.json")
        for r in range(args.rounds):
            for name, tree in trees.items():
                print(f"round {r + 1}/{args.rounds}: {name}", file=sys.stderr, flush=True)
                runs[name].append(_run(tree, extra, pathlib.Path(tmp) / f"{name}-{r}.json"))
        if args.new_results is not None:
            tmp_path = args.new_results.with_suffix(args.new_results.suffix + ".tmp")
            tmp_path.write_text(json.dumps(runs["new"][-1], indent=1))
            tmp_path.replace(args.new_results)
    rows = []
    print(f"{'figure':<46} {'unit':<12} {'old':>12} {'new':>12} {'new/old':>8}")
    for path, label, unit, better in FIGURES:
        old = [v for v in (_get(d, path) for d in runs["old"]) if v is not None]
        new = [v for v in (_get(d, path) for d in runs["new"]) if v is not None]
        if not old or not new:
            continue
        o, n = float(np.median(old)), float(np.median(new))
        ratio = n / o if o else float("nan")
        rows.append({"figure": label, "unit": unit, "better": better, "old": old, "new": new, "old_median": o,
                     "new_median": n, "ratio": ratio})
        print(f"{label:<46} {unit:<12} {o:>12.4g} {n:>12.4g} {ratio:>8.3f}")
    if args.json is not None:
        tmp_path = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp_path.write_text(json.dumps({"old": str(trees["old"]), "new": str(trees["new"]), "rounds": args.rounds,
                                        "figures": rows}, indent=1))
        tmp_path.replace(args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
