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

from controllers.base import Prior, ScriptedPolicy, TeamMember
from coopmanip_env.compiled.control.signals import observation_rows, stack_observations_into
from coopmanip_env.compiled.actuation import rho_from
from coopmanip_env.observation import OBS
from coopmanip_env.observation import OBS_DIM
from coopmanip_env.compiled.control.indirect import (XI, THETA, LAM, RHO, STATE_DIM, G_ALPHA, G_KP, G_KS, G_GAMMA, G_KOBS, G_N, G_T, G_UPS, GAINS_DIM, _U, indirect_update, indirect_command, indirect_team_step, policy_layout, indirect_policy_step)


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
# The distributed structure
# ---------------------------------------------------------------------------------------------
class Leader:
    """Collects every agent's ``xi_i`` and broadcasts ``xi = sum_i xi_i``.

    ``channel`` (optional) maps the list of messages to what is actually summed, to model delays
    or drops later; ``last_messages`` (list of (6,) copies) and ``last_broadcast`` (6,) can be
    inspected. With the ideal channel (None) :class:`IndirectAdaptiveController` runs the
    leader inside its compiled team step, which writes the same record into ``_messages`` and
    ``_broadcast``.
    """

    def __init__(self, n_agents: int, channel: Callable[[list], list] | None = None) -> None:
        self.n_agents = n_agents
        self.channel = channel
        self._messages = np.zeros((n_agents, 6))
        self._broadcast = np.zeros(6)
        self._have_messages = False

    @property
    def last_messages(self) -> list[np.ndarray]:
        """The messages of the last broadcast, in agent order (copies; [] before the first)."""
        return [m.copy() for m in self._messages] if self._have_messages else []

    @property
    def last_broadcast(self) -> np.ndarray:
        """The last broadcast (6,) (a copy; zeros before the first)."""
        return self._broadcast.copy()

    def broadcast(self, messages: Sequence[np.ndarray]) -> np.ndarray:
        if len(messages) != self.n_agents:
            raise ValueError(f"leader expected {self.n_agents} messages, got {len(messages)}")
        msgs = [np.array(m, dtype=float) for m in messages]
        received = self.channel(msgs) if self.channel is not None else msgs
        total = np.sum(received, axis=0)
        self._messages[:] = msgs
        self._broadcast[:] = total
        self._have_messages = True
        return self._broadcast.copy()


class IndirectAgent(TeamMember):
    """One robot's part of the controller: observer state xi_i and estimates theta^, lambda^, rho^.

    ``state``: optional (31,) float64 array to hold ``s = [xi, theta^, lambda^, rho^]`` (the
    controller passes rows of its team array so that its compiled team step and the agent
    objects share one state).
    """

    def __init__(self, index: int, prior: Prior, gains: IndirectGains, dt: float, state: np.ndarray | None = None) -> None:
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
        self._attach_state(state, STATE_DIM)
        self._obs_prev: np.ndarray | None = None

    # views on the state, named as in the paper
    @property
    def xi(self) -> np.ndarray:
        return self._s[XI]

    @property
    def theta_hat(self) -> np.ndarray:
        return self._s[THETA]

    @property
    def lambda_hat(self) -> np.ndarray:
        return self._s[LAM]

    @property
    def rho_hat(self) -> np.ndarray:
        return self._s[RHO]

    def reset(self, obs: np.ndarray) -> None:
        xdot = np.concatenate([obs[OBS.slices["v"]], obs[OBS.slices["w"]]])
        self._s[XI] = self.gains[G_ALPHA] * xdot
        self._s[THETA] = self._theta0
        self._s[LAM] = 1.0
        self._s[RHO] = rho_from(np.ones(6), self._r0)
        self._obs_prev = None

    def update(self, obs: np.ndarray, xi_sum_prev: np.ndarray) -> None:
        """Step 1: advance the observer and estimates to the time of ``obs``."""
        if self._obs_prev is not None:
            u = obs[_U : _U + 6]
            indirect_update(self._s, self._obs_prev, u, xi_sum_prev, self.gains, self.lo, self.hi, self.eps, self.dt)
        self._obs_prev = obs

    def message(self) -> np.ndarray:
        """Step 2: what this agent sends to the leader."""
        return self._s[XI].copy()

    def command(self, obs: np.ndarray) -> np.ndarray:
        """Step 3: the commanded wrench."""
        return indirect_command(self._s, obs, self.gains)


class IndirectAdaptiveController(ScriptedPolicy):
    """The paper's distributed indirect adaptive controller over the PettingZoo dicts.

    With the ideal leader (``channel=None``) one call is one compiled :func:`indirect_policy_step`
    (the observation rows copied into the controller's buffer, then :func:`indirect_team_step`:
    every agent's update, the leader's sum, every agent's command; every array of the
    controller is a view of that one buffer); with a ``channel`` the
    agents and the :class:`Leader` exchange their messages in Python, so delays or drops can be
    modelled. Both run the same kernels; ``team[i].s`` are rows of one (N, 31) array.
    """

    name = "indirect"

    def __init__(self, agents: Sequence[str], dt: float, prior: Prior, gains: IndirectGains | None = None, channel: Callable | None = None) -> None:
        super().__init__(agents, dt, prior)
        self.gains = gains if gains is not None else IndirectGains()
        n = len(self.agents)
        # every array of the team step is a view of one buffer (layout policy_layout), so that the
        # compiled step takes three arguments (indirect_policy_step)
        o_s, o_obs, o_prev, o_xi, o_msg, o_bc, o_g, o_lo, o_hi, o_eps, o_work, size = policy_layout(n)
        self._buf = buf = np.zeros(size)
        buf[1] = self.dt
        self._S = buf[o_s:o_obs].reshape((n, STATE_DIM))
        self.team = [IndirectAgent(i, prior, self.gains, self.dt, state=self._S[i]) for i in range(n)]
        self.leader = Leader(n, channel)
        self.leader._messages = buf[o_msg:o_bc].reshape((n, 6))
        self.leader._broadcast = buf[o_bc:o_g]
        self._xi_sum = buf[o_xi:o_msg]
        self._G = buf[o_g:o_lo].reshape((n, GAINS_DIM))
        self._LO = buf[o_lo:o_hi].reshape((n, 25))
        self._HI = buf[o_hi:o_eps].reshape((n, 25))
        self._EPS = buf[o_eps:o_work].reshape((n, 25))
        for i, a in enumerate(self.team):
            self._G[i], self._LO[i], self._HI[i], self._EPS[i] = a.gains, a.lo, a.hi, a.eps
        self._obs = buf[o_obs:o_prev].reshape((n, OBS_DIM))
        self._obs_prev = buf[o_prev:o_xi].reshape((n, OBS_DIM))
        self._started = False
        self._work = buf[o_work:size]

    def reset(self, observations: dict, infos: dict | None = None) -> None:
        obs = self._stack(observations)
        for agent, o in zip(self.team, obs):
            agent.reset(o)
        self._started = False
        self._buf[0] = 0.0
        self._xi_sum[:] = self.leader.broadcast([a.message() for a in self.team])

    def __call__(self, observations: dict) -> dict:
        if self.leader.channel is None:
            u = np.empty((len(self.team), 6))
            rows = observation_rows(observations, self.agents, type(self).__name__)
            if rows is None or indirect_policy_step(self._buf, rows, u) != 0:
                # not float64 arrays (converted here) or a bad shape (the error names the agent)
                obs = stack_observations_into(observations, self.agents, self._obs, type(self).__name__)
                leader = self.leader
                indirect_team_step(self._S, obs, self._obs_prev, self._started, self._xi_sum, leader._messages,
                                   leader._broadcast, self._G, self._LO, self._HI, self._EPS, self.dt, u, self._work)
                self._buf[0] = 1.0
            self.leader._have_messages = True
            if not self._started:
                self._started = True
                self._point_agents_at_obs_prev()
            return dict(zip(self.agents, u))
        obs = stack_observations_into(observations, self.agents, self._obs, type(self).__name__)
        # a user channel: the per-agent path through the Leader (same kernels); each agent's
        # previous observation is its row of the team's buffer
        for agent, o in zip(self.team, obs):
            agent.update(o, self._xi_sum)
        self._xi_sum[:] = self.leader.broadcast([a.message() for a in self.team])
        out = {name: agent.command(o) for name, agent, o in zip(self.agents, self.team, obs)}
        self._obs_prev[:] = obs
        self._started = True
        self._buf[0] = 1.0
        self._point_agents_at_obs_prev()
        return out

    def _point_agents_at_obs_prev(self) -> None:
        for agent, o in zip(self.team, self._obs_prev):
            agent._obs_prev = o  # a row of the team's buffer, kept current by every step
