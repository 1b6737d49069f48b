"""Every policy against every paper scenario, as a table and plots (``coopmanip compare``).

::

    coopmanip compare --episodes 3 --out results/compare
    coopmanip compare --episodes 1 --duration 60 --policies zero indirect rl --out /tmp/cmp
    coopmanip compare --policies indirect mypackage.mymodule:MyController --scenarios paper-1 --out /tmp/cmp

Runs :func:`baselines.study.evaluate.evaluate` for each policy (any that
:func:`baselines.study.policies.load_policy` loads; default: zero, nominal, indirect,
direct, rl) on each scenario (default: paper-1, paper-2, paper-3) with seeds ``seed ..
seed + K - 1``; prints the markdown table (mean ± spread over seeds, each policy's control period)
and writes to OUT: ``table.md``, ``records.json``, ``summary.json`` and, per scenario,
``tracking_<scenario>.png`` (position and orientation error against time of every policy,
first seed, fault times dashed).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import numpy as np

from baselines.study.evaluate import episode_overrides, evaluate, markdown_table, summarize, write_results
from baselines.study.outputs import OutputFolder
from baselines.study.policies import load_policy
from coopmanip_env.scenario import make_scenario

#: the table's policies, in its order
POLICIES = ("zero", "nominal", "indirect", "direct", "rl")
SCENARIOS = ("paper-1", "paper-2", "paper-3")


def plot_tracking(out: OutputFolder, file_name: str, scenario: str, runs: dict[str, Any], **overrides: Any) -> Path:
    """Position error [mm] and orientation error of each policy's run against time (log scale);
    the fault times of the scenario with ``overrides`` (the runs' episode) dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.2), dpi=100, sharex=True)
    for name, res in runs.items():
        tr = res.traces
        t = np.asarray(tr["t"])
        label = f"{name} ({'diverged' if res.diverged else 'ok'})"
        axes[0].semilogy(t, np.maximum(1e3 * np.asarray(tr["position_error"]), 1e-4), lw=0.9, label=label)
        axes[1].semilogy(t, np.maximum(np.asarray(tr["orientation_error"]), 1e-7), lw=0.9, label=label)
    cfg = make_scenario(scenario, **overrides)
    for ax in axes:
        for ev in cfg.faults:
            ax.axvline(ev.time, color="k", ls="--", lw=0.8)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("|p~| [mm]")
    axes[1].set_ylabel("|sigma~| [-]")
    axes[1].set_xlabel("t [s]")
    axes[0].set_title(f"{scenario}: tracking error (seed {next(iter(runs.values())).seed if runs else 0})", fontsize=10)
    axes[0].legend(fontsize=7, ncol=3, loc="upper left")
    fig.tight_layout()
    path = out.save_figure(file_name, fig)
    plt.close(fig)
    return path


def compare(
    policies: tuple[str, ...] = POLICIES, scenarios: tuple[str, ...] = SCENARIOS, episodes: int = 1, seed0: int = 0,
    out: Path | None = None, command: list[str] | None = None, faults: str = "scenario", **overrides: Any,
) -> tuple[list[dict], list[dict], str]:
    """(records, summary, markdown table); writes files to ``out`` if given (atomically, with
    ``manifest.json``: :class:`baselines.study.outputs.OutputFolder`, ``command`` recorded there).
    ``faults``: each scenario's own schedule, or ``"heldout"``: one draw per seed
    (:func:`baselines.study.evaluate.heldout_faults`, the same draws for every policy).
    A policy that cannot be loaded (an unknown name or no model directory, or stable-baselines3
    missing for an RL one) is skipped with a message; an import path that names no ScriptedPolicy
    subclass raises :class:`controllers.registry.ControllerSpecError` before any run."""
    loaded = {}
    for spec in policies:
        try:
            loaded[spec] = load_policy(spec)
        except (ImportError, FileNotFoundError) as exc:
            print(f"skipping policy {spec!r}: {exc}")
    config = {"policies": list(policies), "scenarios": list(scenarios), "episodes": episodes, "seed": seed0,
              "faults": faults, "overrides": overrides}
    with contextlib.ExitStack() as stack:
        folder = stack.enter_context(OutputFolder(out, command=command, config=config)) if out is not None else None
        records: list[dict] = []
        for scen in scenarios:
            runs = {}
            for pol in loaded.values():
                recs, results = evaluate(pol, scen, episodes, seed0, keep_traces=True, faults=faults, **overrides)
                records.extend(recs)
                runs[recs[0]["policy"]] = results[0]
            if folder is not None and runs:  # the first seed's episode, with every policy
                plot_tracking(folder, f"tracking_{scen}.png", scen, runs, **episode_overrides(scen, seed0, faults, **overrides))
        summary = summarize(records)
        table = markdown_table(summary)
        if folder is not None:
            write_results(folder, records, summary)
            folder.write_text("table.md", table + "\n")
    return records, summary, table
