"""One ``gymnasium.Env`` in which one learner controls the whole team (no SB3 here).

For Gymnasium's and SB3's ``check_env`` and for users who want a single environment; training
runs on the batched :class:`baselines.rl.vec_env.CoopManipVecEnv`, whose copies give exactly
this environment's observations and rewards (a test checks it).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np

from baselines.rl.features import FULL_FIELDS, ObservationFeatures, RewardShaping, team_errors
from baselines.rl.randomization import DomainRandomization, make_parallel_env
from coopmanip_env.scenario import ScenarioConfig

__all__ = ["CentralizedEnv", "small_info"]


def small_info(info: dict) -> dict:
    """The part of an agent's PettingZoo info a learner's info carries: ``t``, the true errors and,
    at a termination, ``termination_reason``."""
    out = {k: info[k] for k in ("t", "position_error", "orientation_error") if k in info}
    if "termination_reason" in info:
        out["termination_reason"] = info["termination_reason"]
    return out


class CentralizedEnv(gymnasium.Env):
    """One learner controls all N agents (``gymnasium.Env``).

    | Property          | Value                                                                   |
    |-------------------|-------------------------------------------------------------------------|
    | Action            | (N*6,) float32 in [-1, 1]: agent 0's [f; t] normalized, then agent 1's ... |
    | Observation       | (D,) float32: :class:`ObservationFeatures` ``fields``, centralized layout |
    | Reward            | the team reward of the step, shaped by ``shaping`` (default: unchanged) |
    | Termination       | the environment's (object lost, divergence)                             |
    | Truncation        | the environment's time limit (``duration``)                             |

    ``CentralizedEnv(scenario="paper-1", fields=FULL_FIELDS, randomization=None, shaping=None,
    render_mode=None, **overrides)``; the scenario is
    :func:`baselines.rl.randomization.rl_scenario` ``(scenario, **overrides)`` (the RL interface
    under the overrides, normalized actions). ``info`` carries ``t``, ``position_error``,
    ``orientation_error`` and, at a termination, ``termination_reason``.
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 25}  # noqa: RUF012 (gymnasium.Env's)

    def __init__(
        self,
        scenario: str | ScenarioConfig = "paper-1",
        fields: Sequence[str] = FULL_FIELDS,
        randomization: DomainRandomization | None = None,
        shaping: RewardShaping | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__()
        self.render_mode = render_mode
        self.penv = make_parallel_env(scenario, randomization, render_mode=render_mode, **overrides)
        self.agent_names = list(self.penv.possible_agents)
        self.n_agents = len(self.agent_names)
        self.features = ObservationFeatures(fields, self.n_agents)
        self.shaping = shaping if shaping is not None else RewardShaping()
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (6 * self.n_agents,), np.float32)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.features.dim_centralized,), np.float32)

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.penv.dt

    @property
    def config(self) -> ScenarioConfig:
        """The scenario of the current episode."""
        return self.penv.config

    def _stack(self, obs: dict) -> np.ndarray:
        return np.stack([obs[a] for a in self.agent_names])[None]

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Gymnasium reset: the first observation (float32) and the info of agent 0."""
        super().reset(seed=seed)
        obs, infos = self.penv.reset(seed=seed, options=options)
        return self.features.centralized_batch(self._stack(obs))[0], small_info(infos[self.agent_names[0]])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Gymnasium step with the joint normalized action (N*6,): (obs, shaped reward, terminated, truncated, info)."""
        a = np.asarray(action, dtype=np.float64).reshape(self.n_agents, 6)
        obs, rewards, terms, truncs, infos = self.penv.step({name: a[i] for i, name in enumerate(self.agent_names)})
        first = self.agent_names[0]
        terminated = bool(terms[first])
        truncated = bool(truncs[first])
        arr = self._stack(obs)
        errors = team_errors(arr) if self.features.needs_errors or self.shaping.needs_errors else None
        reward = float(self.shaping.batch(np.array([rewards[first]]), np.array([terminated]), errors)[0])
        return self.features.centralized_batch(arr, errors)[0], reward, terminated, truncated, small_info(infos[first])

    def render(self) -> Any:
        """The PettingZoo environment's frame (``render_mode`` given), else None."""
        return self.penv.render() if self.render_mode is not None else None

    def close(self) -> None:
        """Close the PettingZoo environment."""
        self.penv.close()
