"""``coopmanip evaluate``: run a policy on a scenario for several seeds and report SPEC 7 metrics.

::

    coopmanip evaluate --policy indirect --scenario paper-1 --episodes 3 --out results/eval
    coopmanip evaluate --policy rl --scenario paper-1 paper-2 --episodes 3 --out results/eval
    coopmanip evaluate --policy runs/ppo1 --scenario paper-1 --duration 40 --out results/eval

Policies: ``zero`` (no wrench at all), ``nominal``, ``indirect``, ``direct`` (scripted, from
:mod:`controllers`), ``rl`` (the shipped policy, :data:`SHIPPED_POLICY`) or the path of a model
directory written by ``coopmanip train``.

Scripted policies run through :func:`controllers.runner.simulate` (the compiled loop) when it
supports them, otherwise :func:`controllers.runner.simulate_api`; RL policies through the public
PettingZoo API with :class:`coopmanip_env.metrics.MetricsRecorder` and deterministic actions, at
their own control period (the run config's ``dt``, ``physics_substeps``, ``action_mode`` and
``action_scale``; everything else is the evaluated scenario's). A fixed seed gives the same
record every time.

Each record has the keys of :meth:`controllers.runner.RunResult.record` (``scenario``,
``controller``, ``seed``, ``position_error_mm``, ``orientation_error``, ``orientation_error_1e3``,
``fuel_force``, ``fuel_torque``, ``max_position_error_mm``, ``diverged``, ``reason``,
``controller_alarm``, ``duration``, ``steps``) plus ``policy`` (as asked for), ``period`` (the policy's control period
[s]) and ``success`` (= not diverged). The summary gives, per (scenario, policy), the mean and the
standard deviation over the seeds of every metric and the success rate. Files written to OUT:
``records.json`` and ``summary.json``; the table is printed.
"""

from __future__ import annotations

import argparse
import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import ScriptedPolicy
from coopmanip_env.env import CoopManipEnv
from coopmanip_env.metrics import MetricsRecorder
from coopmanip_env.scenario import make_scenario

#: the shipped baseline policy (``--policy rl``)
SHIPPED_POLICY = Path(__file__).resolve().parent / "policies" / "ppo-centralized-paper-1"
SCRIPTED = ("zero", "nominal", "indirect", "direct")
#: the metrics summarised over seeds
METRICS = ("position_error_mm", "orientation_error_1e3", "orientation_error", "fuel_force", "fuel_torque", "max_position_error_mm", "duration")
#: the keys every record has (those of RunResult.record plus policy, period, success)
RECORD_KEYS = (
    "scenario", "controller", "seed", "position_error_mm", "orientation_error", "orientation_error_1e3", "fuel_force",
    "fuel_torque", "max_position_error_mm", "diverged", "reason", "controller_alarm", "duration", "steps", "policy", "period", "success",
)


class ZeroPolicy(ScriptedPolicy):
    """Commands no wrench at all (the floor every controller must beat)."""

    name = "zero"

    def reset(self, observations: dict, infos: dict | None = None) -> None:
        pass

    def __call__(self, observations: dict) -> dict:
        return {a: np.zeros(6) for a in self.agents}


# -----------------------------------------------------------------------------------------
# RL policies
# -----------------------------------------------------------------------------------------
class RLPolicy:
    """A model directory of ``coopmanip train`` as a policy over the PettingZoo dicts.

    ``policy(observations) -> actions`` (normalized, deterministic). ``interface`` holds the
    scenario overrides the policy needs (control period, sub-steps, action mode and scale);
    ``period`` is its control period [s].
    """

    def __init__(self, path: str | Path, name: str | None = None) -> None:
        from baselines.adapters import ObservationFeatures
        from baselines.train import CONFIG_FILE, MODEL_FILE, VECNORM_FILE, algo_class

        path = Path(path)
        if not (path / MODEL_FILE).exists():
            raise FileNotFoundError(f"{path} is not a model directory of `coopmanip train` (no {MODEL_FILE})")
        self.path = path
        self.config = json.loads((path / CONFIG_FILE).read_text())
        self.name = name or f"rl:{path.name}"
        self.model = algo_class(self.config["algo"]).load(str(path / MODEL_FILE), device="cpu")
        with open(path / VECNORM_FILE, "rb") as fh:
            self.vecnormalize = pickle.load(fh)
        self.vecnormalize.training = False
        over = self.config["env"]["overrides"]
        self.interface = {k: (tuple(over[k]) if isinstance(over[k], list) else over[k]) for k in ("action_mode", "action_scale", "dt", "physics_substeps") if k in over}
        self.period = float(self.interface["dt"])
        self.adapter = self.config["env"]["adapter"]
        self._fields = tuple(self.config["env"]["fields"])
        self._features = None
        self._agents: list[str] = []

    def reset(self, env: Any) -> None:
        from baselines.adapters import ObservationFeatures

        self._agents = list(env.possible_agents)
        self._features = ObservationFeatures(self._fields, len(self._agents))
        self._onehot = np.eye(len(self._agents), dtype=np.float32)

    def __call__(self, observations: dict) -> dict:
        obs = np.stack([observations[a] for a in self._agents])
        if self.adapter == "centralized":
            x = self._features.centralized(obs)[None]
        else:
            x = np.concatenate([self._features.per_agent(obs), self._onehot], axis=1)
        x = self.vecnormalize.normalize_obs(x)
        act, _ = self.model.predict(x, deterministic=True)
        act = np.asarray(act, dtype=np.float64).reshape(len(self._agents), 6)
        return {a: act[i] for i, a in enumerate(self._agents)}


def run_rl(policy: RLPolicy, scenario: str, seed: int = 0, **overrides: Any):
    """One episode of an RL policy through the public API; returns a RunResult."""
    from controllers.runner import RunResult

    env = CoopManipEnv(make_scenario(scenario, **{**policy.interface, **overrides}))
    obs, infos = env.reset(seed=seed)
    policy.reset(env)
    rec = MetricsRecorder(env.dt)
    steps = 0
    reason = None
    while env.agents:
        obs, _r, _te, _tr, infos = env.step(policy(obs))
        rec.record(infos)
        steps += 1
        reason = next(iter(infos.values())).get("termination_reason")
    return RunResult(env.config.name, policy.name, seed, rec.metrics(), reason is not None, reason, steps, rec.as_arrays())


# -----------------------------------------------------------------------------------------
# Scripted policies
# -----------------------------------------------------------------------------------------
def _scripted_instance(name: str, env: CoopManipEnv) -> ScriptedPolicy:
    if name == "zero":
        return ZeroPolicy.from_env(env)
    if name == "indirect":
        from controllers.indirect import IndirectAdaptiveController

        return IndirectAdaptiveController.from_env(env)
    if name == "nominal":
        from controllers.nominal import NominalController  # lazily: written alongside this module

        return NominalController.from_env(env)
    if name == "direct":
        from controllers.direct import DirectAdaptiveController

        return DirectAdaptiveController.from_env(env)
    raise ValueError(f"unknown scripted policy {name!r}; known: {SCRIPTED}")


def run_scripted(name: str, scenario: str, seed: int = 0, **overrides: Any):
    """One episode of a scripted policy: compiled runner if it has the controller, else the API.

    Divergence is the runner's (the environment ended the episode); a controller's own alarm
    (the direct controller's escaped estimates) is the record's ``controller_alarm``.
    """
    from controllers import runner

    if name in getattr(runner, "CONTROLLERS", {}):
        try:
            return runner.simulate(scenario, name, seed, **overrides)
        except ValueError as exc:
            if "simulate_api" not in str(exc):
                raise
    env = CoopManipEnv(make_scenario(scenario, **overrides))
    res = runner.simulate_api(scenario, _scripted_instance(name, env), seed, **overrides)
    return res


# -----------------------------------------------------------------------------------------
# Evaluation
# -----------------------------------------------------------------------------------------
def load_policy(spec: str) -> RLPolicy | str:
    """A scripted policy's name, or an :class:`RLPolicy` for ``rl`` / a model directory."""
    if spec in SCRIPTED:
        return spec
    if spec == "rl":
        return RLPolicy(SHIPPED_POLICY, name="rl")
    return RLPolicy(spec)


def run_episode(policy: RLPolicy | str, scenario: str, seed: int, **overrides: Any) -> tuple[dict, Any]:
    """(record, RunResult) of one episode."""
    if isinstance(policy, RLPolicy):
        res = run_rl(policy, scenario, seed, **overrides)
        period, spec = policy.period, policy.name
    else:
        res = run_scripted(policy, scenario, seed, **overrides)
        period, spec = make_scenario(scenario, **overrides).dt, policy
    rec = res.record()
    rec.update(policy=spec, period=period, success=not rec["diverged"])
    return _jsonable(rec), res


def evaluate(policy: RLPolicy | str, scenario: str, episodes: int = 1, seed0: int = 0, keep_traces: bool = False, **overrides: Any) -> tuple[list[dict], list]:
    """Records of ``episodes`` runs with seeds ``seed0, seed0 + 1, ...`` (and their RunResults if asked)."""
    records, results = [], []
    for k in range(int(episodes)):
        rec, res = run_episode(policy, scenario, seed0 + k, **overrides)
        records.append(rec)
        if keep_traces:
            results.append(res)
    return records, results


def summarize(records: list[dict]) -> list[dict]:
    """Per (scenario, policy): n, period, success rate, and mean/std of each metric over seeds."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["scenario"], r["policy"]), []).append(r)
    out = []
    for (scen, pol), rs in groups.items():
        s: dict[str, Any] = {"scenario": scen, "policy": pol, "controller": rs[0]["controller"], "period": rs[0]["period"], "n": len(rs)}
        s["success_rate"] = float(np.mean([r["success"] for r in rs]))
        for m in METRICS:
            vals = np.array([r[m] for r in rs], dtype=float)
            s[m + "_mean"] = float(np.mean(vals))
            s[m + "_std"] = float(np.std(vals))
        out.append(s)
    return out


def _fmt(mean: float, std: float, n: int) -> str:
    if not np.isfinite(mean):
        return "nan"
    digits = 3 if abs(mean) < 10 else 1
    txt = f"{mean:.{digits}g}" if abs(mean) < 10 else f"{mean:.{digits}f}"
    return txt + (f" ± {std:.2g}" if n > 1 else "")


def markdown_table(summary: list[dict]) -> str:
    """The summary as a markdown table (mean ± std over seeds)."""
    head = "| policy | period [s] | scenario | pos. err [mm] | max pos. err [mm] | orient. err [1e-3] | fuel force [N^2 s] | fuel torque [N^2 m^2 s] | success | n |"
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for s in summary:
        n = s["n"]
        lines.append(
            f"| {s['policy']} | {s['period']:g} | {s['scenario']} | {_fmt(s['position_error_mm_mean'], s['position_error_mm_std'], n)} | "
            f"{_fmt(s['max_position_error_mm_mean'], s['max_position_error_mm_std'], n)} | "
            f"{_fmt(s['orientation_error_1e3_mean'], s['orientation_error_1e3_std'], n)} | {_fmt(s['fuel_force_mean'], s['fuel_force_std'], n)} | "
            f"{_fmt(s['fuel_torque_mean'], s['fuel_torque_std'], n)} | {s['success_rate']:.0%} | {n} |"
        )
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


def write_results(out: Path, records: list[dict], summary: list[dict]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "records.json").write_text(json.dumps(records, indent=2) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="coopmanip evaluate", description="Evaluate a policy on scenarios over several seeds.")
    p.add_argument("--policy", required=True, help="zero | nominal | indirect | direct | rl | PATH (a `coopmanip train` output directory)")
    p.add_argument("--scenario", nargs="+", default=["paper-1"], help="one or more presets (paper-1, paper-2, paper-3)")
    p.add_argument("--episodes", type=int, default=1, help="seeds per scenario")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--duration", type=float, default=None, help="shorten the episode [s] (default: the scenario's)")
    p.add_argument("--out", required=True, help="output directory")
    a = p.parse_args(argv)
    policy = load_policy(a.policy)
    overrides = {"duration": a.duration} if a.duration is not None else {}
    records = []
    for scen in a.scenario:
        recs, _ = evaluate(policy, scen, a.episodes, a.seed, **overrides)
        records.extend(recs)
    summary = summarize(records)
    write_results(Path(a.out), records, summary)
    print(markdown_table(summary))
    print(f"\nrecords: {Path(a.out) / 'records.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
