"""What a learner sees and is rewarded with: observation features and reward shaping (no SB3 here).

Both act on arrays of observations so that one code path serves a single environment (B = 1) and
a batch of B copies (:class:`baselines.rl.vec_env.CoopManipVecEnv`): the figures are the same bit
for bit whichever face computed them.

Observation features (:class:`ObservationFeatures`)
---------------------------------------------------
Every feature is computed from the observation alone (never from the simulator's truth).
``fields`` names blocks in order; the shared blocks are read from the agent's observation
(:data:`coopmanip_env.observation.OBS`) and the derived ones are the tracking errors of docs/mathematics.md section 4.1
computed from it:

| block      | size | meaning                                               |
|------------|------|-------------------------------------------------------|
| t, p, R, v, w, p_ref, R_ref, v_ref, w_ref, a_ref, alpha_ref | as OBS | the shared part of the observation |
| p_err      | 3    | p - p_ref [m]                                         |
| sigma_err  | 3    | MRP of R R_ref^T [-]                                  |
| v_err      | 3    | v - v_ref [m/s]                                       |
| w_err      | 3    | w - R R_ref^T w_ref [rad/s]                           |
| u          | 6 or 6N | the agents' produced wrenches (OBS field ``u``) [N, N m] (below) |

``u`` is, in the centralized layout, every agent's in order (the shared part appears once); in
the parameter-shared layout, the agent's own.

:data:`FULL_FIELDS` is the observation as the environment gives it (the centralized layout is
"one agent's observation without the duplicated shared part plus each agent's ``u``");
:data:`TRACKING_FIELDS` replaces time and absolute positions by the tracking errors (the task
is invariant to the time and to where the eight is, so a policy trained on a short episode
generalises to the whole run); :data:`ERROR_FIELDS` keeps only the errors and the reference's
accelerations (enough for a PD law with feed-forward). Scaling: positions stay in metres,
normalization is left to SB3's ``VecNormalize``.

Two layouts (``mode``): ``"centralized"``, one row per team (``dim_centralized``), and
``"shared"`` (parameter sharing), one row per agent: its features (``dim_agent``) then a one-hot
agent id (N), ``dim_agent + N`` in all (:meth:`ObservationFeatures.learner`).

Reward shaping (:class:`RewardShaping`, default: none)
-----------------------------------------------------
The step's cost is ``-team_reward`` plus an optional sliding-variable term (the measured
``|v~ + k p~|`` and ``|w~ + k sigma~|``, which react to a force at once); the learner's reward is
``-cost`` or ``exp(-cost / scale)``, plus an offset and a termination penalty. The environment's
reward is never positive, so without shaping a learner can prefer losing the object early (a
termination stops the negative rewards); the bounded positive ``exp`` form removes that
incentive. Evaluation never uses the reward (only the metrics of docs/mathematics.md section 7.4).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from coopmanip_env.compiled.plant import tracking_errors
from coopmanip_env.observation import OBS

__all__ = [
    "FULL_FIELDS", "TRACKING_FIELDS", "ERROR_FIELDS", "RL_INTERFACE", "MODES", "ObservationFeatures", "RewardShaping",
    "team_errors",
]

#: the observation exactly as the environment gives it
FULL_FIELDS = ("t", "p", "R", "v", "w", "p_ref", "R_ref", "v_ref", "w_ref", "a_ref", "alpha_ref", "u")
#: tracking errors instead of time and absolute positions (time- and translation-invariant)
TRACKING_FIELDS = ("p_err", "sigma_err", "v_err", "w_err", "R", "v_ref", "w_ref", "a_ref", "alpha_ref", "u")
#: the smallest useful set: the tracking errors and the reference's feed-forward accelerations
ERROR_FIELDS = ("p_err", "sigma_err", "v_err", "w_err", "a_ref", "alpha_ref")
#: named field sets (``coopmanip train --fields full|tracking|error``)
NAMED_FIELDS = {"full": FULL_FIELDS, "tracking": TRACKING_FIELDS, "error": ERROR_FIELDS}

#: how a learner drives the team: one joint action per team, or one slot per agent (parameter sharing)
MODES = ("centralized", "shared")

#: what an RL policy's interface to the environment is, unless configured otherwise:
#: normalized actions, control period 0.05 s with 5 RK4 sub-steps (physics step 0.01 s, as the
#: scripted controllers'), and an action of 1 = 1 N per force axis, 0.5 N m per torque axis
#: (headroom above the ~0.4 N rms per agent that tracking the paper's eight needs; scenario 3's
#: limits of 0.5 N / 0.5 N m then clip inside the environment).
RL_INTERFACE = {"action_mode": "normalized", "action_scale": (1.0, 0.5), "dt": 0.05, "physics_substeps": 5}

_DERIVED = ("p_err", "sigma_err", "v_err", "w_err")  # the 12 tracking errors, in this order, 3 each
_SHARED = tuple(name for name in OBS.slices if name != "u")
_S = OBS.slices


def team_errors(obs: np.ndarray) -> np.ndarray:
    """(B, 12) float64 tracking errors [p~, sigma~, v~, w~] (docs/mathematics.md section 4.1) of each team's observation.

    ``obs`` is (B, N, OBS_DIM); agent 0's row is read (the shared part of the observation is the
    same in every agent's row). One compiled :func:`coopmanip_env.compiled.plant.tracking_errors`
    call per team, so a batch gives exactly the single environment's numbers.
    """
    B = obs.shape[0]
    o = obs[:, 0]
    p, v, w = o[:, _S["p"]], o[:, _S["v"]], o[:, _S["w"]]
    p_ref, v_ref, w_ref = o[:, _S["p_ref"]], o[:, _S["v_ref"]], o[:, _S["w_ref"]]
    R, R_ref = o[:, _S["R"]].reshape(B, 3, 3), o[:, _S["R_ref"]].reshape(B, 3, 3)
    out = np.empty((B, 12))
    for b in range(B):  # the views are taken once; the call per team is the compiled function's dispatch
        out[b, 0:3], out[b, 3:6], out[b, 6:9], out[b, 9:12] = tracking_errors(p[b], R[b], v[b], w[b], p_ref[b], R_ref[b],
                                                                              v_ref[b], w_ref[b])
    return out


class ObservationFeatures:
    """Map observation arrays to learner observations (float32).

    ``ObservationFeatures(fields, n_agents)``; ``obs`` arguments are (B, N, OBS_DIM) float64 (a
    batch of B teams; a single step's (N, OBS_DIM) array is accepted by :meth:`centralized` and
    :meth:`per_agent`). ``errors`` is :func:`team_errors` of ``obs`` when the caller has it
    already (it is computed otherwise, and only if a derived field is asked for).

    - :meth:`centralized_batch` -> (B, dim_centralized);
    - :meth:`per_agent_batch` -> (B, N, dim_agent) (without the one-hot id);
    - :meth:`learner` -> the rows a learner sees for ``mode`` (:data:`MODES`): (B, dim_centralized)
      or (B * N, dim_agent + N) with the one-hot id of the agent appended.
    """

    def __init__(self, fields: Sequence[str], n_agents: int) -> None:
        fields = tuple(fields)
        known = set(_SHARED) | set(_DERIVED) | {"u"}
        unknown = [f for f in fields if f not in known]
        if unknown or len(set(fields)) != len(fields) or not fields:
            raise ValueError(f"observation fields must be distinct names among {sorted(known)}; got {list(fields)}")
        if isinstance(n_agents, bool) or not isinstance(n_agents, (int, np.integer)) or n_agents < 1:
            raise ValueError(f"n_agents must be a positive integer, got {n_agents!r}")
        self.fields = fields
        self.n_agents = int(n_agents)
        self.needs_errors = any(f in _DERIVED for f in fields)
        self._use_u = "u" in fields
        # each shared or derived block: (source, start, stop) with source "obs" (OBS indices) or "err" (team_errors columns)
        self._blocks: list[tuple[str, int, int]] = []
        for f in fields:
            if f in _DERIVED:
                j = _DERIVED.index(f)
                self._blocks.append(("err", 3 * j, 3 * j + 3))
            elif f != "u":
                self._blocks.append(("obs", _S[f].start, _S[f].stop))
        self.shared_dim = sum(stop - start for _, start, stop in self._blocks)
        self.dim_centralized = self.shared_dim + (6 * self.n_agents if self._use_u else 0)
        self.dim_agent = self.shared_dim + (6 if self._use_u else 0)
        self._onehot = np.eye(self.n_agents, dtype=np.float32)

    def dim(self, mode: str) -> int:
        """Length of a learner's observation row in ``mode``."""
        return self.dim_centralized if _mode(mode) == "centralized" else self.dim_agent + self.n_agents

    def _shared(self, obs: np.ndarray, errors: np.ndarray | None, out: np.ndarray) -> None:
        err = team_errors(obs) if self.needs_errors and errors is None else errors
        col = 0
        for source, start, stop in self._blocks:
            width = stop - start
            out[:, col : col + width] = err[:, start:stop] if source == "err" else obs[:, 0, start:stop]  # type: ignore[index]
            col += width

    def centralized_batch(self, obs: np.ndarray, errors: np.ndarray | None = None) -> np.ndarray:
        """(B, dim_centralized) float32: the shared blocks once, then every agent's ``u`` in order."""
        out = np.empty((obs.shape[0], self.dim_centralized), dtype=np.float32)
        self._shared(obs, errors, out)
        if self._use_u:
            out[:, self.shared_dim :] = obs[:, :, _S["u"]].reshape(obs.shape[0], 6 * self.n_agents)
        return out

    def per_agent_batch(self, obs: np.ndarray, errors: np.ndarray | None = None) -> np.ndarray:
        """(B, N, dim_agent) float32: the shared blocks, then the agent's own ``u``."""
        B = obs.shape[0]
        shared = np.empty((B, self.shared_dim), dtype=np.float32)
        self._shared(obs, errors, shared)
        out = np.empty((B, self.n_agents, self.dim_agent), dtype=np.float32)
        out[:, :, : self.shared_dim] = shared[:, None, :]
        if self._use_u:
            out[:, :, self.shared_dim :] = obs[:, :, _S["u"]]
        return out

    def learner(self, mode: str, obs: np.ndarray, errors: np.ndarray | None = None) -> np.ndarray:
        """The learner's rows for ``mode``: (B, dim_centralized), or (B * N, dim_agent + N) (one-hot id last)."""
        if _mode(mode) == "centralized":
            return self.centralized_batch(obs, errors)
        B, N = obs.shape[0], self.n_agents
        out = np.empty((B, N, self.dim_agent + N), dtype=np.float32)
        out[:, :, : self.dim_agent] = self.per_agent_batch(obs, errors)
        out[:, :, self.dim_agent :] = self._onehot
        return out.reshape(B * N, self.dim_agent + N)

    def centralized(self, obs: np.ndarray) -> np.ndarray:
        """(dim_centralized,) float32 of one step's (N, OBS_DIM) observations."""
        return self.centralized_batch(obs[None])[0]

    def per_agent(self, obs: np.ndarray) -> np.ndarray:
        """(N, dim_agent) float32 of one step's (N, OBS_DIM) observations (no one-hot id)."""
        return self.per_agent_batch(obs[None])[0]


def _mode(mode: str) -> str:
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    return mode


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
    variable (docs/mathematics.md section 6.1) from the measured observation: it responds to a force within one step,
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
        if (not all(np.isfinite(x) for x in vals) or self.termination_penalty > 0 or self.sliding_weight < 0
                or self.sliding_gain < 0 or self.exp_scale <= 0 or scales.shape != (2,) or np.any(scales <= 0)
                or self.transform not in ("linear", "exp")):
            raise ValueError(
                "RewardShaping needs finite values, termination_penalty <= 0, sliding_weight >= 0, sliding_gain >= 0, "
                f"exp_scale > 0, two positive sliding_scales and transform 'linear' or 'exp'; got {self}"
            )
        object.__setattr__(self, "sliding_scales", tuple(float(x) for x in scales))

    @property
    def needs_errors(self) -> bool:
        """Whether :meth:`batch` reads the tracking errors."""
        return self.sliding_weight > 0

    def batch(self, rewards: np.ndarray, terminated: np.ndarray, errors: np.ndarray | None = None) -> np.ndarray:
        """(B,) float64 shaped rewards from the team rewards (B,), the termination flags (B,) and
        :func:`team_errors` (B, 12) of the observations after the step (needed if ``needs_errors``)."""
        cost = -np.asarray(rewards, dtype=np.float64)
        if self.sliding_weight > 0:
            if errors is None:
                raise ValueError("RewardShaping with sliding_weight > 0 needs the tracking errors (team_errors(obs))")
            k = self.sliding_gain
            sv = errors[:, 6:9] + k * errors[:, 0:3]
            sw = errors[:, 9:12] + k * errors[:, 3:6]
            nv = np.sqrt(sv[:, 0] * sv[:, 0] + sv[:, 1] * sv[:, 1] + sv[:, 2] * sv[:, 2])
            nw = np.sqrt(sw[:, 0] * sw[:, 0] + sw[:, 1] * sw[:, 1] + sw[:, 2] * sw[:, 2])
            cost = cost + self.sliding_weight * (nv / self.sliding_scales[0] + nw / self.sliding_scales[1])
        r = -cost if self.transform == "linear" else np.exp(-cost / self.exp_scale)
        return r + self.offset + np.where(terminated, self.termination_penalty, 0.0)

    def __call__(self, reward: float, terminated: bool, obs: np.ndarray | None = None) -> float:
        """Shaped reward of one step from the team reward, the termination flag and one agent's
        observation (OBS_DIM,) (needed if ``needs_errors``)."""
        errors = team_errors(np.asarray(obs, dtype=np.float64)[None, None]) if self.needs_errors and obs is not None else None
        if self.needs_errors and errors is None:
            raise ValueError("RewardShaping with sliding_weight > 0 needs the agent's observation")
        return float(self.batch(np.array([reward]), np.array([terminated]), errors)[0])
