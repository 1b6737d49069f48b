"""The stable-baselines3 face of the environment: one ``VecEnv`` over the batched core.

:class:`CoopManipVecEnv` steps B copies of the environment in one compiled call
(:class:`coopmanip_env.vector.BatchedCoopManip`) and shows them to an SB3 learner in one of two
layouts (``mode``):

| mode            | ``num_envs`` | observation (float32)                 | action (float32, [-1, 1])            |
|-----------------|--------------|---------------------------------------|--------------------------------------|
| ``centralized`` | B            | (dim_centralized,): the team's features | (N * 6,): agent 0's [f; t], agent 1's, ... |
| ``shared``      | B * N        | (dim_agent + N,): agent i's features, one-hot id | (6,): agent i's [f; t]         |

In ``shared`` mode (parameter sharing) slot ``b * N + i`` is agent i of copy b; a copy's N
slots get the same reward and end together. Features: :class:`baselines.rl.features.ObservationFeatures`
(``fields``); reward: the team reward shaped by :class:`baselines.rl.features.RewardShaping`
(``shaping``), float32. The scenario is :func:`baselines.rl.randomization.rl_scenario`
``(scenario, **overrides)`` (normalized actions; an action of 1 is ``action_scale``).

**SB3 semantics.** Same-step autoreset: when a copy's episode ends, the returned observation is
the next episode's first and ``infos[k]["terminal_observation"]`` holds the last one;
``infos[k]["TimeLimit.truncated"]`` is True when the episode ended by the time limit (SB3 then
bootstraps) and False otherwise (also on steps that end nothing), as SB3's ``DummyVecEnv`` does.
Every info also has ``t`` [s], ``position_error`` [m] and ``orientation_error`` (true errors
after the step) and, at a termination, ``termination_reason``.

**Seeding.** ``seed(s)`` (what ``PPO(..., seed=s)`` calls; also the constructor's ``seed``)
makes copy b reset with seed ``s + b`` at the next :meth:`reset` (so copy b is
``CentralizedEnv(...).reset(seed=s + b)`` bit for bit); later resets, automatic ones included,
continue each copy's stream. ``seed(None)`` draws s from NumPy's global generator (as SB3).

**Domain randomization** (``randomization``): copy b owns a generator (seeded with ``s + b``);
each of its resets draws a scenario from it (:meth:`DomainRandomization.draw`) and resets the
plant with a seed drawn from it: copy b is :class:`RandomizedParallelEnv` reset with ``s + b``,
bit for bit. ``BatchedCoopManip`` fixes each copy's scenario when it is built, so a randomized
copy runs on its own one-copy core, rebuilt at each of its resets (still the compiled step, one
call per copy instead of one per batch).

``get_attr``, ``set_attr`` and ``env_method`` address a copy (:class:`CopyHandle`: ``config``,
``dt``, ``render_mode``, ``state()``, ``termination_reason()``); in ``shared`` mode each slot
addresses its copy, and ``env_method`` runs once per distinct copy.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from baselines.rl.features import FULL_FIELDS, MODES, ObservationFeatures, RewardShaping, team_errors
from baselines.rl.randomization import DomainRandomization, plant_seed, rl_scenario
from coopmanip_env.observation import OBS_DIM
from coopmanip_env.scenario import ScenarioConfig
from coopmanip_env.simulator import ActionError, EpisodeEndedError, real_array
from coopmanip_env.vector import BatchedCoopManip

__all__ = ["CoopManipVecEnv", "CopyHandle"]


class _Plant:
    """B copies on the batched core: one :class:`BatchedCoopManip` for all of them, or (when each
    reset may bring a new scenario, ``per_copy``) one per copy, rebuilt when its scenario changes."""

    def __init__(self, configs: list[ScenarioConfig], max_cycles: int | None, parallel: bool | int, per_copy: bool) -> None:
        self._max_cycles = max_cycles
        if per_copy:
            self.cores = [BatchedCoopManip(configs=[c], max_cycles=max_cycles) for c in configs]
        else:
            self.cores = [BatchedCoopManip(configs=configs, max_cycles=max_cycles, parallel=parallel)]
        self.per_copy = per_copy
        self.num = len(configs)

    @property
    def configs(self) -> list[ScenarioConfig]:
        return [c for core in self.cores for c in core.configs]

    def _where(self, b: int) -> tuple[BatchedCoopManip, int]:
        return (self.cores[b], 0) if self.per_copy else (self.cores[0], b)

    def reset(self, indices: Sequence[int], seeds: Sequence[int | None], obs: np.ndarray,
              configs: Sequence[ScenarioConfig] | None = None) -> None:
        """Reset copies ``indices`` with ``seeds`` (None: continue the stream), writing their first
        observations into ``obs`` (B, N, OBS_DIM); ``configs`` (per-copy plants only) replaces their scenarios."""
        if not self.per_copy:
            if configs is not None:
                raise ValueError("a shared core cannot change a copy's scenario")
            self.cores[0].reset_copies(list(indices), list(seeds), obs)
            return
        for j, b in enumerate(indices):
            if configs is not None:
                self.cores[b].close()
                self.cores[b] = BatchedCoopManip(configs=[configs[j]], max_cycles=self._max_cycles)
            self.cores[b].reset_copies([0], [seeds[j]], obs[b : b + 1])

    def step(self, actions: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step every copy with ``actions`` (B, N, 6), observations into ``obs``: (rewards, terminated, truncated)."""
        if not self.per_copy:
            _, rewards, terminated, truncated = self.cores[0].step(actions, out=obs)
            return rewards, terminated, truncated
        parts = [core.step(actions[b : b + 1], out=obs[b : b + 1])[1:] for b, core in enumerate(self.cores)]
        return tuple(np.concatenate(p) for p in zip(*parts, strict=True))  # type: ignore[return-value]

    def steps(self) -> np.ndarray:
        """(B,) control steps taken in each copy's episode."""
        return np.concatenate([core.k for core in self.cores])

    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """(B,) true position error [m] and (B,) orientation error after the last step."""
        return (np.concatenate([core.position_error for core in self.cores]),
                np.concatenate([core.orientation_error for core in self.cores]))

    def termination_reason(self, b: int) -> str | None:
        core, i = self._where(b)
        return core.termination_reason(i)

    def state(self, b: int) -> np.ndarray:
        core, i = self._where(b)
        return core.x[i].copy()

    def close(self) -> None:
        for core in self.cores:
            core.close()


class CopyHandle:
    """Copy ``index`` of a :class:`CoopManipVecEnv`, as ``get_attr``/``set_attr``/``env_method`` see it."""

    render_mode = None

    def __init__(self, venv: CoopManipVecEnv, index: int) -> None:
        self._venv = venv
        self.index = index

    @property
    def config(self) -> ScenarioConfig:
        """The scenario of the copy's current episode."""
        return self._venv.configs[self.index]

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.config.dt

    def state(self) -> np.ndarray:
        """(13,) true state ``[p, q (w, x, y, z), v, w]`` (as ``CoopManipEnv.state()``)."""
        return self._venv._plant.state(self.index)

    def termination_reason(self) -> str | None:
        """Why the copy's last step terminated its episode (None: it did not)."""
        return self._venv._plant.termination_reason(self.index)


class CoopManipVecEnv(VecEnv):
    """B copies of the environment as one SB3 ``VecEnv`` (module docstring: layouts, semantics).

    ``CoopManipVecEnv(scenario="paper-1", n_envs=1, *, mode="centralized", fields=FULL_FIELDS,
    shaping=None, randomization=None, seed=None, max_cycles=None, parallel=False, **overrides)``

    | argument        | meaning                                                                 |
    |-----------------|-------------------------------------------------------------------------|
    | scenario        | preset name or ``ScenarioConfig``; ``overrides`` are scenario fields on top of the RL interface |
    | n_envs          | B, copies of the environment (``num_envs`` is B, or B * N in ``shared`` mode) |
    | mode            | ``"centralized"`` (one joint action per copy) or ``"shared"`` (one slot per agent) |
    | fields          | observation features (:mod:`baselines.rl.features`)                   |
    | shaping         | :class:`RewardShaping` (default: the team reward unchanged)             |
    | randomization   | :class:`DomainRandomization` drawn at each reset (default: none)        |
    | seed            | as :meth:`seed` before the first reset                                  |
    | max_cycles      | truncate after this many steps (default: the scenario's duration)       |
    | parallel        | ``BatchedCoopManip``'s threads (without randomization)                  |
    """

    def __init__(
        self,
        scenario: str | ScenarioConfig = "paper-1",
        n_envs: int = 1,
        *,
        mode: str = "centralized",
        fields: Sequence[str] = FULL_FIELDS,
        shaping: RewardShaping | None = None,
        randomization: DomainRandomization | None = None,
        seed: int | None = None,
        max_cycles: int | None = None,
        parallel: bool | int = False,
        **overrides: Any,
    ) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.base = rl_scenario(scenario, **overrides)
        self.randomization = randomization if randomization is not None and randomization.active else None
        B = int(n_envs)
        N = self.base.n_agents
        self.n_copies = B
        self.n_agents = N
        self.mode = mode
        self.features = ObservationFeatures(fields, N)
        self.shaping = shaping if shaping is not None else RewardShaping()
        self._plant = _Plant([self.base] * B, max_cycles, parallel, per_copy=self.randomization is not None)
        self._per_copy = 1 if mode == "centralized" else N  # learner slots per copy
        self._errors_needed = self.features.needs_errors or self.shaping.needs_errors
        self._handles = [CopyHandle(self, b) for b in range(B)]
        self._buf = np.zeros((B, N, OBS_DIM))  # the copies' float64 observations, reused every step
        self._rngs = [seeding.np_random(None)[0] for _ in range(B)] if self.randomization is not None else None
        self._copy_seeds: list[int | None] = [None] * B
        self._actions: np.ndarray | None = None
        self._reset_once = False
        obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.features.dim(mode),), np.float32)
        self._row_shape = (6 * N if mode == "centralized" else 6,)  # one slot's action
        act_space = gymnasium.spaces.Box(-1.0, 1.0, self._row_shape, np.float32)
        super().__init__(B * self._per_copy, obs_space, act_space)
        if seed is not None:
            self.seed(seed)

    # -- what the copies are ---------------------------------------------------------------------
    @property
    def configs(self) -> list[ScenarioConfig]:
        """Each copy's scenario (randomized: the current episode's draw)."""
        return self._plant.configs

    @property
    def dt(self) -> float:
        """Control period [s] (the same for every copy)."""
        return self.base.dt

    def _copy_of(self, indices: VecEnvIndices) -> list[int]:
        return [k // self._per_copy for k in self._get_indices(indices)]

    # -- reset and step --------------------------------------------------------------------------
    def _reset_copies(self, indices: Sequence[int], seeds: Sequence[int | None]) -> None:
        if self._rngs is None or self.randomization is None:
            self._plant.reset(indices, seeds, self._buf)
            return
        for b, s in zip(indices, seeds, strict=True):
            if s is not None:
                self._rngs[b] = seeding.np_random(s)[0]
            cfg, _changes = self.randomization.draw(self.base, self._rngs[b])
            self._plant.reset([b], [plant_seed(self._rngs[b])], self._buf, configs=[cfg])

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Copy b resets with ``seed + b`` at the next :meth:`reset`; returns one seed per slot."""
        if seed is None:
            # as SB3's VecEnv.seed: from NumPy's global generator, which SB3's set_random_seed seeds
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))  # noqa: NPY002
        self._copy_seeds = [int(seed) + b for b in range(self.n_copies)]
        return [self._copy_seeds[k // self._per_copy] for k in range(self.num_envs)]

    def reset(self) -> VecEnvObs:
        """Reset every copy (with the seeds of :meth:`seed`, else continuing the streams): the learner rows."""
        self._reset_copies(range(self.n_copies), self._copy_seeds)
        self._copy_seeds = [None] * self.n_copies
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_once = True
        return self.features.learner(self.mode, self._buf)

    def step_async(self, actions: np.ndarray) -> None:
        """Take the actions ((num_envs,) + action shape) of the next :meth:`step_wait`.

        Raises :class:`ActionError` (nothing is taken: the previous pending actions, if any,
        stay) for data that is not real numbers (integer, float32 or float64), a wrong shape, or
        a non-finite entry (naming its slot, copy and agent); before the first :meth:`reset` it
        raises :class:`EpisodeEndedError`."""
        if not self._reset_once:
            raise EpisodeEndedError("reset() was never called: call reset() before step()")
        a = real_array(actions, "actions")
        if a.shape != (self.num_envs, *self._row_shape):
            raise ActionError(f"actions must have shape {(self.num_envs, *self._row_shape)} (one row per slot), got {a.shape}")
        per_agent = a.reshape(self.n_copies, self.n_agents, 6)
        finite = np.isfinite(per_agent).all(axis=2)
        if not finite.all():
            b, i = (int(j) for j in np.argwhere(~finite)[0])
            slot = b * self._per_copy + (i if self._per_copy > 1 else 0)
            raise ActionError(f"action of slot {slot} (copy {b}, agent_{i}) must be finite (no NaN or inf), "
                              f"got {per_agent[b, i].tolist()}")
        self._actions = per_agent

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy: (learner rows, shaped rewards float32, dones, infos), ended copies reset in the same step."""
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        B, P = self.n_copies, self._per_copy
        obs = self._buf
        rewards, terminated, truncated = self._plant.step(self._actions, obs)
        self._actions = None
        errors = team_errors(obs) if self._errors_needed else None
        shaped = self.shaping.batch(rewards, terminated, errors).astype(np.float32)
        learner_obs = self.features.learner(self.mode, obs, errors)
        done = terminated | truncated
        t = self._plant.steps() * self.base.dt  # as the environment's info: steps taken times dt
        pos_err, ori_err = self._plant.errors()
        infos: list[dict] = []
        for b in range(B):
            info: dict[str, Any] = {"t": float(t[b]), "position_error": float(pos_err[b]), "orientation_error": float(ori_err[b]),
                                    "TimeLimit.truncated": bool(truncated[b] and not terminated[b])}
            if terminated[b]:
                info["termination_reason"] = self._plant.termination_reason(b)
            infos.append(info)
            for _ in range(P - 1):
                infos.append(dict(info))
        if done.any():
            ended = np.flatnonzero(done)
            rows = (ended[:, None] * P + np.arange(P)[None, :]).ravel()  # the ended copies' slots
            for k in rows:
                infos[k]["terminal_observation"] = learner_obs[k].copy()
            self._reset_copies(ended.tolist(), [None] * len(ended))
            learner_obs[rows] = self.features.learner(self.mode, obs[ended])
        return learner_obs, np.repeat(shaped, P), np.repeat(done, P), infos

    def close(self) -> None:
        """Stop the core's worker threads."""
        self._plant.close()

    # -- SB3's per-environment access ------------------------------------------------------------
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the copy behind each slot (:class:`CopyHandle`)."""
        return [getattr(self._handles[b], attr_name) for b in self._copy_of(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set the attribute on each addressed copy (:class:`CopyHandle`)."""
        for b in sorted(set(self._copy_of(indices))):
            setattr(self._handles[b], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        """Call the method once per addressed copy; each slot gets its copy's result."""
        results: dict[int, Any] = {}
        copies = self._copy_of(indices)
        for b in copies:
            if b not in results:
                results[b] = getattr(self._handles[b], method_name)(*method_args, **method_kwargs)
        return [results[b] for b in copies]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """No copy is wrapped in a Gymnasium wrapper."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No rendering: one None per slot."""
        return [None for _ in range(self.num_envs)]
