"""Versioned entry point, PettingZoo style: ``from coopmanip_env import coopmanip_v0``."""

from __future__ import annotations

from typing import Any

import numpy as np
from pettingzoo.utils import parallel_to_aec, wrappers

from coopmanip_env.env import CoopManipEnv
from coopmanip_env.simulator import ActionError, EpisodeEndedError

raw_env = CoopManipEnv


class CheckedAEC(wrappers.OrderEnforcingWrapper):
    """PettingZoo's order-enforcing wrapper over ``parallel_to_aec``, checking each action at its
    agent's own turn: ``parallel_to_aec`` buffers the actions and steps the parallel env only
    after the last agent, so a bad action buffered earlier would raise at another agent's turn
    and again at every later turn. Here it raises :class:`ActionError` before it is buffered (the
    env is unchanged: the same agent may act again), and ``step`` before ``reset`` raises
    :class:`EpisodeEndedError`, as the parallel env does."""

    def step(self, action: Any) -> None:
        """``action`` (6,) for the selected agent (None for an agent whose episode ended)."""
        if not self._has_reset:
            raise EpisodeEndedError("reset() was never called: call reset() before step()")
        agent = self.agent_selection
        if self.agents:
            if not (self.terminations[agent] or self.truncations[agent]):
                # a fresh copy: a caller reusing its array cannot change the action once accepted
                action = np.array(self.unwrapped.check_action(agent, action))
            elif action is not None:
                raise ActionError(f"the episode of {agent} has ended: its only valid action is None, got {type(action).__name__}")
        super().step(action)


def parallel_env(scenario: Any = "paper-1", render_mode: str | None = None, **kwargs: Any) -> CoopManipEnv:
    """The parallel environment: ``parallel_env("paper-1", n_agents=6, dt=0.002)``."""
    return CoopManipEnv(scenario, render_mode=render_mode, **kwargs)


def env(scenario: Any = "paper-1", render_mode: str | None = None, **kwargs: Any):
    """The AEC version (``parallel_to_aec``), with PettingZoo's order-enforcing wrapper
    (:class:`CheckedAEC`: each action is checked at its agent's turn)."""
    return CheckedAEC(parallel_to_aec(parallel_env(scenario, render_mode=render_mode, **kwargs)))
