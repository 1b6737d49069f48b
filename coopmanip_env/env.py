"""The PettingZoo parallel environment: a thin shell over :mod:`coopmanip_env.plant`."""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import EzPickle, seeding
from pettingzoo import ParallelEnv

from coopmanip_env.compiled.actuation import SATURATION_MODES
from coopmanip_env.compiled.dynamics import STATE_DIM, com_form
from coopmanip_env.observation import OBS_DIM
from coopmanip_env.compiled.plant import DIAG_DIM, NOISE_DIM, REF_DIM, TERM_NONFINITE, TERM_POSITION, observe, pack_params, transition
from coopmanip_env.scenario import ConfigError, ScenarioConfig, make_scenario
from coopmanip_env.compiled.rotations import expm_so3, rot_to_quat
from coopmanip_env.trajectory import Lemniscate
from coopmanip_env.compiled.trajectories import lemniscate_eval


class EpisodeEndedError(RuntimeError):
    """``step`` was called before ``reset`` or after the episode ended."""


class ActionError(ValueError):
    """An action is malformed; the message names the agent and what was expected."""


class CoopManipEnv(ParallelEnv, EzPickle):
    """N robotic agents carry one passive rigid cube along a reference trajectory.

    | Property          | Value                                                        |
    |-------------------|--------------------------------------------------------------|
    | Agents            | ``agent_0 ... agent_{N-1}`` (N = ``n_agents``, default 4)    |
    | Action shape      | (6,) float64 per agent                                       |
    | Action values     | raw: (-inf, inf) [N, N m]; normalized: [-1, 1]               |
    | Observation shape | (49,) float64 per agent (:mod:`coopmanip_env.observation`)   |
    | Observation values| (-inf, inf)                                                  |
    | State shape       | (13,) float64: ``[p(3), q w,x,y,z (4), v(3), w(3)]``         |

    **Description.** Full 6-DoF rigid-body dynamics on SE(3) of the object, written at the
    measurement point P (SPEC 2), integrated by RK4 with the commands held over each control
    period ``dt``. Each agent applies a wrench at its grasp point through per-axis saturation and
    a loss-of-effectiveness factor (SPEC 3). No gravity (free-flying robots).

    **Action space.** Agent i's commanded wrench ``u_i_cmd = [f_x, f_y, f_z, t_x, t_y, t_z]`` at
    its grasp point, inertial coordinates, in N and N m. With ``action_mode="normalized"`` the
    action lies in [-1, 1] and is multiplied by ``action_scale`` (force, torque); values outside
    [-1, 1] are clipped. The actuator delivers ``Lambda_i sat_i(u_i_cmd)`` (``saturation_mode=
    "command"``, paper eq. 4) or ``sat_i(Lambda_i u_i_cmd)`` (``"delivered"``).

    **Observation space.** What a real agent has: time, the *measured* pose and velocity of P
    (Gaussian noise, attitude noise as a random rotation), the reference pose, velocity and
    acceleration, and the wrench its own actuator produced at the last step (the saturated
    command before the unknown efficiency). Layout: :data:`coopmanip_env.observation.OBS`.

    **Rewards.** One shared team reward per step, the same for every agent:
    ``r = -(w_p |p~|/s_p + w_o |sigma~|/s_o + w_u * mean_i (|f_i|^2/F^2 + |t_i|^2/T^2))``
    with ``(w_p, w_o, w_u) = reward_weights``, ``(s_p, s_o) = reward_scales``, ``(F, T) =
    action_scale`` and ``f_i, t_i`` the produced wrench; the errors are the true ones after the
    step. Range (-inf, 0].

    **Starting state.** On the reference at t = 0 (at rest for the default lemniscate), plus
    ``initial_pose_offset``, ``initial_twist`` and, if ``initial_pose_noise_std > 0``, a random
    offset drawn from the environment's generator.

    **Episode end.**
    - Termination: the true |p~| exceeds ``max_position_error``, |v| or |w| exceeds
      ``max_speed``, or the state is no longer finite. ``infos[agent]["termination_reason"]``
      says which; the returned observation is the last finite one.
    - Truncation: ``duration`` elapsed (or ``max_cycles`` steps, if given).

    **Faults.** ``FaultEvent(time, agent, efficiency)`` sets lambda_i at ``time`` exactly: if
    the time falls inside a control period, that period is integrated in two pieces.

    **Arguments.** ``CoopManipEnv(config: ScenarioConfig | str = "paper-1", render_mode=None,
    max_cycles=None, **overrides)``; every field of :class:`ScenarioConfig` can be overridden by
    name (an unknown name raises :class:`ConfigError`).

    **Version history.** v0: initial release.
    """

    metadata = {"name": "coopmanip_v0", "render_modes": ["human", "rgb_array"], "is_parallelizable": True, "render_fps": 25}

    def __init__(
        self,
        config: ScenarioConfig | str = "paper-1",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        **overrides: Any,
    ) -> None:
        EzPickle.__init__(self, config, render_mode, max_cycles, **overrides)
        cfg = make_scenario(config, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if max_cycles is not None and (isinstance(max_cycles, bool) or not isinstance(max_cycles, (int, np.integer)) or max_cycles < 1):
            raise ConfigError(f"max_cycles must be a positive integer or None, got {max_cycles!r}")
        self.config = cfg
        self.render_mode = render_mode
        self.max_steps = cfg.n_steps if max_cycles is None else min(cfg.n_steps, int(max_cycles))
        n = cfg.n_agents
        self.possible_agents = cfg.agent_names
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        if cfg.action_mode == "raw":
            act = gymnasium.spaces.Box(-np.inf, np.inf, (6,), np.float64)
        else:
            act = gymnasium.spaces.Box(-1.0, 1.0, (6,), np.float64)
        self.observation_spaces = {a: gymnasium.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64) for a in self.possible_agents}
        self.action_spaces = {a: act if i == 0 else gymnasium.spaces.Box(act.low, act.high, act.shape, act.dtype) for i, a in enumerate(self.possible_agents)}
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float64)
        # constant plant data, computed once
        self._body = com_form(np.ascontiguousarray(cfg.theta))  # (m, r_b, Ic, Ic_inv)
        self._grasp = np.ascontiguousarray(cfg.grasp_array)
        self._limits = np.ascontiguousarray(cfg.limits)
        self._mode = SATURATION_MODES[cfg.saturation_mode]
        self._noise_std = np.ascontiguousarray(cfg.noise_std)
        self._noisy = bool(np.any(self._noise_std > 0))
        self._scale = np.repeat(np.asarray(cfg.action_scale, dtype=float), 3)
        self._inv_scale2 = 1.0 / self._scale**2
        self._fault_times = np.array([e.time for e in cfg.faults], dtype=float)
        self._fault_agents = np.array([e.agent for e in cfg.faults], dtype=np.int64)
        self._fault_lams = np.array([e.efficiency for e in cfg.faults], dtype=float).reshape(-1, 6)
        self._tol = 1e-9 * cfg.dt
        self._params = pack_params(cfg)  # constant plant data, packed for the compiled step
        traj = cfg.trajectory
        # the default trajectory is evaluated inside the compiled step; others in Python
        self._traj_params = np.ascontiguousarray(traj.packed) if isinstance(traj, Lemniscate) else np.zeros(0)
        self._empty = np.zeros(REF_DIM)
        wp, wo, wu = cfg.reward_weights
        sp, so = cfg.reward_scales
        self._rw = (wp / sp, wo / so, wu / n)
        self._renderer = None
        self._np_random, self._np_random_seed = seeding.np_random(None)
        self._zero_noise = np.zeros(NOISE_DIM)
        self._noise_pos = self._NOISE_BLOCK
        self._noise_buf = None
        self._x = np.zeros(STATE_DIM)
        self._n = n
        self._u_shape = (n, 6)
        self._dt = cfg.dt
        self._k = -1
        self._done = True

    # -- PettingZoo API ---------------------------------------------------------------------
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.action_spaces[agent]

    @property
    def np_random(self) -> np.random.Generator:
        """The environment's own generator (Gymnasium seeding semantics)."""
        return self._np_random

    @property
    def dt(self) -> float:
        """Control period [s] (public: an agent knows how often it acts)."""
        return self.config.dt

    @property
    def time(self) -> float:
        """Simulated time since reset [s]."""
        return max(self._k, 0) * self.config.dt

    def _reference(self, t: float) -> tuple:
        if self._traj_params.shape[0]:
            return lemniscate_eval(t, self._traj_params)
        ref = self.config.trajectory.evaluate(t)
        out = tuple(np.ascontiguousarray(np.asarray(a, dtype=np.float64)) for a in ref)
        shapes = ((3,), (3, 3), (3,), (3,), (3,), (3,))
        for name, a, s in zip(("p", "R", "v", "w", "a", "alpha"), out, shapes):
            if a.shape != s or not np.all(np.isfinite(a)):
                raise ValueError(f"trajectory.evaluate({t}) returned {name} with shape {a.shape} (expected {s}, finite)")
        return out

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
            self._noise_pos = self._NOISE_BLOCK  # discard draws of the previous seed
        cfg = self.config
        self.agents = list(self.possible_agents)
        self._k = 0
        self._done = False
        self._lam = cfg.efficiency0.copy()
        self._next_fault = np.zeros(1, dtype=np.int64)
        self._apply_faults_until(0.0)
        p_ref, R_ref, v_ref, w_ref, a_ref, al_ref = self._reference(0.0)
        off = np.asarray(cfg.initial_pose_offset, dtype=float)
        if cfg.initial_pose_noise_std > 0:
            off = off + cfg.initial_pose_noise_std * self._np_random.standard_normal(6)
        R0 = expm_so3(off[3:6]) @ R_ref
        x = np.empty(STATE_DIM)
        x[0:3] = p_ref + off[0:3]
        x[3:7] = rot_to_quat(R0)
        x[7:13] = np.asarray(cfg.initial_twist, dtype=float)
        self._x = x
        zeros = np.zeros((cfg.n_agents, 6))
        obs_arr, err = observe(0.0, x, self._noise_std, self._noise(), p_ref, R_ref, v_ref, w_ref, a_ref, al_ref, zeros)
        diag = np.zeros(DIAG_DIM)
        diag[:8] = err
        return self._package(0.0, obs_arr, zeros, np.zeros((2, cfg.n_agents, 6)), diag)

    def _apply_faults_until(self, t: float) -> None:
        faults = self.config.faults
        while self._next_fault[0] < len(faults) and faults[self._next_fault[0]].time <= t + self._tol:
            ev = faults[self._next_fault[0]]
            self._lam[ev.agent] = ev.efficiency
            self._next_fault[0] += 1

    _NOISE_BLOCK = 256

    def _noise(self) -> np.ndarray:
        """Next 12 standard normal draws from the environment's generator.

        Drawn in blocks (one generator call per 256 steps, since each call costs microseconds);
        the sequence is the generator's stream in order, so seeding semantics are unchanged:
        same seed, same run; ``reset()`` without a seed continues the stream.
        """
        if not self._noisy:
            return self._zero_noise
        if self._noise_pos >= self._NOISE_BLOCK:
            self._noise_buf = self._np_random.standard_normal((self._NOISE_BLOCK, NOISE_DIM))
            self._noise_pos = 0
        z = self._noise_buf[self._noise_pos]
        self._noise_pos += 1
        return z

    def noise_sequence(self, n_steps: int) -> np.ndarray:
        """The next ``n_steps`` measurement-noise draws (n_steps, 12), consumed from the stream.

        For compiled closed-loop runners that replay this environment bit for bit: after
        ``reset(seed)``, step k of the episode uses row k. The environment should not be stepped
        afterwards (its stream has moved on).
        """
        return np.array([self._noise() for _ in range(n_steps)]).reshape(n_steps, NOISE_DIM)

    def _validate(self, actions: dict) -> np.ndarray:
        """The actions as a fresh (N, 6) float64 array in agent order (finiteness is checked by
        the compiled step, :func:`coopmanip_env.plant.transition`, which also clips and scales
        normalized actions)."""
        if self._done:
            raise EpisodeEndedError("the episode has ended (or reset() was never called): call reset() before step()")
        # fast path: a plain dict naming every agent once, float64 arrays stacking to (N, 6)
        if actions.__class__ is dict and len(actions) == self._n:
            try:
                arrs = [actions[a] for a in self.possible_agents]
                if all(a.dtype is _F64 for a in arrs):
                    u = np.array(arrs)
                    if u.shape == self._u_shape:
                        return u
            except (KeyError, TypeError, ValueError, AttributeError):
                pass
        if not isinstance(actions, dict):
            raise ActionError(f"actions must be a dict {{agent_name: (6,) array}}, got {type(actions).__name__}")
        n = self.config.n_agents
        if len(actions) != n or any(a not in self._index for a in actions):
            unknown = sorted(a for a in actions if a not in self._index)
            missing = sorted(a for a in self.agents if a not in actions)
            raise ActionError(f"actions must name every live agent exactly once; missing {missing}, unknown {unknown}")
        u = np.empty((n, 6))
        for name, a in actions.items():
            if type(a) is not np.ndarray or a.dtype != np.float64:
                try:
                    arr = np.asarray(a)
                except Exception as exc:  # pragma: no cover - exotic inputs
                    raise ActionError(f"action of {name} is not an array: {exc}") from None
                if arr.dtype.kind not in "fiu" or arr.dtype == np.float16:
                    raise ActionError(f"action of {name} must be a real numeric array of shape (6,), got dtype {arr.dtype}")
                a = arr.astype(np.float64)
            if a.shape != (6,):
                raise ActionError(f"action of {name} must have shape (6,) [f_x, f_y, f_z, t_x, t_y, t_z], got shape {a.shape}")
            u[self._index[name]] = a
        return u

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        # The hot path of every user loop (~30 us in all, benchmarks/bench_step.py, of which the
        # compiled step is ~2 us): the rest is the dicts and array views the API returns, so
        # nothing else belongs here.
        u = self._validate(actions)
        n = self._n
        k = self._k
        t1 = (k + 1) * self._dt
        ref_given = self._empty if self._traj_params.shape[0] else self._packed_reference(t1)
        obs_arr = np.empty((n, OBS_DIM))
        wrenches = np.empty((4 * n, 6))  # rows: commanded, produced, delivered, dead zone (N each)
        diag = np.empty(DIAG_DIM)
        z = self._noise()
        code, r = transition(self._params, self._x, self._lam, self._next_fault, self._fault_times, self._fault_agents,
                             self._fault_lams, k, u, z, ref_given, wrenches, obs_arr, diag)
        if code < 0:  # a non-finite action: nothing was changed; give the noise row back
            if z is not self._zero_noise:
                self._noise_pos -= 1
            bad = -1 - code
            raise ActionError(f"action of {self.possible_agents[bad]} must be finite (no NaN or inf), got {u[bad].tolist()}")
        self._k = k + 1
        terminated = code != 0
        truncated = (not terminated) and self._k >= self.max_steps
        obs, infos = self._package_rows(t1, obs_arr, wrenches, diag)
        agents = self.agents
        rewards = dict.fromkeys(agents, r)
        terms = dict.fromkeys(agents, terminated)
        truncs = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            if terminated:
                reason = self._termination_reason(code, diag)
                for a in agents:
                    infos[a]["termination_reason"] = reason
            self._done = True
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def _termination_reason(self, code: int, diag: np.ndarray) -> str:
        cfg = self.config
        if code == TERM_NONFINITE:
            return "non-finite state (the simulation diverged); the state is the last finite one"
        if code == TERM_POSITION:
            return f"position error {diag[0]:.3g} m exceeds max_position_error = {cfg.max_position_error} m"
        x = self._x
        speed = max(_norm3(x[7:10]), _norm3(x[10:13]))
        return f"speed {speed:.3g} (|v| m/s or |w| rad/s) exceeds max_speed = {cfg.max_speed}"

    def _packed_reference(self, t: float) -> np.ndarray:
        p, R, v, w, a, al = self._reference(t)
        return np.concatenate([p, R.ravel(), v, w, a, al])

    def _package(self, t: float, obs_arr: np.ndarray, commanded: np.ndarray, wrench: np.ndarray, diag: np.ndarray) -> tuple[dict, dict]:
        """Per-agent dicts from the step's arrays (views: one allocation per array, not per agent)."""
        n = commanded.shape[0]
        rows = np.empty((4 * n, 6))
        rows[0:n] = commanded
        rows[n : 3 * n] = wrench.reshape(2 * n, 6)
        rows[3 * n :] = commanded - wrench[0]
        return self._package_rows(t, obs_arr, rows, diag)

    @property
    def _last(self) -> tuple:
        """(commanded, produced, delivered) of the last step, each (N, 6) (the renderer reads them)."""
        w = self._wrench_rows
        n = w.shape[0] // 4
        return w[0:n], w[n : 2 * n], w[2 * n : 3 * n]

    def _package_rows(self, t: float, obs_arr: np.ndarray, wrenches: np.ndarray, diag: np.ndarray) -> tuple[dict, dict]:
        """:meth:`_package` for the (4 N, 6) wrench rows of :func:`coopmanip_env.plant.transition`
        (commanded, produced, delivered, dead zone): every dict value is a view of a step array."""
        names = self.possible_agents
        n = self._n
        self._wrench_rows = wrenches
        rows = list(wrenches)
        # every agent's info is a copy of this one with its own rows (copying a dict is cheaper
        # than building it: this function is most of the cost of a step)
        base = {"t": t, "commanded": None, "produced": None, "delivered": None, "dead_zone": None,
                "position_error": None, "orientation_error": None, "p_error": diag[2:5], "sigma_error": diag[5:8]}
        base["position_error"], base["orientation_error"] = diag[0:2].tolist()
        infos = {}
        for a, c, p, d, z in zip(names, rows[0:n], rows[n : 2 * n], rows[2 * n : 3 * n], rows[3 * n :]):
            info = base.copy()
            info["commanded"] = c
            info["produced"] = p
            info["delivered"] = d
            info["dead_zone"] = z
            infos[a] = info
        return dict(zip(names, obs_arr)), infos

    def state(self) -> np.ndarray:
        """True global state (13,) float64: ``[p(3), q w,x,y,z (4), v(3), w(3)]`` (a copy)."""
        return self._x.copy()

    # -- rendering --------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._k < 0:  # no state yet (it is all zeros, not a pose)
            raise EpisodeEndedError("reset() must be called before render()")
        if self._renderer is None:
            from coopmanip_env.render import Renderer

            cfg = self.config
            ts = np.linspace(0.0, cfg.duration, 400)
            offset = np.array([0.0, 0.0, -0.5 * cfg.side])
            path = np.array([r[0] + r[1] @ offset for r in (self._reference(float(t)) for t in ts)])
            self._renderer = Renderer(cfg.side, offset, cfg.grasp_array, path, render_mode=self.render_mode)
        x = self._x
        R = _rot(x)
        ref = self._reference(self.time)
        return self._renderer.render(self.time, x[0:3], R, self._last[2], ref[0] + ref[1] @ np.array([0.0, 0.0, -0.5 * self.config.side]))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:  # EzPickle rebuilds from the constructor arguments
        return EzPickle.__getstate__(self)


_F64 = np.dtype(np.float64)


def _norm3(a: np.ndarray) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _rot(x: np.ndarray) -> np.ndarray:
    from coopmanip_env.compiled.rotations import quat_to_rot

    return quat_to_rot(x[3:7])
