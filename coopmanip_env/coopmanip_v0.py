"""Versioned entry point, PettingZoo style: ``from coopmanip_env import coopmanip_v0``."""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import parallel_to_aec, wrappers

from coopmanip_env.env import CoopManipEnv

raw_env = CoopManipEnv


def parallel_env(scenario: Any = "paper-1", render_mode: str | None = None, **kwargs: Any) -> CoopManipEnv:
    """The parallel environment: ``parallel_env("paper-1", n_agents=6, dt=0.002)``."""
    return CoopManipEnv(scenario, render_mode=render_mode, **kwargs)


def env(scenario: Any = "paper-1", render_mode: str | None = None, **kwargs: Any):
    """The AEC version (``parallel_to_aec``), with PettingZoo's order-enforcing wrapper."""
    aec = parallel_to_aec(parallel_env(scenario, render_mode=render_mode, **kwargs))
    return wrappers.OrderEnforcingWrapper(aec)
