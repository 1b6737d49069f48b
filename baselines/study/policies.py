"""Every policy a study can run, by name: the controllers' registry plus the baselines' own two.

- the controllers' registry (``indirect``, ``direct``, ``direct-noproj``, ``nominal``): the
  scripted controllers of :mod:`controllers`, run in the compiled closed loop
  (:func:`controllers.runner.simulate`);
- ``zero``: :class:`ZeroPolicy`, no wrench at all (the floor every controller must beat), run
  through the public API (:func:`controllers.runner.simulate_api`);
- ``rl``: the shipped RL policy (:data:`SHIPPED_POLICY`), through the public API at its own
  control period;
- a directory: a model directory written by ``coopmanip train``, as ``rl``.

This is the only place the study code (``evaluate``, ``compare``) learns which policies exist.
An RL episode runs through the public PettingZoo API with deterministic actions at the policy's
control period (the run config's :data:`baselines.rl.policy.INTERFACE_FIELDS`; everything else is
the evaluated scenario's), recorded by :class:`coopmanip_env.metrics.MetricsRecorder`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import ScriptedPolicy
from controllers.runner import CONTROLLERS as _CONTROLLER_REGISTRY
from controllers.runner import RunResult, simulate, simulate_api
from coopmanip_env.env import CoopManipEnv
from coopmanip_env.metrics import MetricsRecorder
from coopmanip_env.scenario import make_scenario

__all__ = ["SHIPPED_POLICY", "BASELINE_POLICIES", "ZeroPolicy", "controller_names", "policy_names", "load_policy",
           "run_policy", "run_rl", "policy_name", "policy_period"]

#: the shipped baseline policy (``rl``)
SHIPPED_POLICY = Path(__file__).resolve().parent.parent / "policies" / "ppo-centralized-paper-1"


class ZeroPolicy(ScriptedPolicy):
    """Commands no wrench at all (the floor every controller must beat)."""

    name = "zero"

    def reset(self, observations: dict, infos: dict | None = None) -> None:
        """Nothing to initialise."""
        pass

    def __call__(self, observations: dict) -> dict:
        """A zero wrench for every agent."""
        return {a: np.zeros(6) for a in self.agents}


#: the baselines' own policies, on top of the controllers' registry
BASELINE_POLICIES = ("zero", "rl")


def controller_names() -> tuple[str, ...]:
    """The scripted controllers' registered names (the controllers' registry, in its order)."""
    return tuple(_CONTROLLER_REGISTRY)


def policy_names() -> tuple[str, ...]:
    """Every policy name a study accepts (besides a model directory)."""
    return controller_names() + BASELINE_POLICIES


def load_policy(spec: str) -> Any:
    """A policy by name or model directory: a controller's name (run by name), ``"zero"`` (the
    :class:`ZeroPolicy` class), or a :class:`baselines.rl.policy.RLPolicy` (``"rl"`` or a path).

    Raises ``FileNotFoundError`` (naming the known names) for anything else, and ``ImportError``
    when an RL policy is asked for without stable-baselines3 installed.
    """
    if spec in controller_names():
        return spec
    if spec == "zero":
        return ZeroPolicy
    from baselines.rl.policy import RLPolicy  # SB3 and torch only when an RL policy is asked for

    if spec == "rl":
        return RLPolicy(SHIPPED_POLICY, name="rl")
    if not Path(spec).is_dir():
        raise FileNotFoundError(f"unknown policy {spec!r}: expected one of {list(policy_names())} "
                                "or a model directory of `coopmanip train`")
    return RLPolicy(spec)


def policy_name(policy: Any) -> str:
    """The name a record gives the policy (``policy`` key)."""
    return policy if isinstance(policy, str) else policy.name


def policy_period(policy: Any, scenario: str, **overrides: Any) -> float:
    """The policy's control period [s] in ``scenario``: an RL policy's own, else the scenario's ``dt``."""
    period = getattr(policy, "period", None)
    return float(period) if period is not None else make_scenario(scenario, **overrides).dt


def run_rl(policy: Any, scenario: str, seed: int = 0, **overrides: Any) -> RunResult:
    """One episode of an RL policy through the public API; returns a RunResult."""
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


def run_policy(policy: Any, scenario: str, seed: int = 0, **overrides: Any) -> RunResult:
    """One episode of a loaded policy (:func:`load_policy`) on ``scenario`` with ``seed``.

    A registered controller runs in the compiled closed loop (every registered controller has
    one; it is bit-identical to the public-API loop), a scripted class through the public API,
    an RL policy through the public API at its control period. Divergence is the environment's
    (the episode ended early); a controller's own alarm is the record's ``controller_alarm``.
    """
    if isinstance(policy, str):
        return simulate(scenario, policy, seed, **overrides)
    if isinstance(policy, type) and issubclass(policy, ScriptedPolicy):
        env = CoopManipEnv(make_scenario(scenario, **overrides))
        return simulate_api(scenario, policy.from_env(env), seed, **overrides)
    return run_rl(policy, scenario, seed, **overrides)
