"""B copies of the environment stepped in one compiled call, and a Gymnasium vector env over them.

Each copy is exactly a :class:`coopmanip_env.env.CoopManipEnv` episode stream (same seed, same
actions: the same observations and rewards bit for bit, a test checks it): both are faces of
:mod:`coopmanip_env.simulator`, whose :class:`~coopmanip_env.simulator.BatchedSimulator` keeps the
copies in arrays and steps all of them in one numba call through the plant's own step
(:func:`coopmanip_env.compiled.plant.plant_step`: faults, saturation, RK4, reference, sensors,
reward, termination). Nothing of the physics, reset or noise is written twice.

The core is :class:`BatchedCoopManip` (arrays in and out); its face here is
:class:`CoopManipVectorEnv`, a ``gymnasium.vector.VectorEnv`` (autoreset mode declared in
``metadata["autoreset_mode"]``: ``NEXT_STEP``, Gymnasium's default, or ``SAME_STEP``). The
stable-baselines3 ``VecEnv`` over the same core belongs to the RL code
(``baselines.rl.vec_env.CoopManipVecEnv``); this module never imports SB3.

**One joint action per copy** (not parameter sharing): a copy is one "environment" for the
learner, its action is the N agents' actions concatenated and its observation the N agents'
observations concatenated, so ``num_envs = B`` and one environment step is one step of one team.

| Property          | Value                                                                |
|-------------------|----------------------------------------------------------------------|
| Copies            | B = ``num_envs``; per-copy configs allowed (same N and action mode)  |
| Action            | (B, N * 6) float: agent i of copy b is ``actions[b, 6 i : 6 i + 6]`` |
|                   | (a (B, N, 6) array is accepted too); values as the environment's     |
| Observation       | (B, N * OBS_DIM) float64: agent i's observation at ``[49 i, 49 i + 49)`` |
| Reward            | (B,) float64: the team reward of each copy                           |
| Termination       | (B,) bool, as the environment (object lost, too fast, non-finite)    |
| Truncation        | (B,) bool: the episode's duration (or ``max_cycles``) elapsed        |

**Seeding.** Copy b owns its generator ``gymnasium.utils.seeding.np_random(seed_b)`` and draws
its measurement noise from it in blocks of 256 steps, exactly as the environment does.
``reset(seed=s)`` seeds copy b with ``s + b`` (or ``seed[b]`` for a list); ``reset()`` and the
automatic resets continue every copy's stream (Gymnasium semantics).

**Faults.** Each copy has its config's fault schedule (pass ``configs=[...]`` for different
schedules per copy); faults act at their exact times as in the environment.

**Restrictions.** The copies must share ``n_agents`` and ``action_mode``. Any trajectory runs
(one without a compiled closed form is tabulated at the control instants of each copy's horizon).

**parallel.** ``parallel=True`` (one thread per CPU) or ``parallel=k`` (k threads) splits the
copies into k contiguous chunks, each stepped by the compiled kernel (which releases the GIL) in
its own thread. Each chunk is passed as its own array objects: with ``numba.prange`` over one
set of arrays, every copy's views update the same reference counts from both threads and the
cache-line traffic cancelled the gain (measured: no speed-up on 2 cores); with chunks the
threads share nothing they write. Results are identical to the serial step (a test).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np

from coopmanip_env.observation import OBS_DIM
from coopmanip_env.scenario import ConfigError, ScenarioConfig, make_scenario
from coopmanip_env.simulator import MIN_COPIES_PER_THREAD, NOISE_BLOCK, BatchedSimulator, EpisodeEndedError

__all__ = ["BatchedCoopManip", "CoopManipVectorEnv", "NOISE_BLOCK", "MIN_COPIES_PER_THREAD"]


def _as_configs(scenario: Any, num_envs: int | None, configs: Sequence[ScenarioConfig] | None,
                overrides: dict) -> list[ScenarioConfig]:
    if configs is not None:
        if overrides:
            raise ConfigError("pass either configs=[...] or scenario overrides, not both")
        cfgs = [c if isinstance(c, ScenarioConfig) else make_scenario(c) for c in configs]
        if num_envs is not None and num_envs != len(cfgs):
            raise ConfigError(f"num_envs={num_envs} but {len(cfgs)} configs given")
        return cfgs
    num_envs = 1 if num_envs is None else num_envs
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
    return [make_scenario(scenario, **overrides)] * int(num_envs)


class BatchedCoopManip(BatchedSimulator):
    """The core: B copies as arrays, stepped by one compiled call (no Gymnasium or SB3 API): the
    :class:`~coopmanip_env.simulator.BatchedSimulator` built from scenario arguments.

    ``BatchedCoopManip(scenario="paper-1", num_envs=None, *, configs=None, max_cycles=None,
    parallel=False, **overrides)``: B = num_envs (default 1) copies of ``make_scenario(scenario, **overrides)``, or one
    copy per entry of ``configs`` (a list of :class:`ScenarioConfig`, e.g. with different fault
    schedules, trajectories or seeds' worth of parameters; same ``n_agents`` and ``action_mode``).

    :meth:`reset` and :meth:`step` return fresh arrays ``obs`` (B, N, OBS_DIM), ``rewards`` (B,),
    ``terminated`` (B,), ``truncated`` (B,); ``codes`` (B,) holds the last termination codes of
    :func:`coopmanip_env.compiled.plant.step_outcome`. Copies marked in ``step(..., active=mask)`` only are
    stepped (the others keep their state and get zero reward). There is no automatic reset at
    this level: :meth:`reset_copies` resets chosen copies (the vector env faces do it).
    """

    def __init__(
        self,
        scenario: Any = "paper-1",
        num_envs: int | None = None,
        *,
        configs: Sequence[ScenarioConfig] | None = None,
        max_cycles: int | None = None,
        parallel: bool | int = False,
        **overrides: Any,
    ) -> None:
        super().__init__(_as_configs(scenario, num_envs, configs, overrides), max_cycles=max_cycles, parallel=parallel)


def _autoreset_mode(value: Any) -> gymnasium.vector.AutoresetMode:
    """An AutoresetMode from the enum, its value ("NextStep") or its name in any case ("next_step")."""
    modes = gymnasium.vector.AutoresetMode
    if isinstance(value, modes):
        return value
    for m in modes:
        if isinstance(value, str) and value.replace("_", "").lower() in (m.name.replace("_", "").lower(), m.value.lower()):
            return m
    raise ConfigError(f"autoreset_mode must be one of {[m.name for m in modes]} (or their values), got {value!r}")


def _spaces(core: BatchedCoopManip) -> tuple[gymnasium.spaces.Box, gymnasium.spaces.Box]:
    n = core.n_agents
    obs = gymnasium.spaces.Box(-np.inf, np.inf, (n * OBS_DIM,), np.float64)
    if core.action_mode == "raw":
        act = gymnasium.spaces.Box(-np.inf, np.inf, (n * 6,), np.float64)
    else:
        act = gymnasium.spaces.Box(-1.0, 1.0, (n * 6,), np.float64)
    return obs, act


class CoopManipVectorEnv(gymnasium.vector.VectorEnv):
    """B copies of the environment as a ``gymnasium.vector.VectorEnv`` (one joint action per copy).

    ``CoopManipVectorEnv(scenario="paper-1", num_envs=None, *, configs=None, max_cycles=None,
    autoreset_mode=AutoresetMode.NEXT_STEP, parallel=False, **overrides)``.

    - ``single_observation_space``: Box (N * OBS_DIM,) float64; ``single_action_space``: Box
      (N * 6,) float64 (unbounded for raw actions, [-1, 1] for normalized ones).
    - Autoreset (``metadata["autoreset_mode"]``): ``NEXT_STEP`` (default, as Gymnasium's
      ``SyncVectorEnv``): the step after a copy's episode ended resets that copy (its action is
      ignored; reward 0, not terminated or truncated). ``SAME_STEP``: the copy is reset within the
      step that ended its episode; the returned observation is the new episode's first and
      ``infos["final_obs"]`` (object array, entries where ``infos["_final_obs"]``) holds the last
      one. ``DISABLED`` is also accepted (``reset(options={"reset_mask": mask})`` then).
    - ``infos``: ``position_error`` and ``orientation_error`` (B,) (the true errors after the
      step), ``termination_code`` (B,) (0: none, 1: non-finite, 2: object lost, 3: too fast).
    - ``reset(seed=s)``: copy b gets seed s + b (or ``seed[b]`` for a list); ``reset()``
      continues each copy's stream; ``options={"reset_mask": (B,) bool}`` resets some copies.
    """

    # gymnasium's convention is a class attribute; __init__ gives each instance its own copy, so it is never mutated
    metadata = {"name": "coopmanip_v0_vector", "autoreset_mode": gymnasium.vector.AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self,
        scenario: Any = "paper-1",
        num_envs: int | None = None,
        *,
        configs: Sequence[ScenarioConfig] | None = None,
        max_cycles: int | None = None,
        autoreset_mode: Any = gymnasium.vector.AutoresetMode.NEXT_STEP,
        parallel: bool | int = False,
        **overrides: Any,
    ) -> None:
        self.core = BatchedCoopManip(scenario, num_envs, configs=configs, max_cycles=max_cycles, parallel=parallel, **overrides)
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = dict(self.metadata, autoreset_mode=self.autoreset_mode)
        self.num_envs = self.core.num_envs
        self.single_observation_space, self.single_action_space = _spaces(self.core)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._ended = np.zeros(self.num_envs, dtype=np.bool_)
        self._started = False

    def _flat(self, obs: np.ndarray) -> np.ndarray:
        return obs.reshape(self.num_envs, -1)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Reset every copy, or with ``options={"reset_mask": (B,) bool}`` the masked ones (``seed``: class
        docstring): the observations (B, N * OBS_DIM) float64 and an empty info dict."""
        core = self.core
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a ({self.num_envs},) bool array")
            if not self._started:
                raise RuntimeError("reset() without a reset_mask must be called first")
            idx = np.flatnonzero(mask)
            seeds = None
            if seed is not None:
                seeds = [int(seed) + int(b) for b in idx] if isinstance(seed, (int, np.integer)) else [seed[int(b)] for b in idx]
            obs = core.reset_copies(idx, seeds, core.observations)
            self._ended[idx] = False
        else:
            obs = core.reset(seed)
            self._ended[:] = False
            self._started = True
        return self._flat(obs), {}

    def step(self, actions: Any) -> tuple:
        """Step every copy with ``actions`` (B, N * 6): obs (B, N * OBS_DIM), rewards, terminated and truncated
        (B,), infos (class docstring); ended copies reset as ``autoreset_mode`` says."""
        if not self._started:
            raise EpisodeEndedError("reset() was never called: call reset() before step()")
        core = self.core
        infos: dict = {}
        if self.autoreset_mode == gymnasium.vector.AutoresetMode.NEXT_STEP and self._ended.any():
            ended = self._ended.copy()
            obs, rewards, terminated, truncated = core.step(actions, active=~ended)
            idx = np.flatnonzero(ended)
            core.reset_copies(idx, None, obs)
            rewards[idx] = 0.0
            terminated[idx] = False
            truncated[idx] = False
        else:
            if self.autoreset_mode == gymnasium.vector.AutoresetMode.DISABLED and self._ended.any():
                raise RuntimeError("autoreset is disabled: reset the ended copies (options={'reset_mask': ...}) before step()")
            obs, rewards, terminated, truncated = core.step(actions)
        done = terminated | truncated
        infos["position_error"] = core.position_error
        infos["orientation_error"] = core.orientation_error
        infos["termination_code"] = core.codes.copy()
        if self.autoreset_mode == gymnasium.vector.AutoresetMode.SAME_STEP and done.any():
            idx = np.flatnonzero(done)
            final = np.full(self.num_envs, None, dtype=object)
            for b in idx:
                final[b] = obs[b].reshape(-1).copy()
            infos["final_obs"] = final
            infos["_final_obs"] = done.copy()
            core.reset_copies(idx, None, obs)
            self._ended[:] = False
        else:
            self._ended = done
        return self._flat(obs), rewards, terminated, truncated, infos

    def close(self, **kwargs: Any) -> None:
        """Stop the core's worker threads."""
        self.core.close()
        self.closed = True
