"""B copies of the environment stepped in one compiled call: a Gymnasium vector env and an SB3 VecEnv.

Each copy is exactly a :class:`coopmanip_env.env.CoopManipEnv` episode stream (same seed, same
actions: the same observations and rewards bit for bit, a test checks it), but the copies live
in arrays and one numba call steps all of them, calling the environment's own step
(:func:`coopmanip_env.plant.transition_into`: faults, saturation, RK4, reference, sensors, reward,
termination) for each copy. Nothing of the physics is written twice.

Three faces over one core (:class:`BatchedCoopManip`, arrays in and out):

- :class:`CoopManipVectorEnv`, a ``gymnasium.vector.VectorEnv`` (autoreset mode declared in
  ``metadata["autoreset_mode"]``: ``NEXT_STEP``, Gymnasium's default, or ``SAME_STEP``);
- :func:`make_sb3_vec_env`, a ``stable_baselines3`` ``VecEnv`` (SB3's semantics: same-step
  autoreset, ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``). SB3
  is imported only when this function is called.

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

**Restrictions.** The reference must be the built-in :class:`coopmanip_env.trajectory.Lemniscate`
(evaluated inside the compiled step); the copies must share ``n_agents`` and ``action_mode``.

**parallel.** ``parallel=True`` (one thread per CPU) or ``parallel=k`` (k threads) splits the
copies into k contiguous chunks, each stepped by the compiled kernel (which releases the GIL) in
its own thread. Each chunk is passed as its own array objects: with ``numba.prange`` over one
set of arrays, every copy's views update the same reference counts from both threads and the
cache-line traffic cancelled the gain (measured: no speed-up on 2 cores); with chunks the
threads share nothing they write. Results are identical to the serial step (a test).
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium
import numpy as np
from gymnasium.utils import seeding

from coopmanip_env._threads import ChunkRunner, thread_count
from coopmanip_env.compiled.dynamics import STATE_DIM
from coopmanip_env.observation import OBS_DIM
from coopmanip_env.compiled.plant import DIAG_DIM, NOISE_DIM, REF_DIM, TERM_NONFINITE, TERM_POSITION, _apply_faults, observe, pack_faults, STEP_WORK, pack_params, param_dim
from coopmanip_env.scenario import ConfigError, ScenarioConfig, make_scenario
from coopmanip_env.compiled.rotations import expm_so3, rot_to_quat
from coopmanip_env.trajectory import Lemniscate
from coopmanip_env.compiled.trajectories import lemniscate_eval
from coopmanip_env.compiled.batch import (_STEP, _batch_step)

__all__ = ["BatchedCoopManip", "CoopManipVectorEnv", "make_sb3_vec_env", "NOISE_BLOCK"]

#: Rows of noise drawn per generator call (as :meth:`CoopManipEnv._noise`).
NOISE_BLOCK = 256

#: Fewest copies per thread with ``parallel``: smaller batches use fewer threads (measured on
#: 2 cores: 2 threads are slower than 1 at B = 64 and faster from B ~ 512).
MIN_COPIES_PER_THREAD = 256


def _as_configs(scenario: Any, num_envs: int, configs: Sequence[ScenarioConfig] | None, overrides: dict) -> list[ScenarioConfig]:
    if configs is not None:
        if overrides:
            raise ConfigError("pass either configs=[...] or scenario overrides, not both")
        cfgs = [c if isinstance(c, ScenarioConfig) else make_scenario(c) for c in configs]
        if num_envs is not None and num_envs != len(cfgs):
            raise ConfigError(f"num_envs={num_envs} but {len(cfgs)} configs given")
    else:
        num_envs = 1 if num_envs is None else num_envs
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
        cfg = make_scenario(scenario, **overrides)
        cfgs = [cfg] * int(num_envs)
    n = cfgs[0].n_agents
    mode = cfgs[0].action_mode
    for b, c in enumerate(cfgs):
        if c.n_agents != n or c.action_mode != mode:
            raise ConfigError(f"every copy must have the same n_agents and action_mode; copy {b} has "
                              f"n_agents={c.n_agents}, action_mode={c.action_mode!r} (copy 0: {n}, {mode!r})")
        if not isinstance(c.trajectory, Lemniscate):
            raise ConfigError(f"the batched environment needs the built-in Lemniscate trajectory (copy {b} has {c.trajectory!r})")
    return cfgs


class BatchedCoopManip:
    """The core: B copies as arrays, stepped by one compiled call (no Gymnasium or SB3 API).

    ``BatchedCoopManip(scenario="paper-1", num_envs=None, *, configs=None, max_cycles=None,
    parallel=False, **overrides)``: B = num_envs (default 1) copies of ``make_scenario(scenario, **overrides)``, or one
    copy per entry of ``configs`` (a list of :class:`ScenarioConfig`, e.g. with different fault
    schedules or seeds' worth of parameters; same ``n_agents`` and ``action_mode``).

    :meth:`reset` and :meth:`step` return fresh arrays ``obs`` (B, N, OBS_DIM), ``rewards`` (B,),
    ``terminated`` (B,), ``truncated`` (B,); ``codes`` (B,) holds the last termination codes of
    :func:`coopmanip_env.plant.step_outcome`. Copies marked in ``step(..., active=mask)`` only are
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
        cfgs = _as_configs(scenario, num_envs, configs, overrides)
        if max_cycles is not None and (isinstance(max_cycles, bool) or not isinstance(max_cycles, (int, np.integer)) or max_cycles < 1):
            raise ConfigError(f"max_cycles must be a positive integer or None, got {max_cycles!r}")
        self.configs = cfgs
        B = len(cfgs)
        n = cfgs[0].n_agents
        self.num_envs = B
        self.n_agents = n
        self.action_mode = cfgs[0].action_mode
        try:
            self.n_threads = thread_count(parallel)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        self.parallel = self.n_threads > 1
        self._runner: ChunkRunner | None = None
        # constant data, one row per copy (identical configs share the packing work)
        packed: dict[int, tuple] = {}
        self.params = np.empty((B, pack_params(cfgs[0]).shape[0]))
        n_faults = max(len(c.faults) for c in cfgs)
        self.fault_times = np.full((B, n_faults), np.inf)  # padding events never fire
        self.fault_agents = np.zeros((B, n_faults), dtype=np.int64)
        self.fault_lams = np.ones((B, n_faults, 6))
        for b, c in enumerate(cfgs):
            if id(c) not in packed:
                packed[id(c)] = (pack_params(c), pack_faults(c))
            p, (ft, fa, fl) = packed[id(c)]
            self.params[b] = p
            self.fault_times[b, : len(ft)] = ft
            self.fault_agents[b, : len(ft)] = fa
            self.fault_lams[b, : len(ft)] = fl
        self.max_steps = np.array([c.n_steps if max_cycles is None else min(c.n_steps, int(max_cycles)) for c in cfgs], dtype=np.int64)
        self._noisy = np.array([bool(np.any(c.noise_std > 0)) for c in cfgs])
        self._tol = np.array([1e-9 * c.dt for c in cfgs])
        # state
        self.x = np.zeros((B, STATE_DIM))
        self.lam = np.ones((B, n, 6))
        self.next_fault = np.zeros((B, 1), dtype=np.int64)
        self.k = np.zeros(B, dtype=np.int64)
        self.codes = np.zeros(B, dtype=np.int64)
        self._rngs: list[np.random.Generator] = []
        self.seeds: list[int | None] = []
        for _ in range(B):
            rng, s = seeding.np_random(None)
            self._rngs.append(rng)
            self.seeds.append(s)
        self._noise = np.zeros((B, NOISE_BLOCK, NOISE_DIM))
        self._noise_pos = np.full(B, NOISE_BLOCK, dtype=np.int64)
        self._rows_left = 0  # every noisy copy has at least this many buffered rows
        self._zero = np.zeros(NOISE_DIM)
        self._ref_given = np.zeros(REF_DIM)  # unused: the reference is the Lemniscate
        self._wrenches = np.zeros((B, 4 * n, 6))
        self._diag = np.zeros((B, DIAG_DIM))
        self._work = np.zeros(STEP_WORK)  # one step's scratch, reused copy after copy (one per thread)
        self._op = np.zeros(B, dtype=np.int8)
        self._all = np.ones(B, dtype=np.int8)
        self.render_mode = None
        self._obs = np.zeros((B, n, OBS_DIM))

    # -- noise, exactly as CoopManipEnv._noise -------------------------------------------------
    def _noise_row(self, b: int) -> np.ndarray:
        """Next noise row of copy b (zeros if it is noiseless), consumed from its stream."""
        if not self._noisy[b]:
            return self._zero
        if self._noise_pos[b] >= NOISE_BLOCK:
            self._rngs[b].standard_normal(out=self._noise[b])
            self._noise_pos[b] = 0
        z = self._noise[b, self._noise_pos[b]]
        self._noise_pos[b] += 1
        return z

    def _ensure_noise_rows(self) -> None:
        """Refill the blocks of copies that have no row left for the next step."""
        if self._rows_left > 0:
            return
        empty = np.flatnonzero(self._noisy & (self._noise_pos >= NOISE_BLOCK))
        for b in empty:
            self._rngs[b].standard_normal(out=self._noise[b])
            self._noise_pos[b] = 0
        noisy = self._noise_pos[self._noisy]
        self._rows_left = int(NOISE_BLOCK - noisy.max()) if noisy.size else 1 << 62

    # -- reset --------------------------------------------------------------------------------
    def reset_copies(self, indices: Sequence[int] | np.ndarray, seeds: Sequence[int | None] | None = None,
                     obs: np.ndarray | None = None) -> None:
        """Reset copies ``indices`` (``seeds[j]`` for the j-th, None: continue its stream), writing
        their initial observations into ``obs`` (B, N, OBS_DIM) (default: the last returned one).

        The same operations as :meth:`CoopManipEnv.reset`, in the same order, on copy b's generator.
        """
        if obs is None:
            obs = self._obs
        zeros = np.zeros((self.n_agents, 6))
        for j, b in enumerate(indices):
            b = int(b)
            seed = None if seeds is None else seeds[j]
            if seed is not None:
                self._rngs[b], self.seeds[b] = seeding.np_random(seed)
                self._noise_pos[b] = NOISE_BLOCK  # discard draws of the previous seed
            cfg = self.configs[b]
            self.k[b] = 0
            self.codes[b] = 0
            self.lam[b] = cfg.efficiency0
            self.next_fault[b, 0] = 0
            while self.next_fault[b, 0] < self.fault_times.shape[1] and self.fault_times[b, self.next_fault[b, 0]] <= self._tol[b]:
                f = self.next_fault[b, 0]
                self.lam[b, self.fault_agents[b, f]] = self.fault_lams[b, f]
                self.next_fault[b, 0] += 1
            p_ref, R_ref, v_ref, w_ref, a_ref, al_ref = lemniscate_eval(0.0, cfg.trajectory.packed)
            off = np.asarray(cfg.initial_pose_offset, dtype=float)
            if cfg.initial_pose_noise_std > 0:
                off = off + cfg.initial_pose_noise_std * self._rngs[b].standard_normal(6)
            R0 = expm_so3(off[3:6]) @ R_ref
            x = self.x[b]
            x[0:3] = p_ref + off[0:3]
            x[3:7] = rot_to_quat(R0)
            x[7:13] = np.asarray(cfg.initial_twist, dtype=float)
            obs[b], _err = observe(0.0, x, cfg.noise_std, self._noise_row(b), p_ref, R_ref, v_ref, w_ref, a_ref, al_ref, zeros)
        self._rows_left = 0  # recount at the next step

    def reset(self, seed: int | Sequence[int | None] | None = None) -> np.ndarray:
        """Reset every copy; ``seed``: None (continue the streams), an int s (copy b gets s + b)
        or a list of B seeds. Returns the observations (B, N, OBS_DIM)."""
        B = self.num_envs
        if seed is None:
            seeds = [None] * B
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + b for b in range(B)]
        else:
            seeds = list(seed)
            if len(seeds) != B:
                raise ValueError(f"seed must be None, an int or a list of num_envs={B} seeds, got {len(seeds)}")
        self._obs = np.empty((B, self.n_agents, OBS_DIM))
        self.reset_copies(range(B), seeds, self._obs)
        return self._obs

    # -- step ---------------------------------------------------------------------------------
    def _actions(self, actions: Any) -> np.ndarray:
        B, n = self.num_envs, self.n_agents
        a = np.asarray(actions, dtype=np.float64)
        if a.shape == (B, n * 6):
            a = a.reshape(B, n, 6)
        if a.shape != (B, n, 6):
            raise ValueError(f"actions must have shape ({B}, {n * 6}) or ({B}, {n}, 6), got {np.shape(actions)}")
        return np.ascontiguousarray(a)

    def step(self, actions: Any, active: np.ndarray | None = None, out: np.ndarray | None = None) -> tuple:
        """Step the copies (all, or those with ``active[b]``): (obs, rewards, terminated, truncated).

        ``obs`` is a fresh (B, N, OBS_DIM) array, or ``out`` (a C-contiguous float64 array of that
        shape, overwritten) if given: a caller that converts the observations anyway (the SB3
        face, to float32) saves allocating and page-faulting B x N x 49 doubles per step.
        Raises ValueError naming the copy and agent of a non-finite action (nothing is stepped).
        """
        a = self._actions(actions)
        B = self.num_envs
        op = self._all if active is None else np.asarray(active, dtype=np.int8)
        self._ensure_noise_rows()
        shape = (B, self.n_agents, OBS_DIM)
        if out is None:
            obs = np.empty(shape)
        elif out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous float64 array of shape {shape}, got {out.dtype} {out.shape}")
        else:
            obs = out
        if active is not None and obs is not self._obs:
            obs[:] = self._obs  # inactive copies keep their last observation
        rewards = np.zeros(B)
        truncated = np.zeros(B, dtype=np.bool_)
        arrays = (op, self.params, self.x, self.lam, self.next_fault, self.fault_times, self.fault_agents, self.fault_lams,
                  self.k, self.max_steps, a, self._noise, self._noise_pos, self._noisy, self._zero, self._ref_given,
                  self._wrenches, obs, self._diag, rewards, self.codes, truncated, self._work)
        if self.n_threads == 1 or self.num_envs < 2 * MIN_COPIES_PER_THREAD:
            status = _batch_step(*arrays)
        else:
            status = self._step_threads(arrays)
        if status < 0:
            b, i = divmod(-1 - status, self.n_agents)
            raise ValueError(f"action of copy {b}, agent_{i} must be finite (no NaN or inf), got {a[b, i].tolist()}")
        self._rows_left -= 1
        if active is not None:
            self.codes[op == 0] = 0
        terminated = self.codes != 0
        self._obs = obs
        return obs, rewards, terminated, truncated

    def _step_threads(self, arrays: tuple) -> int:
        """The batch kernel on ``n_threads`` contiguous chunks of copies, one thread each."""
        if self._runner is None:
            # passed whole to each chunk (own copies): the zero noise row, the given reference, the scratch
            self._runner = ChunkRunner(_batch_step, self.num_envs, self.n_threads, shared=(14, 15, 22), min_chunk=MIN_COPIES_PER_THREAD)
        op, a = arrays[0], arrays[10]
        if not np.isfinite(a).all():  # refuse before any chunk steps (actions of inactive copies do not count)
            bad = np.argwhere(~np.isfinite(a) & (op == _STEP)[:, None, None])
            if bad.shape[0]:
                return -1 - (int(bad[0, 0]) * self.n_agents + int(bad[0, 1]))
        for status in self._runner(*arrays):
            if status < 0:  # cannot happen after the check above; kept as a guard
                return status
        return 0

    def close(self) -> None:
        """Stop the worker threads (``parallel``); the object stays usable (they restart on demand)."""
        if self._runner is not None:
            self._runner.close()

    # -- what a copy's infos would say ---------------------------------------------------------
    @property
    def position_error(self) -> np.ndarray:
        """(B,) true |p~| [m] after the last step of each copy."""
        return self._diag[:, 0].copy()

    @property
    def orientation_error(self) -> np.ndarray:
        """(B,) true |sigma~| after the last step of each copy."""
        return self._diag[:, 1].copy()

    @property
    def wrenches(self) -> np.ndarray:
        """(B, 4, N, 6) commanded, produced, delivered and dead-zone wrenches of the last step."""
        return self._wrenches.reshape(self.num_envs, 4, self.n_agents, 6).copy()

    def termination_reason(self, b: int) -> str | None:
        """The environment's ``termination_reason`` text for copy b's last step (None: not terminated)."""
        code = int(self.codes[b])
        if code == 0:
            return None
        cfg = self.configs[b]
        if code == TERM_NONFINITE:
            return "non-finite state (the simulation diverged); the state is the last finite one"
        if code == TERM_POSITION:
            return f"position error {self._diag[b, 0]:.3g} m exceeds max_position_error = {cfg.max_position_error} m"
        x = self.x[b]
        speed = max(float(np.sqrt(x[7:10] @ x[7:10])), float(np.sqrt(x[10:13] @ x[10:13])))
        return f"speed {speed:.3g} (|v| m/s or |w| rad/s) exceeds max_speed = {cfg.max_speed}"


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

    metadata = {"name": "coopmanip_v0_vector", "autoreset_mode": gymnasium.vector.AutoresetMode.NEXT_STEP}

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
            obs = core._obs.copy()
            core.reset_copies(idx, seeds, obs)
            core._obs = obs
            self._ended[idx] = False
        else:
            obs = core.reset(seed)
            self._ended[:] = False
            self._started = True
        return self._flat(obs), {}

    def step(self, actions: Any) -> tuple:
        if not self._started:
            raise RuntimeError("call reset() before step()")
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
        infos["position_error"] = core._diag[:, 0].copy()
        infos["orientation_error"] = core._diag[:, 1].copy()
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
        self.core.close()
        self.closed = True


_SB3_CLASS = None


def _sb3_class():
    """The SB3 VecEnv subclass, created on first use (SB3 is imported only here)."""
    global _SB3_CLASS
    if _SB3_CLASS is not None:
        return _SB3_CLASS
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class CoopManipSB3VecEnv(VecEnv):
        """B copies as an SB3 ``VecEnv`` (one joint action per copy; same-step autoreset).

        ``infos[b]`` holds ``terminal_observation`` (the last observation of an episode that
        ended at this step; the returned one is the next episode's first) and
        ``TimeLimit.truncated`` (True when it ended by the time limit, so SB3 bootstraps), as
        SB3's own ``DummyVecEnv`` does. ``seed(s)`` seeds copy b with s + b at the next reset.
        Observations and actions as :class:`CoopManipVectorEnv`; ``obs_dtype`` (default float32,
        what SB3's buffers store) casts the observations at the boundary.
        """

        def __init__(self, core: BatchedCoopManip, obs_dtype: Any = np.float32) -> None:
            self.core = core
            self._obs_dtype = np.dtype(obs_dtype)
            obs_space, act_space = _spaces(core)
            obs_space = gymnasium.spaces.Box(-np.inf, np.inf, obs_space.shape, self._obs_dtype)
            act_space = gymnasium.spaces.Box(act_space.low.astype(np.float32), act_space.high.astype(np.float32), act_space.shape, np.float32)
            super().__init__(core.num_envs, obs_space, act_space)
            self._actions = None
            self._buf: np.ndarray | None = None  # the core's float64 observations, reused each step
            self._seeds: list | None = None
            self._started = False

        def _out(self, obs: np.ndarray) -> np.ndarray:
            return obs.reshape(self.num_envs, -1).astype(self._obs_dtype)

        def reset(self):
            obs = self.core.reset(self._seeds)
            self._seeds = None
            self._started = True
            self.reset_infos = [{} for _ in range(self.num_envs)]
            return self._out(obs)

        def seed(self, seed: int | None = None):
            if seed is None:
                self._seeds = None
                return [None] * self.num_envs
            self._seeds = [int(seed) + b for b in range(self.num_envs)]
            return list(self._seeds)

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = actions

        def step_wait(self):
            core = self.core
            if self._buf is None:
                self._buf = np.empty((self.num_envs, core.n_agents, OBS_DIM))
            obs, rewards, terminated, truncated = core.step(self._actions, out=self._buf)  # converted below
            done = terminated | truncated
            infos = [{} for _ in range(self.num_envs)]
            if done.any():
                idx = np.flatnonzero(done)
                for b in idx:
                    infos[b]["terminal_observation"] = obs[b].reshape(-1).astype(self._obs_dtype)
                    infos[b]["TimeLimit.truncated"] = bool(truncated[b])
                core.reset_copies(idx, None, obs)
            return self._out(obs), rewards.astype(np.float32), done, infos

        def close(self) -> None:
            self.core.close()

        def get_attr(self, attr_name: str, indices=None) -> list:
            return [getattr(self.core, attr_name)] * len(self._get_indices(indices))

        def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
            setattr(self.core, attr_name, value)

        def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
            return [getattr(self.core, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

        def env_is_wrapped(self, wrapper_class: type, indices=None) -> list:
            return [False] * len(self._get_indices(indices))

        def get_images(self):
            return [None] * self.num_envs

    _SB3_CLASS = CoopManipSB3VecEnv
    return _SB3_CLASS


def make_sb3_vec_env(scenario: Any = "paper-1", num_envs: int | None = None, *, configs: Sequence[ScenarioConfig] | None = None,
                     max_cycles: int | None = None, parallel: bool | int = False, obs_dtype: Any = np.float32, **overrides: Any):
    """An SB3 ``VecEnv`` over :class:`BatchedCoopManip` (SB3 is imported here, not at module import).

    ``make_sb3_vec_env("paper-1", 64, action_mode="normalized", max_cycles=500)``; see
    :class:`CoopManipVectorEnv` for the layout of observations and actions.
    """
    core = BatchedCoopManip(scenario, num_envs, configs=configs, max_cycles=max_cycles, parallel=parallel, **overrides)
    return _sb3_class()(core, obs_dtype=obs_dtype)
