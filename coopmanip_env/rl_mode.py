"""The RL-ready mode of the environment: :class:`RLReadyEnv`, a PettingZoo parallel env over
:class:`coopmanip_env.env.CoopManipEnv` configured by one frozen :class:`RLMode`.

What changes against the plain environment (which stays the physics and measurement face):

- action: Box [-1, 1]^6 float32 times ``action_scale`` (the plain env's raw action is unbounded),
  in the reference frame with ``frame="reference"``;
- observation: (``layout.size``,) float32 in [-1, 1] (the plain one is (49,), unbounded, with
  the raw time ``t``): the reference phase, the tracking errors, the agent's own grasp and its own
  (optionally its neighbours') actuator output;
- reward: bounded ``exp(-cost / reward_scale)`` in (0, 1], or linear with a termination penalty
  worth the rest of the episode (the plain team reward is <= 0, so losing the object early ends
  the costs);
- credit: ``"team"``, or ``"own"``: shared tracking plus the agent's own effort and squeezing;
- team size: with ``team_view`` ``"own"`` or ``"neighbours"`` the observation does not depend
  on N, so a policy trained with N = 4 runs with N = 3 or 6.

**Cost of a step** (true errors after the step, produced wrenches ``u_i = [f_i; t_i]``, as the
plain env's reward; ``(w_p, w_o, w_u) = reward_weights``, ``(s_p, s_o) = reward_scales``,
``(F, T) = action_scale`` of the scenario):

- tracking ``c_track = w_p |p~| / s_p + w_o |sigma~| / s_o``;
- effort ``e_i = |f_i|^2 / F^2 + |t_i|^2 / T^2``;
- squeezing ``q_i = |x_i^int|^2``, where ``x = D^-1 u`` (stacked, normalized by ``D = diag(F, F,
  F, T, T, T)`` per agent) and ``x^int = x - A^T (A A^T)^-1 A x`` is its part in the null space
  of ``A = G D``, ``G = [H(R, r_1) ... H(R, r_N)]`` the grasp map to P (docs/mathematics.md section 3):
  the internal wrench, which moves nothing and only squeezes the object (:func:`internal_wrench`);
- team cost ``c = c_track + w_u mean_i e_i + squeeze_weight mean_i q_i``; agent i's own cost
  (``credit="own"``) ``c_i = c_track + w_u e_i + squeeze_weight q_i``.

With ``squeeze_weight = 0`` and ``reward="linear"`` the team reward is the plain env's reward.

**Reward.** ``"bounded"``: ``exp(-c / reward_scale)`` in (0, 1], every step kept is worth
having, so ending the episode early never pays. With ``coarse_scale = S > 0`` it has two scales,
``(1 - w) exp(-c / reward_scale) + w exp(-c / S)`` (``w = coarse_weight``), still in (0, 1]: a fine
scale (a few millimetres' cost) rewards precision but is flat, so gives no gradient, far from the
reference, where the coarse one still does (the object is lost at ``|p~| = max_position_error``,
a cost of 10 in the presets: ``exp(-10 / 5) = 0.14``). ``"linear"``: ``-c``, and at a termination the
step's reward also carries ``-(steps left) * c``: the object stays lost at that cost for the
rest of the episode.

**Observation** of agent i (:func:`rl_observation_layout`; every block divided by its scale in
:data:`OBS_SCALES` and passed through ``tanh``, so it lies in (-1, 1)): ``phase`` (sin, cos of the
reference's lap phase ``2 pi t / period``, ``period`` the trajectory's, else the duration),
``progress`` (``2 t / duration - 1``), the *measured* tracking errors ``p_err, sigma_err,
v_err, w_err`` (docs/mathematics.md section 4.1), the reference's ``v_ref, w_ref, a_ref,
alpha_ref``, the agent's nominal ``grasp`` point (P coordinates, the face centre when the
scenario places the grasps: the true grasp may lie ``grasp_error`` off it), its own actuator
output ``u`` and, with ``team_view="neighbours"``, those of agents i-1 and i+1 (ring order;
``"all"``: every other agent's, i+1, i+2, ..., so the size grows with N). With ``frame=
"reference"`` every vector is expressed in the reference frame (``R_ref^T x``) and the action
is too (the env receives ``R_ref a``, then clips per axis): the task looks the same at every
point of the eight. ``frame="inertial"`` keeps inertial coordinates.

**Infos** are the plain env's plus ``team_reward`` (this mode's team reward of the step, the
same for every agent: sum it over an episode for the team return) and
``TimeLimit.truncated`` (True when the episode ended by its time limit, as SB3 reads it; the
PettingZoo ``truncations`` dict says the same).

Example::

    from coopmanip_env.rl_mode import RLMode, RLReadyEnv
    env = RLReadyEnv("paper-1", RLMode(credit="own", squeeze_weight=0.1), dt=0.05, physics_substeps=5)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from coopmanip_env.compiled.actuation import grasp_map
from coopmanip_env.compiled.plant import tracking_errors
from coopmanip_env.compiled.rotations import quat_to_rot
from coopmanip_env.env import ActionError, CoopManipEnv
from coopmanip_env.observation import OBS, ObservationLayout
from coopmanip_env.scenario import ConfigError, ScenarioConfig, grasp_points_on_faces, make_scenario

__all__ = ["RLMode", "RLReadyEnv", "EnvWrapperFaces", "OBS_SCALES", "rl_observation_layout", "internal_wrench",
           "tracking_and_effort", "bounded_reward",
           "team_rewards", "step_costs"]

REWARDS = ("bounded", "linear")
CREDITS = ("team", "own")
TEAM_VIEWS = ("own", "neighbours", "all")
FRAMES = ("reference", "inertial")

#: scale of each observation block before ``tanh`` (value at which tanh reaches 0.76): the
#: errors a tracking policy must resolve are centimetres and centi-radians, the paper's eight
#: reaches ~0.2 m/s and ~0.2 rad/s with accelerations of ~0.02; ``grasp`` in metres (the 1 m cube's
#: grasps at 0.5 m); ``u`` in units of ``action_scale`` (scale 1 per axis).
OBS_SCALES: dict[str, float] = {
    "phase": 1.0, "progress": 1.0, "p_err": 0.1, "sigma_err": 0.1, "v_err": 0.1, "w_err": 0.1,
    "v_ref": 0.5, "w_ref": 0.5, "a_ref": 0.05, "alpha_ref": 0.05, "grasp": 1.0, "u": 1.0,
}
_BASE_FIELDS = (("phase", 2), ("progress", 1), ("p_err", 3), ("sigma_err", 3), ("v_err", 3), ("w_err", 3),
                ("v_ref", 3), ("w_ref", 3), ("a_ref", 3), ("alpha_ref", 3), ("grasp", 3), ("u", 6))


@dataclass(frozen=True)
class RLMode:
    """How an RL learner sees the environment (module docstring: costs, rewards, observation).

    - ``reward`` = ``"bounded"``: ``exp(-cost / reward_scale)`` in (0, 1]; ``"linear"``: ``-cost``
      plus the termination penalty;
    - ``reward_scale`` = 1.0: cost at which the bounded reward is 1/e (> 0);
    - ``coarse_scale`` = 0.0: the bounded reward's second, coarse scale (> 0), or 0: none;
    - ``coarse_weight`` = 0.5: its weight ``w`` in [0, 1];
    - ``squeeze_weight`` = 0.0: weight of the internal-force (squeezing) cost (>= 0);
    - ``credit`` = ``"team"``: every agent gets the team reward; ``"own"``: shared tracking plus
      the agent's own effort and squeezing;
    - ``team_view`` = ``"own"``: whose actuator outputs an agent observes: ``"own"``,
      ``"neighbours"`` (i-1, i+1) or ``"all"``;
    - ``frame`` = ``"reference"``: coordinates of observations and actions, ``"reference"`` or ``"inertial"``.
    """

    reward: str = "bounded"
    reward_scale: float = 1.0
    coarse_scale: float = 0.0
    coarse_weight: float = 0.5
    squeeze_weight: float = 0.0
    credit: str = "team"
    team_view: str = "own"
    frame: str = "reference"

    def __post_init__(self) -> None:
        for name, allowed in (("reward", REWARDS), ("credit", CREDITS), ("team_view", TEAM_VIEWS), ("frame", FRAMES)):
            value = getattr(self, name)
            if value not in allowed:
                raise ConfigError(f"RLMode.{name} must be one of {allowed}, got {value!r}")
        for name, positive in (("reward_scale", True), ("coarse_scale", False), ("coarse_weight", False),
                               ("squeeze_weight", False)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) or not np.isfinite(value) \
                    or (value <= 0 if positive else value < 0):
                raise ConfigError(f"RLMode.{name} must be a finite number {'> 0' if positive else '>= 0'}, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.coarse_weight > 1:
            raise ConfigError(f"RLMode.coarse_weight must lie in [0, 1], got {self.coarse_weight!r}")
        if self.coarse_scale > 0 and self.reward != "bounded":
            raise ConfigError(f"RLMode.coarse_scale is a scale of the bounded reward, not of reward={self.reward!r}")


def rl_observation_layout(team_view: str, n_agents: int) -> ObservationLayout:
    """Named slices of an agent's RL-mode observation: the base blocks, then ``u_nb1``, ``u_nb2``
    (``"neighbours"``) or ``u_nb1 ... u_nb{N-1}`` (``"all"``, agents i+1, i+2, ... in ring order)."""
    fields = list(_BASE_FIELDS)
    extra = {"own": 0, "neighbours": min(2, n_agents - 1), "all": n_agents - 1}[team_view]
    fields += [(f"u_nb{j + 1}", 6) for j in range(extra)]
    slices, start = {}, 0
    for name, size in fields:
        slices[name] = slice(start, start + size)
        start += size
    return ObservationLayout(slices=slices, size=start)


def _neighbours(i: int, n: int, team_view: str) -> list[int]:
    if team_view == "own" or n == 1:
        return []
    if team_view == "neighbours":
        return [(i - 1) % n] + ([(i + 1) % n] if n > 2 else [])
    return [(i + j) % n for j in range(1, n)]


def internal_wrench(R: np.ndarray, grasps: np.ndarray, x: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(N, 6) internal part of normalized wrenches ``x`` (N, 6): ``x - A^T (A A^T)^-1 A x`` with
    ``A = G D`` (6, 6N), ``G = [H(R, r_1) ... H(R, r_N)]`` (``R`` (3, 3) attitude of P, ``grasps``
    (N, 3) in P coordinates [m]) and ``D`` the per-agent ``diag(scale)`` (6,) [N, N m]: the part
    of the team's wrench that produces no net wrench at P (it squeezes the object)."""
    n = grasps.shape[0]
    A = np.hstack([grasp_map(R, grasps[i]) * scale[None, :] for i in range(n)])
    xs = x.reshape(6 * n)
    moving = A.T @ np.linalg.solve(A @ A.T, A @ xs)
    return (xs - moving).reshape(n, 6)


def tracking_and_effort(position_error: Any, orientation_error: Any, produced: np.ndarray, config: ScenarioConfig) -> tuple:
    """(``c_track`` (...), ``e`` (..., N)) of the module docstring from true errors (...) [m, -]
    and produced wrenches (..., N, 6) [N, N m] (one step, or a trace of T steps)."""
    w_p, w_o, _ = config.reward_weights
    s_p, s_o = config.reward_scales
    F, T = config.action_scale
    x = np.asarray(produced) / np.array([F, F, F, T, T, T])
    track = w_p * np.asarray(position_error) / s_p + w_o * np.asarray(orientation_error) / s_o
    return track, np.einsum("...ij,...ij->...i", x, x)


def team_rewards(position_error: np.ndarray, orientation_error: np.ndarray, produced: np.ndarray,
                 config: ScenarioConfig) -> np.ndarray:
    """(T,) the plain env's team rewards ``-(c_track + w_u mean_i e_i)`` of a trace: errors (T,), produced (T, N, 6)."""
    track, effort = tracking_and_effort(position_error, orientation_error, produced, config)
    return -(track + config.reward_weights[2] * effort.mean(axis=-1))


def step_costs(position_error: float, orientation_error: float, produced: np.ndarray, R: np.ndarray, grasps: np.ndarray,
               config: ScenarioConfig, squeeze_weight: float) -> tuple[float, np.ndarray]:
    """(team cost, (N,) own costs) of one step (module docstring): true errors [m, -], produced
    wrenches (N, 6) [N, N m], attitude R (3, 3), true grasps (N, 3) [m]."""
    w_u = config.reward_weights[2]
    F, T = config.action_scale
    scale = np.array([F, F, F, T, T, T])
    x = produced / scale
    track, effort = tracking_and_effort(position_error, orientation_error, produced, config)
    track = float(track)
    if squeeze_weight > 0:
        xi = internal_wrench(R, grasps, x, scale)
        squeeze = np.einsum("ij,ij->i", xi, xi)
    else:
        squeeze = np.zeros(len(x))
    own = track + w_u * effort + squeeze_weight * squeeze
    return float(track + w_u * effort.mean() + squeeze_weight * squeeze.mean()), own


def bounded_reward(cost: float, mode: RLMode) -> float:
    """The bounded reward of a step's ``cost`` (module docstring): in (0, 1], 1 at cost 0."""
    r = float(np.exp(-cost / mode.reward_scale))
    if mode.coarse_scale > 0:
        r = (1.0 - mode.coarse_weight) * r + mode.coarse_weight * float(np.exp(-cost / mode.coarse_scale))
    return r


class EnvWrapperFaces:
    """What a wrapper of an environment ``self.env`` forwards unchanged: ``config`` (the current
    episode's scenario), ``dt``, ``max_steps``, ``state()``, ``render()``, ``close()``."""

    env: Any

    @property
    def config(self) -> ScenarioConfig:
        """The scenario of the current episode."""
        return self.env.config

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.env.dt

    @property
    def max_steps(self) -> int:
        """Steps per episode of the current scenario."""
        return self.env.max_steps

    def state(self) -> np.ndarray:
        """(13,) true state of the object (as :meth:`CoopManipEnv.state`)."""
        return self.env.state()

    def render(self) -> Any:
        """The wrapped environment's frame."""
        return self.env.render()

    def close(self) -> None:
        """Close the wrapped environment."""
        self.env.close()


class RLReadyEnv(EnvWrapperFaces, ParallelEnv):
    """The RL-ready environment (module docstring): ``RLReadyEnv(scenario="paper-1", mode=RLMode(),
    render_mode=None, max_cycles=None, **overrides)``; ``overrides`` are :class:`ScenarioConfig`
    fields (``action_mode`` is set to ``"normalized"``; another value is a :class:`ConfigError`).

    ``reset_keys_only=True``: a step's infos keep only the keys the reset's infos have (no
    ``team_reward``, ``TimeLimit.truncated``, ``termination_reason``), for libraries that build
    their info specs at reset (TorchRL).

    ``env.env`` is the plain :class:`CoopManipEnv` underneath (its ``state()``, ``simulator``,
    ``config``); ``layout`` names the observation's slices. Copies (``pickle``, ``deepcopy``)
    continue bit for bit, as the plain env's."""

    metadata: ClassVar[dict[str, Any]] = {**CoopManipEnv.metadata, "name": "coopmanip_rl_v0"}

    def __init__(self, scenario: str | ScenarioConfig = "paper-1", mode: RLMode | None = None, render_mode: str | None = None,
                 max_cycles: int | None = None, reset_keys_only: bool = False, **overrides: Any) -> None:
        mode = RLMode() if mode is None else mode
        if not isinstance(mode, RLMode):
            raise ConfigError(f"mode must be an RLMode, got {type(mode).__name__}")
        if overrides.get("action_mode", "normalized") != "normalized":
            raise ConfigError("the RL-ready mode has bounded actions: action_mode must be 'normalized', "
                              f"got {overrides['action_mode']!r}")
        cfg = make_scenario(scenario, **{**overrides, "action_mode": "normalized"})
        self.mode = mode
        self.env = CoopManipEnv(cfg, render_mode=render_mode, max_cycles=max_cycles)
        self.render_mode = render_mode
        self.possible_agents = list(self.env.possible_agents)
        self.agents: list[str] = []
        n = cfg.n_agents
        self.layout = rl_observation_layout(mode.team_view, n)
        self._nb = [_neighbours(i, n, mode.team_view) for i in range(n)]
        size = self.layout.size
        self.observation_spaces = {a: gymnasium.spaces.Box(-1.0, 1.0, (size,), np.float32) for a in self.possible_agents}
        self.action_spaces = {a: gymnasium.spaces.Box(-1.0, 1.0, (6,), np.float32) for a in self.possible_agents}
        self.state_space = self.env.state_space
        # the grasp an agent knows: the face centre when the scenario places the grasps, else the given ones
        self._grasp_known = (grasp_points_on_faces(n, cfg.side, (0.0, 0.0, -0.5 * cfg.side)) if cfg.grasp_points is None
                             else cfg.grasp_array.copy())
        period = getattr(cfg.trajectory, "period", None)
        self._period = float(period) if isinstance(period, (int, float)) and period > 0 else cfg.duration
        self._scale = np.array([*[cfg.action_scale[0]] * 3, *[cfg.action_scale[1]] * 3])
        self._R_ref = np.eye(3)  # reference attitude of the last observation (the action frame)
        self.reset_keys_only = bool(reset_keys_only)
        self._reset_keys: set[str] = set()
        self._k = 0

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """Box (layout.size,) float32 in [-1, 1]."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """Box (6,) float32 in [-1, 1]: the agent's wrench over ``action_scale`` (reference frame with ``frame="reference"``)."""
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """As :meth:`CoopManipEnv.reset`, with RL-mode observations."""
        obs, infos = self.env.reset(seed=seed, options=options)
        self._k = 0
        self.agents = list(self.possible_agents)
        # no step keys here: SuperSuit merges the next episode's reset infos over the last step's
        self._reset_keys = set(next(iter(infos.values())))
        return self.observe(obs), infos

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        """One step with ``{agent: (6,) in [-1, 1]}``: observations, rewards, terminations, truncations, infos."""
        if not isinstance(actions, dict):
            raise ActionError(f"actions must be a dict {{agent_name: (6,) array}}, got {type(actions).__name__}")
        raw = {a: self.env.check_action(a, u) for a, u in actions.items()}  # names are checked by the plain env's step
        obs, _, terms, truncs, infos = self.env.step(self.to_plain(raw))
        self._k += 1
        agents = self.possible_agents
        info0 = infos[agents[0]]
        produced = np.array([infos[a]["produced"] for a in agents])
        x = self.env.state()
        team, own = step_costs(info0["position_error"], info0["orientation_error"], produced, quat_to_rot(x[3:7]),
                               self.env.config.grasp_array, self.config, self.mode.squeeze_weight)
        terminated = bool(terms[agents[0]])
        truncated = bool(truncs[agents[0]])
        team_r = self._reward(team, terminated)
        rewards = {a: (team_r if self.mode.credit == "team" else self._reward(float(own[i]), terminated))
                   for i, a in enumerate(agents)}
        for a in agents:
            infos[a]["team_reward"] = team_r
            infos[a]["TimeLimit.truncated"] = truncated and not terminated
        if self.reset_keys_only:
            infos = {a: {k: v for k, v in info.items() if k in self._reset_keys} for a, info in infos.items()}
        self.agents = list(self.env.agents)
        return self.observe(obs), rewards, terms, truncs, infos

    def _reward(self, cost: float, terminated: bool) -> float:
        if self.mode.reward == "bounded":
            return bounded_reward(cost, self.mode)
        left = self.max_steps - self._k if terminated else 0
        return -cost * (1 + left)

    def to_plain(self, actions: dict) -> dict:
        """The plain env's (normalized, inertial) actions of RL-mode actions ``{agent: (6,) float64}``:
        rotated by the reference attitude of the last observation (``frame="reference"``) or as they are."""
        if self.mode.frame != "reference":
            return actions
        R = self._R_ref
        return {a: np.concatenate([R @ u[0:3], R @ u[3:6]]) if u.shape == (6,) else u for a, u in actions.items()}

    def observe(self, obs: dict) -> dict:
        """RL-mode observations (float32, in [-1, 1]) from the plain env's observation dict (measurements only)."""
        agents = self.possible_agents
        o = np.stack([obs[a] for a in agents])
        o0 = o[0]
        S = OBS.slices
        self._R_ref = o0[S["R_ref"]].reshape(3, 3).copy()
        err = np.concatenate(tracking_errors(o0[S["p"]], o0[S["R"]].reshape(3, 3), o0[S["v"]], o0[S["w"]], o0[S["p_ref"]],
                                             self._R_ref, o0[S["v_ref"]], o0[S["w_ref"]]))
        Q = self._R_ref.T if self.mode.frame == "reference" else np.eye(3)
        t = float(o0[OBS.slices["t"]][0])
        phi = 2.0 * np.pi * t / self._period
        shared = {"phase": np.array([np.sin(phi), np.cos(phi)]), "progress": np.array([2.0 * t / self.config.duration - 1.0])}
        for j, name in enumerate(("p_err", "sigma_err", "v_err", "w_err")):
            shared[name] = Q @ err[3 * j : 3 * j + 3]
        for name in ("v_ref", "w_ref", "a_ref", "alpha_ref"):
            shared[name] = Q @ o0[S[name]]
        u = o[:, OBS.slices["u"]] / self._scale
        u = np.concatenate([u[:, 0:3] @ Q.T, u[:, 3:6] @ Q.T], axis=1)  # each row Q u_i
        L = self.layout.slices
        out = {}
        for i, a in enumerate(agents):
            row = np.empty(self.layout.size)
            for name, value in shared.items():
                row[L[name]] = value / OBS_SCALES[name]
            row[L["grasp"]] = self._grasp_known[i] / OBS_SCALES["grasp"]
            row[L["u"]] = u[i] / OBS_SCALES["u"]
            for j, nb in enumerate(self._nb[i]):
                row[L[f"u_nb{j + 1}"]] = u[nb] / OBS_SCALES["u"]
            out[a] = np.tanh(row).astype(np.float32)
        return out
