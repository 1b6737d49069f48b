"""The distributed indirect adaptive controller (SPEC 5; the source paper's Section IV).

Structure, as in the paper:

- one :class:`IndirectAgent` per robot, holding its adaptive observer state ``xi_i`` and its
  estimates ``theta^_i`` (object inertia, natural adaptation kept physically consistent),
  ``lambda^_i`` (efficiencies) and ``rho^_i`` (efficiencies times grasp offset);
- a :class:`Leader` that collects every ``xi_i`` and broadcasts ``xi = sum_i xi_i``; each agent
  forms ``xi~ = xi - xdot`` from that message and its own measurement.

Agent i, at each control step k (period dt), from its own observation:

1. *Update* (forward Euler over [t_{k-1}, t_k]) with the wrench its actuator actually produced
   over that period, ``u_i`` (the saturated command before efficiency, read from its own
   observation: this is what makes the adaptation immune to wind-up):

       M(theta^_i) xi_i_dot = Hbar(R, lambda^_i, rho^_i) u_i - C(theta^_i) xi_i - K_obs (xi_i - alpha_i xdot)
       theta^_i_dot  = Proj_Theta{ +gamma_i g(theta^_i)^-1 Y(x, xdot, xi_i_dot, xi_i)^T xi~ }   (geodesic step)
       lambda^_i_dot = Proj_Lambda{ -T_i diag(u_i) xi~ }
       rho^_i_dot    = Proj_R{ -Upsilon_i Y_rho(R, u_i)^T xi~ }

   (measurements and ``xi~`` of time t_{k-1}; the leader's message of step k-1).
   The observer is a stiff linear ODE in xi_i when ``M(theta^_i)`` is nearly singular (an
   estimate near the edge of the consistent set, e.g. under very large adaptation gains), and
   forward Euler is then unstable (xi_i grows by a factor ~dt |M^-1 K_obs| per step until it
   overflows). So the step is forward Euler while ``dt ||M^-1 (C + K_obs)||_inf <=``
   :data:`MAX_EXPLICIT_OBSERVER_STEP` (every ordinary run: ~0.15 with the default gains, so
   this is the scheme in use), and otherwise linearly implicit Euler in xi_i with the
   coefficients of t_{k-1}: ``(M + dt (C + K_obs)) xi_i_dot = Hbar u_i - C xi_i - K_obs (xi_i - alpha_i xdot)``
   (:func:`observer_step_rate`), stable for any dt. Both are first order.
2. *Message* ``xi_i(t_k)`` to the leader, which broadcasts the sum.
3. *Command* ``u_i_cmd = Hbar^-1 [C xi_i + K_obs(xi_i - alpha_i xdot) + M alpha_i xddot_cmd - M N_i z_i]``
   with ``z_i = xi_i - alpha_i xdot_cmd``.

The compiled kernels :func:`indirect_update` and :func:`indirect_command` are the whole law for
one agent; the classes only hold the arrays and pass messages.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from controllers.adaptation import box_step_diag, natural_velocity, project_box_diag, project_theta, theta_step
from controllers.base import Prior, ScriptedPolicy
from controllers.signals import command_signals, unpack_observation
from coopmanip_env._jit import njit
from coopmanip_env.actuation import Hbar, Hbar_solve, Y_rho, rho_from
from coopmanip_env.dynamics import coriolis_matrix, mass_matrix, regressor
from coopmanip_env.so3 import lu_factor_into, lu_solve_into, mtv, mv, solve_small

# ---- layout of an agent's state vector s (31,) -------------------------------------------
XI = slice(0, 6)
THETA = slice(6, 16)
LAM = slice(16, 22)
RHO = slice(22, 31)
STATE_DIM = 31
#: the adapted part s[6:31] = [theta, lambda, rho], which the bounds describe
EST = slice(6, 31)

# ---- layout of the packed gains g (G,) ------------------------------------------------------
G_ALPHA, G_KP, G_KS, G_GAMMA = 0, 1, 2, 3
G_KOBS = slice(4, 10)
G_N = slice(10, 16)
G_T = slice(16, 22)
G_UPS = slice(22, 31)
GAINS_DIM = 31


@dataclass(frozen=True)
class IndirectGains:
    """Gains of the indirect controller (the same for every agent unless given per agent).

    k_p [1/s], k_s [1/s]: pose error gains (K_p = k_p I3, K_sigma = k_s I3, SPEC 4).
    k_obs: observer gain K_obs, 6 diagonal entries [N s/m x3, N m s x3] (or a scalar).
    n_gain: N_i, 6 diagonal entries [1/s] (or a scalar): rate of z_i_dot = -N_i z_i.
    gamma: natural adaptation gain of theta^.
    t_gain: T_i, 6 diagonal entries (or scalar): adaptation gain of lambda^.
    upsilon: Upsilon_i, 9 diagonal entries (or scalar): adaptation gain of rho^.
    lambda_eps, rho_eps: boundary layers of the projections of lambda^ and rho^.
    """

    k_p: float = 0.5
    k_s: float = 0.5
    k_obs: Any = (200.0, 200.0, 200.0, 80.0, 80.0, 80.0)
    n_gain: Any = 2.0
    gamma: float = 10.0
    t_gain: Any = 0.5
    upsilon: Any = 0.1
    lambda_eps: float = 0.02
    rho_eps: float = 0.02

    def __post_init__(self) -> None:
        for name in ("k_p", "k_s", "gamma", "lambda_eps", "rho_eps"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"IndirectGains.{name} must be positive, got {v!r}")
        for name, size in (("k_obs", 6), ("n_gain", 6), ("t_gain", 6), ("upsilon", 9)):
            arr = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (size,)) if np.ndim(getattr(self, name)) == 0 else np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (size,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ValueError(f"IndirectGains.{name} must be a positive scalar or {size} positive values, got {getattr(self, name)!r}")

    def packed(self, alpha: float) -> np.ndarray:
        g = np.empty(GAINS_DIM)
        g[G_ALPHA] = alpha
        g[G_KP] = self.k_p
        g[G_KS] = self.k_s
        g[G_GAMMA] = self.gamma
        g[G_KOBS] = self.k_obs
        g[G_N] = self.n_gain
        g[G_T] = self.t_gain
        g[G_UPS] = self.upsilon
        return g


# ---------------------------------------------------------------------------------------------
# The law of one agent (compiled)
# ---------------------------------------------------------------------------------------------
@njit
def observer_rate(s: np.ndarray, R: np.ndarray, v: np.ndarray, w: np.ndarray, xdot: np.ndarray, u: np.ndarray, g: np.ndarray) -> np.ndarray:
    """xi_i_dot (6,) of the adaptive observer (6)-(7) for the produced wrench u (6,)."""
    theta = s[THETA]
    xi = s[XI]
    M = mass_matrix(R, theta)
    C = coriolis_matrix(R, v, w, theta)
    rhs = mv(Hbar(R, s[LAM], s[RHO]), u) - mv(C, xi) - g[G_KOBS] * (xi - g[G_ALPHA] * xdot)
    return solve_small(M, rhs)


#: Largest ``dt ||M(theta^)^-1 (C + K_obs)||_inf`` for which the observer takes a forward Euler
#: step; above it the step is linearly implicit (see the module docstring).
MAX_EXPLICIT_OBSERVER_STEP = 1.0


@njit
def observer_step_rate(
    s: np.ndarray, R: np.ndarray, v: np.ndarray, w: np.ndarray, xdot: np.ndarray, u: np.ndarray, g: np.ndarray, dt: float,
) -> np.ndarray:
    """The rate (6,) by which xi_i is advanced over one period dt: ``xi_i <- xi_i + dt * rate``.

    :func:`observer_rate` (forward Euler) unless the observer is stiff for this dt
    (``dt ||M^-1 (C + K_obs)||_inf > MAX_EXPLICIT_OBSERVER_STEP``); then the linearly implicit
    Euler rate ``(M + dt (C + K_obs))^-1 (Hbar u - C xi - K_obs (xi - alpha xdot))``.
    """
    theta = s[THETA]
    xi = s[XI]
    M = mass_matrix(R, theta)
    C = coriolis_matrix(R, v, w, theta)
    rhs = mv(Hbar(R, s[LAM], s[RHO]), u) - mv(C, xi) - g[G_KOBS] * (xi - g[G_ALPHA] * xdot)
    A = C.copy()
    for j in range(6):
        A[j, j] += g[G_KOBS][j]
    # one LU factorisation of M (small dense LU with partial pivoting: no LAPACK call) serves the
    # stiffness test Z = M^-1 A (six right-hand sides) and the explicit rate M^-1 rhs
    LU = np.empty((6, 6))
    piv = np.empty(6, dtype=np.int64)
    if not lu_factor_into(M, LU, piv):
        raise np.linalg.LinAlgError("Matrix is singular.")
    z = np.empty(6)
    stiff_rows = np.zeros(6)
    for j in range(6):
        lu_solve_into(LU, piv, A[:, j], z)  # column j of Z
        for i in range(6):
            stiff_rows[i] += abs(z[i])
    stiff = 0.0
    for i in range(6):
        stiff = max(stiff, stiff_rows[i])
    if dt * stiff <= MAX_EXPLICIT_OBSERVER_STEP:
        lu_solve_into(LU, piv, rhs, z)
        return z
    return solve_small(M + dt * A, rhs)


@njit
def indirect_update(
    s: np.ndarray, obs_prev: np.ndarray, u: np.ndarray, xi_sum_prev: np.ndarray,
    g: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, dt: float,
) -> None:
    """Advance agent state s (31,) in place over one period dt [s] (step 1 of the module doc).

    obs_prev (OBS_DIM,): the agent's observation at t_{k-1}; u (6,): the wrench its actuator
    produced over [t_{k-1}, t_k]; xi_sum_prev (6,): the leader's broadcast at t_{k-1};
    g: packed gains; lo, hi, eps (25,): bounds of [theta, lambda, rho].
    """
    p, R, v, w, _pr, _Rr, _vr, _wr, _ar, _alr, _u = unpack_observation(obs_prev)
    xdot = np.empty(6)
    xdot[0:3] = v
    xdot[3:6] = w
    xi = s[XI].copy()
    xi_dot = observer_step_rate(s, R, v, w, xdot, u, g, dt)
    xi_err = xi_sum_prev - xdot
    # inertial parameters: natural gradient, projection, geodesic step (stays consistent)
    b = mtv(regressor(R, v, w, xi_dot, xi), xi_err)
    theta = s[THETA].copy()
    th_dot = project_theta(theta, natural_velocity(theta, b, g[G_GAMMA]), lo[0:10], hi[0:10], eps[0:10])
    s[THETA] = theta_step(theta, th_dot, dt, lo[0:10], hi[0:10], eps[0:10])
    # efficiencies and grasp offsets
    lam = s[LAM].copy()
    lam_dot = project_box_diag(lam, -g[G_T] * u * xi_err, lo[10:16], hi[10:16], eps[10:16])
    s[LAM] = box_step_diag(lam, lam_dot, dt, lo[10:16], hi[10:16], eps[10:16])
    rho = s[RHO].copy()
    rho_dot = project_box_diag(rho, -g[G_UPS] * mtv(Y_rho(R, u), xi_err), lo[16:25], hi[16:25], eps[16:25])
    s[RHO] = box_step_diag(rho, rho_dot, dt, lo[16:25], hi[16:25], eps[16:25])
    s[XI] = xi + dt * xi_dot


@njit
def indirect_command(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Commanded wrench u_i_cmd (6,) of agent state s (31,) at observation obs (control law (20))."""
    p, R, v, w, _pr, _Rr, _vr, _wr, _ar, _alr, _u = unpack_observation(obs)
    xdot, xdot_cmd, xddot_cmd, _pe, _se = command_signals(obs, g[G_KP], g[G_KS])
    theta = s[THETA]
    xi = s[XI]
    alpha = g[G_ALPHA]
    M = mass_matrix(R, theta)
    z = xi - alpha * xdot_cmd
    y = mv(coriolis_matrix(R, v, w, theta), xi) + g[G_KOBS] * (xi - alpha * xdot) + mv(M, alpha * xddot_cmd - g[G_N] * z)
    return Hbar_solve(R, s[LAM], s[RHO], y)


# ---------------------------------------------------------------------------------------------
# The distributed structure
# ---------------------------------------------------------------------------------------------
class Leader:
    """Collects every agent's ``xi_i`` and broadcasts ``xi = sum_i xi_i``.

    ``channel`` (optional) maps the list of messages to what is actually summed, to model delays
    or drops later; ``last_messages`` and ``last_broadcast`` can be inspected.
    """

    def __init__(self, n_agents: int, channel: Callable[[list], list] | None = None) -> None:
        self.n_agents = n_agents
        self.channel = channel
        self.last_messages: list[np.ndarray] = []
        self.last_broadcast = np.zeros(6)

    def broadcast(self, messages: Sequence[np.ndarray]) -> np.ndarray:
        if len(messages) != self.n_agents:
            raise ValueError(f"leader expected {self.n_agents} messages, got {len(messages)}")
        msgs = [np.array(m, dtype=float) for m in messages]
        self.last_messages = msgs
        received = self.channel(msgs) if self.channel is not None else msgs
        self.last_broadcast = np.sum(received, axis=0)
        return self.last_broadcast.copy()


class IndirectAgent:
    """One robot's part of the controller: observer state xi_i and estimates theta^, lambda^, rho^."""

    def __init__(self, index: int, prior: Prior, gains: IndirectGains, dt: float) -> None:
        self.index = index
        self.dt = dt
        alpha = float(prior.alpha[index])
        self.gains = gains.packed(alpha)
        r0 = prior.grasp[index]
        lmin = prior.lambda_min
        r_lo, r_hi = r0 - prior.grasp_margin, r0 + prior.grasp_margin
        # rho_j = lambda_j r over lambda_j in [lambda_min, 1], r in its box: the hull of both ends
        rho_lo = np.tile(np.minimum(r_lo, lmin * r_lo), 3)
        rho_hi = np.tile(np.maximum(r_hi, lmin * r_hi), 3)
        self.lo = np.concatenate([prior.theta_lo, np.full(6, lmin), rho_lo])
        self.hi = np.concatenate([prior.theta_hi, np.ones(6), rho_hi])
        self.eps = np.concatenate([prior.theta_eps, np.full(6, gains.lambda_eps), np.full(9, gains.rho_eps)])
        self._theta0 = np.asarray(prior.theta, dtype=float).copy()
        self._r0 = r0.copy()
        self.s = np.zeros(STATE_DIM)
        self._obs_prev: np.ndarray | None = None

    # views on the state, named as in the paper
    @property
    def xi(self) -> np.ndarray:
        return self.s[XI]

    @property
    def theta_hat(self) -> np.ndarray:
        return self.s[THETA]

    @property
    def lambda_hat(self) -> np.ndarray:
        return self.s[LAM]

    @property
    def rho_hat(self) -> np.ndarray:
        return self.s[RHO]

    def reset(self, obs: np.ndarray) -> None:
        xdot = np.concatenate([obs[13:16], obs[16:19]])
        self.s[XI] = self.gains[G_ALPHA] * xdot
        self.s[THETA] = self._theta0
        self.s[LAM] = 1.0
        self.s[RHO] = rho_from(np.ones(6), self._r0)
        self._obs_prev = None

    def update(self, obs: np.ndarray, xi_sum_prev: np.ndarray) -> None:
        """Step 1: advance the observer and estimates to the time of ``obs``."""
        if self._obs_prev is not None:
            u = obs[43:49]
            indirect_update(self.s, self._obs_prev, u, xi_sum_prev, self.gains, self.lo, self.hi, self.eps, self.dt)
        self._obs_prev = obs

    def message(self) -> np.ndarray:
        """Step 2: what this agent sends to the leader."""
        return self.s[XI].copy()

    def command(self, obs: np.ndarray) -> np.ndarray:
        """Step 3: the commanded wrench."""
        return indirect_command(self.s, obs, self.gains)


class IndirectAdaptiveController(ScriptedPolicy):
    """The paper's distributed indirect adaptive controller over the PettingZoo dicts."""

    name = "indirect"

    def __init__(self, agents: Sequence[str], dt: float, prior: Prior, gains: IndirectGains | None = None, channel: Callable | None = None) -> None:
        super().__init__(agents, dt, prior)
        self.gains = gains if gains is not None else IndirectGains()
        self.team = [IndirectAgent(i, prior, self.gains, self.dt) for i in range(len(self.agents))]
        self.leader = Leader(len(self.agents), channel)
        self._xi_sum = np.zeros(6)

    def reset(self, observations: dict, infos: dict | None = None) -> None:
        obs = self._stack(observations)
        for agent, o in zip(self.team, obs):
            agent.reset(o)
        self._xi_sum = self.leader.broadcast([a.message() for a in self.team])

    def __call__(self, observations: dict) -> dict:
        obs = self._stack(observations)
        for agent, o in zip(self.team, obs):
            agent.update(o, self._xi_sum)
        self._xi_sum = self.leader.broadcast([a.message() for a in self.team])
        return {name: agent.command(o) for name, agent, o in zip(self.agents, self.team, obs)}
