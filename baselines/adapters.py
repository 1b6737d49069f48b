"""Adapters from the PettingZoo environment to stable-baselines3 (SB3).

Two ways to let a learner drive the team, both over ``coopmanip_env.parallel_env(...,
action_mode="normalized")`` (actions in [-1, 1], times ``action_scale``):

- :class:`CentralizedEnv`: one ``gymnasium.Env`` controls every agent. Action (N*6,) float32 in
  [-1, 1] = the agents' normalized actions concatenated in agent order. Observation: the
  features below, float32. Reward: the team reward (plus the optional shaping below).
- :class:`SharedPolicyVecEnv`: a small SB3 ``VecEnv`` (parameter sharing): every agent of every
  copy of the environment is one slot, ``num_envs = n_envs * N``. Slot ``j * N + i`` is agent i
  of copy j; its observation is that agent's features plus a one-hot agent id (N), its action
  the agent's (6,) normalized action, its reward the team reward.

Observation features (:class:`ObservationFeatures`)
---------------------------------------------------
Every feature is computed from the observation alone (never from the simulator's truth).
``fields`` names blocks in order; the shared blocks are read from the agent's observation
(:data:`coopmanip_env.observation.OBS`) and the derived ones are the SPEC 4 tracking errors
computed from it:

| block      | size | meaning                                               |
|------------|------|-------------------------------------------------------|
| t, p, R, v, w, p_ref, R_ref, v_ref, w_ref, a_ref, alpha_ref | as OBS | the shared part of the observation |
| p_err      | 3    | p - p_ref [m]                                         |
| sigma_err  | 3    | MRP of R R_ref^T [-]                                  |
| v_err      | 3    | v - v_ref [m/s]                                       |
| w_err      | 3    | w - R R_ref^T w_ref [rad/s]                           |
| u          | 6 or 6N | the agents' produced wrenches (OBS field ``u``) [N, N m]: centralized, all N agents in order (the shared part appears once); shared policy, the agent's own |

:data:`FULL_FIELDS` is the observation as the environment gives it (the centralized layout is
"one agent's observation without the duplicated shared part plus each agent's ``u``");
:data:`TRACKING_FIELDS` replaces time and absolute positions by the tracking errors (the task
is invariant to the time and to where the eight is, so a policy trained on a short episode
generalises to the whole run); :data:`ERROR_FIELDS` keeps only the errors and the reference's
accelerations (enough for a PD law with feed-forward). Scaling: positions stay in metres,
normalization is left to SB3's ``VecNormalize``.

Reward shaping (:class:`RewardShaping`, default: none)
-----------------------------------------------------
The step's cost is ``-team_reward`` plus an optional sliding-variable term (the measured
``|v~ + k p~|`` and ``|w~ + k sigma~|``, which react to a force at once); the learner's reward is
``-cost`` or ``exp(-cost / scale)``, plus an offset and a termination penalty. The environment's
reward is never positive, so without shaping a learner can prefer losing the object early (a
termination stops the negative rewards); the bounded positive ``exp`` form removes that
incentive. Evaluation never uses the reward (SPEC 7 metrics only).

Domain randomization (:class:`DomainRandomization`, :class:`RandomizedParallelEnv`)
-----------------------------------------------------------------------------------
At each reset a new scenario is drawn with ``coopmanip_env.make_scenario(base, **changes)``
(fault time, agent and magnitude; object mass and inertia; saturation limits; sensor noise) and
a fresh environment built from it; the draws come from the wrapper's own generator, seeded by
``reset(seed=...)``, so a seeded run is reproducible.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

import coopmanip_env
from coopmanip_env.env import CoopManipEnv
from coopmanip_env.observation import OBS
from coopmanip_env.compiled.plant import tracking_errors
from coopmanip_env.scenario import ConfigError, FaultEvent, ScenarioConfig, make_scenario

__all__ = [
    "FULL_FIELDS", "TRACKING_FIELDS", "ERROR_FIELDS", "RL_INTERFACE", "ObservationFeatures", "RewardShaping",
    "DomainRandomization", "FaultRandomization", "RandomizedParallelEnv", "make_parallel_env",
    "CentralizedEnv", "SharedPolicyVecEnv",
]

#: the observation exactly as the environment gives it
FULL_FIELDS = ("t", "p", "R", "v", "w", "p_ref", "R_ref", "v_ref", "w_ref", "a_ref", "alpha_ref", "u")
#: tracking errors instead of time and absolute positions (time- and translation-invariant)
TRACKING_FIELDS = ("p_err", "sigma_err", "v_err", "w_err", "R", "v_ref", "w_ref", "a_ref", "alpha_ref", "u")

#: the smallest useful set: the tracking errors and the reference's feed-forward accelerations
ERROR_FIELDS = ("p_err", "sigma_err", "v_err", "w_err", "a_ref", "alpha_ref")

_DERIVED = {"p_err": 3, "sigma_err": 3, "v_err": 3, "w_err": 3}
_SHARED = tuple(name for name in OBS.slices if name != "u")

#: what an RL policy's interface to the environment is, unless configured otherwise:
#: normalized actions, control period 0.05 s with 5 RK4 sub-steps (physics step 0.01 s, as the
#: scripted controllers'), and an action of 1 = 1 N per force axis, 0.5 N m per torque axis
#: (headroom above the ~0.4 N rms per agent that tracking the paper's eight needs; scenario 3's
#: limits of 0.5 N / 0.5 N m then clip inside the environment).
RL_INTERFACE = {"action_mode": "normalized", "action_scale": (1.0, 0.5), "dt": 0.05, "physics_substeps": 5}


class ObservationFeatures:
    """Map the (N, OBS_DIM) observation array of a step to learner observations (float32).

    ``centralized(obs)`` -> (dim_centralized,); ``per_agent(obs)`` -> (N, dim_agent) (without
    the one-hot id, which :class:`SharedPolicyVecEnv` appends).
    """

    def __init__(self, fields: Sequence[str], n_agents: int) -> None:
        fields = tuple(fields)
        known = set(_SHARED) | set(_DERIVED) | {"u"}
        unknown = [f for f in fields if f not in known]
        if unknown or len(set(fields)) != len(fields) or not fields:
            raise ValueError(f"observation fields must be distinct names among {sorted(known)}; got {list(fields)}")
        self.fields = fields
        self.n_agents = int(n_agents)
        self._derived = any(f in _DERIVED for f in fields)
        self._use_u = "u" in fields
        shared_idx = []
        for f in fields:
            if f in OBS.slices and f != "u":
                sl = OBS.slices[f]
                shared_idx.extend(range(sl.start, sl.stop))
        self._shared_idx = np.array(shared_idx, dtype=np.intp)
        self._order = [f for f in fields if f != "u"]  # shared and derived blocks, in order
        self.shared_dim = sum(OBS.slices[f].stop - OBS.slices[f].start if f in OBS.slices else _DERIVED[f] for f in self._order)
        self.dim_centralized = self.shared_dim + (6 * self.n_agents if self._use_u else 0)
        self.dim_agent = self.shared_dim + (6 if self._use_u else 0)
        self._u = OBS.slices["u"]

    def _shared(self, o: np.ndarray) -> np.ndarray:
        if not self._derived:
            return o[self._shared_idx]
        S = OBS.slices
        pe, se, ve, we = tracking_errors(
            o[S["p"]], o[S["R"]].reshape(3, 3), o[S["v"]], o[S["w"]],
            o[S["p_ref"]], o[S["R_ref"]].reshape(3, 3), o[S["v_ref"]], o[S["w_ref"]],
        )
        derived = {"p_err": pe, "sigma_err": se, "v_err": ve, "w_err": we}
        return np.concatenate([derived[f] if f in derived else o[S[f]] for f in self._order]) if self._order else np.zeros(0)

    def centralized(self, obs: np.ndarray) -> np.ndarray:
        parts = [self._shared(obs[0])]
        if self._use_u:
            parts.append(obs[:, self._u].ravel())
        return np.concatenate(parts).astype(np.float32)

    def per_agent(self, obs: np.ndarray) -> np.ndarray:
        shared = self._shared(obs[0])  # identical in every agent's observation
        out = np.empty((obs.shape[0], self.dim_agent), dtype=np.float32)
        out[:, : self.shared_dim] = shared
        if self._use_u:
            out[:, self.shared_dim :] = obs[:, self._u]
        return out


@dataclass(frozen=True)
class RewardShaping:
    """Reward seen by the learner: the team reward, shaped.

    The cost of a step is ``c = -team_reward + sliding_weight * (|v~ + k p~| / s_v + |w~ + k
    sigma~| / s_w)`` (>= 0), with ``k = sliding_gain`` [1/s] and ``(s_v, s_w) = sliding_scales``
    [m/s, rad/s]; the learner's reward is ``-c`` (``transform="linear"``) or ``exp(-c /
    exp_scale)`` (``"exp"``, in (0, 1]), plus ``offset``, plus ``termination_penalty`` (<= 0)
    at a termination (never at a truncation). Defaults leave the team reward unchanged.

    Why: the environment's reward is <= 0, so losing the object early (a termination ends the
    negative rewards) looks better than staying lost; a learner that cannot track yet then learns
    to lose the object quickly. A positive, bounded reward (``"exp"``) makes every step in the
    episode worth having. The sliding term is the error of the adaptive controllers' sliding
    variable (SPEC 4) from the measured observation: it responds to a force within one step,
    whereas the position error responds only after seconds; driving it to zero drives p~ and
    sigma~ to zero (rate k), so it does not change what tracking means.
    """

    offset: float = 0.0
    termination_penalty: float = 0.0
    sliding_weight: float = 0.0
    sliding_gain: float = 0.5
    sliding_scales: tuple[float, float] = (0.05, 0.05)
    transform: str = "linear"
    exp_scale: float = 1.0

    def __post_init__(self) -> None:
        vals = (self.offset, self.termination_penalty, self.sliding_weight, self.sliding_gain, self.exp_scale)
        scales = np.asarray(self.sliding_scales, dtype=float)
        if (not all(np.isfinite(x) for x in vals) or self.termination_penalty > 0 or self.sliding_weight < 0 or self.sliding_gain < 0
                or self.exp_scale <= 0 or scales.shape != (2,) or np.any(scales <= 0) or self.transform not in ("linear", "exp")):
            raise ValueError(
                "RewardShaping needs finite values, termination_penalty <= 0, sliding_weight >= 0, sliding_gain >= 0, "
                f"exp_scale > 0, two positive sliding_scales and transform 'linear' or 'exp'; got {self}"
            )
        object.__setattr__(self, "sliding_scales", tuple(float(x) for x in scales))

    def __call__(self, reward: float, terminated: bool, obs: np.ndarray | None = None) -> float:
        """Shaped reward from the team reward, the termination flag and one agent's observation."""
        cost = -reward
        if self.sliding_weight > 0 and obs is not None:
            S = OBS.slices
            pe, se, ve, we = tracking_errors(
                obs[S["p"]], obs[S["R"]].reshape(3, 3), obs[S["v"]], obs[S["w"]],
                obs[S["p_ref"]], obs[S["R_ref"]].reshape(3, 3), obs[S["v_ref"]], obs[S["w_ref"]],
            )
            k = self.sliding_gain
            sv = ve + k * pe
            sw = we + k * se
            cost += self.sliding_weight * (float(np.sqrt(sv @ sv)) / self.sliding_scales[0] + float(np.sqrt(sw @ sw)) / self.sliding_scales[1])
        r = -cost if self.transform == "linear" else float(np.exp(-cost / self.exp_scale))
        return r + self.offset + (self.termination_penalty if terminated else 0.0)


# -----------------------------------------------------------------------------------------
# Domain randomization
# -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FaultRandomization:
    """With probability ``probability``, one loss-of-effectiveness fault per episode.

    Time uniform in ``time`` [s] (``None``: the whole episode ``[0, duration]``), agent uniform
    over the team, efficiency uniform in ``efficiency`` on every axis (``per_axis=False``) or
    independently per axis.
    """

    probability: float = 0.5
    time: tuple[float, float] | None = None
    efficiency: tuple[float, float] = (0.3, 1.0)
    per_axis: bool = False

    def __post_init__(self) -> None:
        lo, hi = self.efficiency
        if not (0 <= self.probability <= 1) or not (0 < lo <= hi <= 1):
            raise ValueError(f"FaultRandomization: probability in [0, 1] and 0 < efficiency lo <= hi <= 1 expected, got {self}")
        if self.time is not None and not (0 <= self.time[0] <= self.time[1]):
            raise ValueError(f"FaultRandomization.time must be (lo, hi) with 0 <= lo <= hi, got {self.time}")


@dataclass(frozen=True)
class DomainRandomization:
    """What to redraw at each reset; ``None`` leaves the base scenario's value.

    fault: a :class:`FaultRandomization` (added to the base scenario's faults).
    mass: (lo, hi) scale factor of the object's mass; the inertia about the centre of mass is
        scaled with it (a homogeneous change of density), times ``inertia`` if given.
    inertia: (lo, hi) extra scale factor of the inertia about the centre of mass.
    saturation: (lo, hi) per-axis force and torque limit [N, N m], the same for every agent, with
        probability ``saturation_probability`` (otherwise the base scenario's).
    noise: (lo, hi) scale factor of the sensor noise std.
    """

    fault: FaultRandomization | None = None
    mass: tuple[float, float] | None = None
    inertia: tuple[float, float] | None = None
    saturation: tuple[float, float] | None = None
    saturation_probability: float = 0.5
    noise: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("mass", "inertia", "saturation", "noise"):
            r = getattr(self, name)
            if r is not None and not (len(r) == 2 and 0 <= r[0] <= r[1] and np.isfinite(r[1])):
                raise ValueError(f"DomainRandomization.{name} must be (lo, hi) with 0 <= lo <= hi, got {r!r}")
        for name in ("mass", "inertia", "saturation"):
            r = getattr(self, name)
            if r is not None and r[0] <= 0:
                raise ValueError(f"DomainRandomization.{name} must be positive, got {r!r}")

    @property
    def active(self) -> bool:
        return any(getattr(self, f.name) is not None for f in dataclasses.fields(self) if f.name != "saturation_probability")

    def sample(self, base: ScenarioConfig, rng: np.random.Generator) -> dict:
        """The field changes of one draw (for ``make_scenario(base, **changes)``)."""
        changes: dict[str, Any] = {}
        if self.fault is not None and rng.random() < self.fault.probability:
            t_lo, t_hi = self.fault.time if self.fault.time is not None else (0.0, base.duration)
            lo, hi = self.fault.efficiency
            eff = rng.uniform(lo, hi, 6) if self.fault.per_axis else float(rng.uniform(lo, hi))
            ev = FaultEvent(float(rng.uniform(t_lo, t_hi)), int(rng.integers(base.n_agents)), eff if np.ndim(eff) == 0 else tuple(eff))
            changes["faults"] = tuple(base.faults) + (ev,)
        scale_m = float(rng.uniform(*self.mass)) if self.mass is not None else 1.0
        scale_i = scale_m * (float(rng.uniform(*self.inertia)) if self.inertia is not None else 1.0)
        if self.mass is not None:
            changes["mass"] = base.mass * scale_m
        if self.mass is not None or self.inertia is not None:
            changes["inertia_com"] = tuple(map(tuple, np.asarray(base.inertia_com, dtype=float) * scale_i))
        if self.saturation is not None and rng.random() < self.saturation_probability:
            lim = float(rng.uniform(*self.saturation))
            changes["force_limit"] = lim
            changes["torque_limit"] = lim
        if self.noise is not None:
            changes["sensor_noise_std"] = tuple(float(x) for x in base.noise_std * rng.uniform(*self.noise))
        return changes

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> "DomainRandomization | None":
        if not d:
            return None
        d = dict(d)
        if d.get("fault") is not None:
            d["fault"] = FaultRandomization(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["fault"].items()})
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


class RandomizedParallelEnv:
    """A parallel environment whose scenario is redrawn at every reset (PettingZoo parallel API).

    ``reset(seed)`` seeds the wrapper's generator; each reset then draws the changes, builds a
    fresh :class:`CoopManipEnv` and resets it with a seed drawn from the same generator. The
    current scenario is ``self.config`` (``self.last_changes`` the draw).
    """

    metadata = CoopManipEnv.metadata

    def __init__(self, base: ScenarioConfig, randomization: DomainRandomization, render_mode: str | None = None) -> None:
        self.base = base
        self.randomization = randomization
        self.render_mode = render_mode
        self.env = CoopManipEnv(base, render_mode=render_mode)
        self.possible_agents = list(self.env.possible_agents)
        self.last_changes: dict = {}
        self._np_random, _ = seeding.np_random(None)

    @property
    def config(self) -> ScenarioConfig:
        return self.env.config

    @property
    def agents(self) -> list[str]:
        return self.env.agents

    @property
    def dt(self) -> float:
        return self.env.dt

    @property
    def max_steps(self) -> int:
        return self.env.max_steps

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.env.observation_space(agent)

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.env.action_space(agent)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        for _ in range(100):
            changes = self.randomization.sample(self.base, self._np_random)
            try:
                cfg = make_scenario(self.base, **changes)
                break
            except ConfigError:  # e.g. an inconsistent inertia: draw again
                continue
        else:  # pragma: no cover - only with absurd ranges
            raise ConfigError(f"DomainRandomization {self.randomization} produced no valid scenario in 100 draws")
        self.last_changes = changes
        self.env.close()
        self.env = CoopManipEnv(cfg, render_mode=self.render_mode)
        return self.env.reset(seed=int(self._np_random.integers(2**31 - 1)), options=options)

    def step(self, actions: dict) -> tuple:
        return self.env.step(actions)

    def state(self) -> np.ndarray:
        return self.env.state()

    def render(self) -> Any:
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def make_parallel_env(
    scenario: str | ScenarioConfig = "paper-1",
    randomization: DomainRandomization | None = None,
    render_mode: str | None = None,
    **overrides: Any,
) -> CoopManipEnv | RandomizedParallelEnv:
    """``coopmanip_env.parallel_env(scenario, action_mode="normalized", **overrides)``, randomized if asked."""
    if overrides.get("action_mode", "normalized") != "normalized":
        raise ValueError("the RL adapters need action_mode='normalized' (actions in [-1, 1])")
    overrides["action_mode"] = "normalized"
    if randomization is not None and randomization.active:
        return RandomizedParallelEnv(make_scenario(scenario, **overrides), randomization, render_mode=render_mode)
    return coopmanip_env.parallel_env(scenario, render_mode=render_mode, **overrides)


def _small_info(info: dict) -> dict:
    out = {k: info[k] for k in ("t", "position_error", "orientation_error") if k in info}
    if "termination_reason" in info:
        out["termination_reason"] = info["termination_reason"]
    return out


# -----------------------------------------------------------------------------------------
# Centralized single-agent environment
# -----------------------------------------------------------------------------------------
class CentralizedEnv(gymnasium.Env):
    """One learner controls all N agents (``gymnasium.Env``).

    | Property          | Value                                                                   |
    |-------------------|-------------------------------------------------------------------------|
    | Action            | (N*6,) float32 in [-1, 1]: agent 0's [f; t] normalized, then agent 1's ... |
    | Observation       | (D,) float32: :class:`ObservationFeatures` ``fields`` (module docstring)  |
    | Reward            | the team reward of the step, shaped by ``shaping`` (default: unchanged) |
    | Termination       | the environment's (object lost, divergence)                             |
    | Truncation        | the environment's time limit (``duration``)                             |

    ``CentralizedEnv(scenario="paper-1", fields=FULL_FIELDS, randomization=None, shaping=None,
    render_mode=None, **overrides)``; ``overrides`` are scenario fields, applied on top of
    :data:`RL_INTERFACE` (``action_mode`` is forced to ``"normalized"``). ``info`` carries ``t``,
    ``position_error``, ``orientation_error`` and, at a termination, ``termination_reason``.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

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
        self.penv = make_parallel_env(scenario, randomization, render_mode=render_mode, **{**RL_INTERFACE, **overrides})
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
        return self.penv.config

    def _obs(self, obs: dict) -> np.ndarray:
        return self.features.centralized(np.stack([obs[a] for a in self.agent_names]))

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        obs, infos = self.penv.reset(seed=seed, options=options)
        return self._obs(obs), _small_info(infos[self.agent_names[0]])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.asarray(action, dtype=np.float64).reshape(self.n_agents, 6)
        obs, rewards, terms, truncs, infos = self.penv.step({name: a[i] for i, name in enumerate(self.agent_names)})
        first = self.agent_names[0]
        terminated = bool(terms[first])
        truncated = bool(truncs[first])
        reward = self.shaping(float(rewards[first]), terminated, obs[first])
        return self._obs(obs), reward, terminated, truncated, _small_info(infos[first])

    def render(self) -> Any:
        return self.penv.render() if self.render_mode is not None else None

    def close(self) -> None:
        self.penv.close()


# -----------------------------------------------------------------------------------------
# Parameter-sharing vectorized environment
# -----------------------------------------------------------------------------------------
class SharedPolicyVecEnv(VecEnv):
    """Parameter sharing for SB3: every agent of ``n_envs`` copies of the environment is a slot.

    ``num_envs = n_envs * N``; slot ``j * N + i`` is agent i of copy j. Observation (D + N,)
    float32: agent i's :class:`ObservationFeatures` (``fields``, its own ``u``) then a one-hot
    id; action (6,) float32 in [-1, 1]; reward: the team reward (shaped by ``shaping``), the
    same for the N slots of a copy; a copy's slots are done together. At an episode end each
    slot's info holds ``terminal_observation`` (its last observation) and
    ``TimeLimit.truncated`` (True for the time limit, False for a termination), and the copy is
    reset automatically (the returned observation is the new episode's first).

    Seeding: ``seed(s)`` (what ``PPO(..., seed=s)`` calls) makes copy j reset with seed
    ``s + j`` at the next :meth:`reset`; the constructor's ``seed`` does the same. Later resets
    continue each copy's stream.

    ``get_attr``/``set_attr``/``env_method`` act on the copy that owns each slot (one copy serves
    N slots: ``env_method`` is called once per distinct copy and its result repeated for that
    copy's slots; ``set_attr`` sets it on the copy).
    """

    def __init__(
        self,
        scenario: str | ScenarioConfig = "paper-1",
        n_envs: int = 1,
        seed: int | None = None,
        fields: Sequence[str] = FULL_FIELDS,
        randomization: DomainRandomization | None = None,
        shaping: RewardShaping | None = None,
        **overrides: Any,
    ) -> None:
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        overrides = {**RL_INTERFACE, **overrides}
        self.envs = [make_parallel_env(scenario, randomization, **overrides) for _ in range(int(n_envs))]
        self.n_copies = int(n_envs)
        self.agent_names = list(self.envs[0].possible_agents)
        self.n_agents = len(self.agent_names)
        self.features = ObservationFeatures(fields, self.n_agents)
        self.shaping = shaping if shaping is not None else RewardShaping()
        self.render_mode = None
        n_slots = self.n_copies * self.n_agents
        obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.features.dim_agent + self.n_agents,), np.float32)
        act_space = gymnasium.spaces.Box(-1.0, 1.0, (6,), np.float32)
        super().__init__(n_slots, obs_space, act_space)
        self._onehot = np.eye(self.n_agents, dtype=np.float32)
        self._copy_seeds: list[int | None] = [None] * self.n_copies
        self._actions: np.ndarray | None = None
        if seed is not None:
            self.seed(seed)

    @property
    def dt(self) -> float:
        return self.envs[0].dt

    # -- helpers ------------------------------------------------------------------------------
    def _slot_obs(self, obs: dict) -> np.ndarray:
        feats = self.features.per_agent(np.stack([obs[a] for a in self.agent_names]))
        return np.concatenate([feats, self._onehot], axis=1)

    def _copies(self, indices: VecEnvIndices) -> list[int]:
        return [i // self.n_agents for i in self._get_indices(indices)]

    # -- VecEnv API ---------------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._copy_seeds = [int(seed) + j for j in range(self.n_copies)]
        return [self._copy_seeds[i // self.n_agents] for i in range(self.num_envs)]

    def reset(self) -> VecEnvObs:
        N = self.n_agents
        out = np.empty((self.num_envs,) + self.observation_space.shape, dtype=np.float32)
        for j, env in enumerate(self.envs):
            opts = self._options[j * N] if self._options[j * N] else None
            obs, infos = env.reset(seed=self._copy_seeds[j], options=opts)
            out[j * N : (j + 1) * N] = self._slot_obs(obs)
            for i, a in enumerate(self.agent_names):
                self.reset_infos[j * N + i] = _small_info(infos[a])
        self._copy_seeds = [None] * self.n_copies
        self._reset_seeds()
        self._reset_options()
        return out

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 6)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        N = self.n_agents
        obs_out = np.empty((self.num_envs,) + self.observation_space.shape, dtype=np.float32)
        rews = np.empty(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        for j, env in enumerate(self.envs):
            a = self._actions[j * N : (j + 1) * N]
            obs, rewards, terms, truncs, pinfos = env.step({name: a[i] for i, name in enumerate(self.agent_names)})
            first = self.agent_names[0]
            terminated = bool(terms[first])
            truncated = bool(truncs[first])
            r = self.shaping(float(rewards[first]), terminated, obs[first])
            slot_obs = self._slot_obs(obs)
            done = terminated or truncated
            for i, name in enumerate(self.agent_names):
                k = j * N + i
                rews[k] = r
                dones[k] = done
                infos[k] = _small_info(pinfos[name])
                infos[k]["TimeLimit.truncated"] = truncated and not terminated
                if done:
                    infos[k]["terminal_observation"] = slot_obs[i].copy()
            if done:
                obs, rinfos = env.reset()
                slot_obs = self._slot_obs(obs)
                for i, name in enumerate(self.agent_names):
                    self.reset_infos[j * N + i] = _small_info(rinfos[name])
            obs_out[j * N : (j + 1) * N] = slot_obs
        self._actions = None
        return obs_out, rews, dones, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.envs[j], attr_name) for j in self._copies(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for j in sorted(set(self._copies(indices))):
            setattr(self.envs[j], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        results: dict[int, Any] = {}
        copies = self._copies(indices)
        for j in copies:
            if j not in results:
                results[j] = getattr(self.envs[j], method_name)(*method_args, **method_kwargs)
        return [results[j] for j in copies]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
