"""Run policies on scenarios over several seeds and summarize the metrics of docs/mathematics.md section 7.4
(``coopmanip evaluate``).

::

    coopmanip evaluate --policy indirect --scenario paper-1 --episodes 3 --out results/eval
    coopmanip evaluate --policy rl --scenario paper-1 paper-2 --episodes 3 --out results/eval
    coopmanip evaluate --policy runs/ppo1 --scenario paper-1 --duration 40 --out results/eval
    coopmanip evaluate --policy mypackage.mymodule:MyController --scenario paper-1 --out results/eval

Policies: :mod:`baselines.study.policies` (the controllers' registry, ``zero``, ``rl``, a model
directory, or ``package.module:ClassName`` for a user's ScriptedPolicy subclass, whose records
are named by its ``name`` attribute or its class name). A fixed seed gives the same record every time.

Each record has the keys of :meth:`controllers.runner.RunResult.record` (``scenario``,
``controller``, ``seed``, ``position_error_mm``, ``orientation_error``, ``orientation_error_1e3``,
``fuel_force``, ``fuel_torque``, ``max_position_error_mm``, ``diverged``, ``reason``,
``controller_alarm``, ``duration``, ``steps``) plus ``policy`` (as asked for), ``period`` (the
policy's control period [s]), ``success`` (= not diverged), ``episode_return`` (the plain
environment's team reward at the evaluated scenario's settings, summed over the policy's control
steps: :func:`coopmanip_env.rl_mode.team_rewards` of the run's traces) and ``faults`` (the
fault schedule run, ``[time, agent, efficiency (6)]`` each).

**Held-out faults** (``faults="heldout"``, ``coopmanip evaluate --faults heldout``): each seed
draws its own schedule (:func:`heldout_faults`, generator seeded by the seed), replacing the
scenario's: two distinct agents lose effectiveness at one time uniform in [0.3, 0.7] of the
run, each axis' efficiency uniform in [0.2, 0.6]. The RL training randomization
(:data:`baselines.hyperparams.MARL_DEFAULTS`) never draws two faults at once nor an efficiency
below 0.3, so these schedules are outside what a policy was trained on; seeds then vary the
faults, not only the sensor noise. The summary gives, per
(scenario, policy), the success rate and every metric's mean, spread, median and confidence
interval over the seeds (:mod:`baselines.study.stats`). Files written to OUT: ``records.json``
and ``summary.json``; the table is printed.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from baselines.study.outputs import OutputFolder
from baselines.study.policies import load_policy, policy_name, policy_period, run_policy
from baselines.study.stats import summarize_groups
from coopmanip_env.rl_mode import team_rewards
from coopmanip_env.scenario import FaultEvent, make_scenario

__all__ = ["METRICS", "RECORD_KEYS", "FAULT_SOURCES", "heldout_faults", "episode_overrides",
           "run_episode", "evaluate", "summarize", "markdown_table", "write_results", "load_policy"]

#: the metrics summarised over seeds
METRICS = ("position_error_mm", "orientation_error_1e3", "orientation_error", "fuel_force", "fuel_torque",
           "max_position_error_mm", "duration", "episode_return")
#: where an evaluation's faults come from: the scenario's own schedule, or one held-out draw per seed
FAULT_SOURCES = ("scenario", "heldout")
#: the keys every record has (those of RunResult.record plus policy, period, success)
RECORD_KEYS = (
    "scenario", "controller", "seed", "position_error_mm", "orientation_error", "orientation_error_1e3", "fuel_force",
    "fuel_torque", "max_position_error_mm", "diverged", "reason", "controller_alarm", "duration", "steps", "policy", "period",
    "success", "episode_return", "faults",
)


def heldout_faults(n_agents: int, duration: float, seed: int) -> tuple[FaultEvent, ...]:
    """The held-out fault schedule of ``seed`` (module docstring): two distinct agents (one if
    N = 1) at one time uniform in [0.3, 0.7] ``duration`` [s], per-axis efficiencies uniform in [0.2, 0.6]."""
    rng = np.random.default_rng([20261218, int(seed)])
    agents = rng.choice(n_agents, size=min(2, n_agents), replace=False)
    t = float(rng.uniform(0.3, 0.7) * duration)
    return tuple(FaultEvent(t, int(i), tuple(float(x) for x in rng.uniform(0.2, 0.6, 6))) for i in sorted(agents))


def episode_overrides(scenario: str, seed: int, faults: str = "scenario", **overrides: Any) -> dict:
    """The scenario overrides of the episode of ``seed``: ``overrides``, plus the held-out draw
    of ``seed`` as ``faults`` with ``faults="heldout"`` (one of :data:`FAULT_SOURCES`)."""
    if faults not in FAULT_SOURCES:
        raise ValueError(f"faults must be one of {FAULT_SOURCES}, got {faults!r}")
    if faults == "scenario":
        return dict(overrides)
    cfg = make_scenario(scenario, **overrides)
    return {**overrides, "faults": heldout_faults(cfg.n_agents, cfg.duration, seed)}


def run_episode(policy: Any, scenario: str, seed: int, faults: str = "scenario", **overrides: Any) -> tuple[dict, Any]:
    """(record, RunResult) of one episode of a loaded policy (:func:`load_policy`); ``faults``
    one of :data:`FAULT_SOURCES` (:func:`episode_overrides`)."""
    overrides = episode_overrides(scenario, seed, faults, **overrides)
    cfg = make_scenario(scenario, **overrides)
    res = run_policy(policy, scenario, seed, **overrides)
    rec = res.record()
    tr = res.traces
    ret = float(team_rewards(tr["position_error"], tr["orientation_error"], tr["produced"], cfg).sum())
    rec.update(policy=policy_name(policy), period=policy_period(policy, scenario, **overrides), success=not rec["diverged"],
               episode_return=ret)
    out = _jsonable(rec)
    out["faults"] = [_fault_record(f) for f in cfg.faults]
    return out, res


def _fault_record(fault: Any) -> Any:
    """A fault as JSON: ``[time, agent, efficiencies]`` for a loss of effectiveness, else its
    kind and fields (``{"kind": "StuckActuator", "time": ..., ...}``)."""
    if isinstance(fault, FaultEvent):
        return [fault.time, fault.agent, list(np.broadcast_to(fault.efficiency, (6,)))]
    fields = {f.name: getattr(fault, f.name) for f in dataclasses.fields(fault)}
    return {"kind": type(fault).__name__, **{k: _fault_record(v) if dataclasses.is_dataclass(v) else v
                                              for k, v in fields.items()}}


def evaluate(policy: Any, scenario: str, episodes: int = 1, seed0: int = 0, keep_traces: bool = False,
             faults: str = "scenario", **overrides: Any) -> tuple[list[dict], list]:
    """Records of ``episodes`` runs with seeds ``seed0, seed0 + 1, ...`` (and their RunResults if asked).

    ``policy`` is a name, a model directory or ``"package.module:ClassName"`` (loaded by
    :func:`load_policy`), or a loaded policy (e.g. a ScriptedPolicy subclass)."""
    if isinstance(policy, str) or isinstance(policy, Path):
        policy = load_policy(str(policy))
    records, results = [], []
    for k in range(int(episodes)):
        rec, res = run_episode(policy, scenario, seed0 + k, faults=faults, **overrides)
        records.append(rec)
        if keep_traces:
            results.append(res)
    return records, results


def summarize(records: list[dict]) -> list[dict]:
    """Per (scenario, policy): n, period, success rate, and each metric's ``_mean``, ``_std``,
    ``_median``, ``_ci_low``, ``_ci_high`` over the seeds (:func:`baselines.study.stats.summarize_values`)."""
    out = []
    for (scen, pol), rs, stats in summarize_groups(records, ("scenario", "policy"), METRICS):
        s: dict[str, Any] = {"scenario": scen, "policy": pol, "controller": rs[0]["controller"], "period": rs[0]["period"],
                             "n": len(rs)}
        s["success_rate"] = float(np.mean([r["success"] for r in rs]))
        for m in METRICS:
            s.update(stats[m].as_dict(m))
        out.append(s)
    return out


#: the metrics of the table's columns, in order
_TABLE_METRICS = ("position_error_mm", "max_position_error_mm", "orientation_error_1e3", "fuel_force", "fuel_torque",
                  "episode_return")


def _fmt(mean: float, std: float, n: int) -> str:
    if not np.isfinite(mean):
        return "nan"
    digits = 3 if abs(mean) < 10 else 1
    txt = f"{mean:.{digits}g}" if abs(mean) < 10 else f"{mean:.{digits}f}"
    return txt + (f" ± {std:.2g}" if n > 1 else "")


def markdown_table(summary: list[dict]) -> str:
    """The summary as a markdown table (mean ± spread over seeds)."""
    cols = ("policy", "period [s]", "scenario", "pos. err [mm]", "max pos. err [mm]", "orient. err [1e-3]", "fuel force [N^2 s]",
            "fuel torque [N^2 m^2 s]", "return", "success", "n")
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join(["---"] * len(cols)) + "|"]
    for s in summary:
        n = s["n"]
        cells = [s["policy"], f"{s['period']:g}", s["scenario"]]
        cells += [_fmt(s[m + "_mean"], s[m + "_std"], n) for m in _TABLE_METRICS]
        cells += [f"{s['success_rate']:.0%}", str(n)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (np.floating, np.integer, np.bool_)):
            v = v.item()
        if isinstance(v, float) and not np.isfinite(v):
            v = None if np.isnan(v) else ("inf" if v > 0 else "-inf")
        out[k] = v
    return out


def write_results(out: OutputFolder, records: list[dict], summary: list[dict]) -> None:
    """``records.json`` and ``summary.json`` in ``out`` (each written atomically)."""
    out.write_text("records.json", json.dumps(records, indent=2) + "\n")
    out.write_text("summary.json", json.dumps([_jsonable(s) for s in summary], indent=2) + "\n")
