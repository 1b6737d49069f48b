"""The distributed indirect adaptive controller against its theory (SPEC 5; paper Section IV).

What is checked, and how:

1. Lyapunov function (23)-(25), evaluated here with the simulator's *truth* (the test may read
   it, the controller may not): ``V = 1/2 xi~^T M(x, theta) xi~ + sum_i [1/2 rho~_i^T Ups^-1 rho~_i
   + 1/2 lambda~_i^T T^-1 lambda~_i + D(theta^_i || theta) / gamma]``, ``xi~ = sum_i xi_i - xdot``
   with the true xdot. Continuous time: ``Vdot = -xi~^T K_obs xi~`` (projection inactive).
   Discrete time (forward Euler with the previous step's measurement, module docstring of
   :mod:`controllers.indirect`): V may exceed ``V(0) - int xi~^T K_obs xi~`` by O(dt).
2. Convergence of the tracking error and of xi~, and the aggregate the observers pin down
   (SPEC "Known behaviours" 1).
3. Estimates inside their eps-enlarged boxes, J(theta^) positive definite, Hbar invertible at
   every step of the paper's three scenarios (full length) and under stress.
4. The controller reads only the public face of the environment; the leader's broadcast.
5. Anti-windup: bounded estimates after the fault under saturation; the observer is driven by
   the produced (saturated) wrench, not the command.

Noise is off except where stated; every run is seeded.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from coopmanip_env.compiled.control.natural_gradient import bregman_divergence
from controllers.base import default_prior
from coopmanip_env.compiled.control.indirect import EST, LAM, RHO, THETA, XI, indirect_command, indirect_update
from controllers.indirect import IndirectAdaptiveController, IndirectGains, Leader
from controllers.runner import _REASONS, make_controller, simulate, simulate_api
from coopmanip_env.compiled.actuation import Hbar, grasp_map, rho_from
from coopmanip_env.compiled.dynamics import PSEUDO_INERTIA_BASIS, coriolis_matrix, mass_matrix, regressor
from coopmanip_env.env import CoopManipEnv
from coopmanip_env.scenario import PAPER_FAULT_TIME, FaultEvent, make_scenario
from coopmanip_env.compiled.rotations import quat_to_rot

OFFSET = (0.05, 0.0, 0.0, 0.0, 0.0, 0.05)  # 5 cm and 0.05 rad off the reference at t = 0
#: initial observer error given to every agent (Theorem 1 holds for any xi_i(0)); sum: 4x this.
#: Large for the Lyapunov check (a large V(0) to dissipate); small for the convergence check, where
#: the large one knocks the mass estimate down to ~28 kg within a second and slows everything.
XI_KICK = 0.02 * np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
XI_KICK_SMALL = XI_KICK / 8


def _vec(value, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()


def true_efficiency(cfg, t: float) -> np.ndarray:
    """lambda_i (N, 6) in force at time t: the initial efficiencies, then every fault due by t."""
    lam = cfg.efficiency0.copy()
    for ev in cfg.faults:
        if ev.time <= t + 1e-9 * cfg.dt:
            lam[ev.agent] = ev.efficiency
    return lam


def kick_observers(ctrl: IndirectAdaptiveController, kick: np.ndarray) -> None:
    """Give every agent's observer an initial error and let the leader re-broadcast."""
    for agent in ctrl.team:
        agent.xi[:] += kick
    ctrl._xi_sum = ctrl.leader.broadcast([a.message() for a in ctrl.team])


# ----------------------------------------------------------------------------------------
# 1. Lyapunov function
# ----------------------------------------------------------------------------------------
def lyapunov_run(dt: float, duration: float) -> dict:
    """paper-1, noise off, no saturation, pose offset and observer kick; V's terms at every t_k.

    At the call ``ctrl(obs_k)`` the agents advance their state to t_k; the plant is at t_k until
    the following ``env.step``: V(t_k) is evaluated between the two.
    """
    env = CoopManipEnv("paper-1", sensor_noise_std=0.0, dt=dt, duration=duration, initial_pose_offset=OFFSET)
    cfg = env.config
    theta, grasp = cfg.theta, cfg.grasp_array
    obs, infos = env.reset(seed=0)
    ctrl = IndirectAdaptiveController.from_env(env)
    ctrl.reset(obs, infos)
    kick_observers(ctrl, XI_KICK)
    g = ctrl.gains
    k_obs, t_gain, ups = _vec(g.k_obs, 6), _vec(g.t_gain, 6), _vec(g.upsilon, 9)
    rows, inside = [], True
    while env.agents:
        actions = ctrl(obs)
        x = env.state()
        R = quat_to_rot(x[3:7])
        lam = true_efficiency(cfg, env.time)
        xi_err = sum(a.xi for a in ctrl.team) - x[7:13]
        v_xi = 0.5 * xi_err @ mass_matrix(R, theta) @ xi_err
        v_rho = v_lam = v_d = 0.0
        for i, a in enumerate(ctrl.team):
            rho_err = a.rho_hat - rho_from(lam[i], grasp[i])
            lam_err = a.lambda_hat - lam[i]
            v_rho += 0.5 * rho_err @ (rho_err / ups)
            v_lam += 0.5 * lam_err @ (lam_err / t_gain)
            v_d += bregman_divergence(a.theta_hat.copy(), theta) / g.gamma
            est = a.s[EST]
            inside &= bool(np.all(est >= a.lo) and np.all(est <= a.hi))
        rows.append((env.time, v_xi, v_rho, v_lam, v_d, xi_err @ (k_obs * xi_err)))
        obs, *_ = env.step(actions)
    a = np.array(rows)
    t, parts, q = a[:, 0], a[:, 1:5], a[:, 5]
    dissipated = np.concatenate([[0.0], np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(t))])
    V = parts.sum(axis=1)
    return {"t": t, "parts": parts, "V": V, "dissipated": dissipated, "excess": V + dissipated - V[0], "inside": inside}


@pytest.fixture(scope="module")
def lyapunov_runs() -> dict:
    return {dt: lyapunov_run(dt, 4.0) for dt in (0.004, 0.002)}


def test_lyapunov_function_dissipates_as_proved(lyapunov_runs):
    """V(t) + int_0^t xi~^T K_obs xi~ = V(0) up to discretization error (SPEC 5, eq. (29)).

    Measured (dt = 0.002 s, 4 s): V(0) = 1.386 (observer term 1.279, rho 0.054, Bregman 0.053),
    V(4 s) = 0.661 (observer 0.002, rho 0.053, lambda 0.001, Bregman 0.605: the transient moves
    energy from xi~ into theta~, as the theory allows), dissipated integral 0.727 (0.52 V(0)),
    worst excess 2.44e-3 = 1.8e-3 V(0), V decreases at every step (largest change -4.7e-6).
    Tolerance 5e-3 V(0).
    """
    run = lyapunov_runs[0.002]
    V, excess, dissipated = run["V"], run["excess"], run["dissipated"]
    V0 = V[0]
    assert V0 > 0.5, "the kick must make xi~(0) matter"
    assert dissipated[-1] > 0.3 * V0, "the run must dissipate a sizeable part of V(0) for the check to mean anything"
    assert np.max(np.diff(V)) <= 1e-6 * V0, f"V increased by {np.max(np.diff(V)):.3g} in one step (V0 = {V0:.3g})"
    worst = float(excess.max())
    assert worst <= 5e-3 * V0, f"V exceeds V(0) - int xi~^T K xi~ by {worst:.3g} = {worst / V0:.2e} V(0)"
    # without projection the dissipation is an identity; here the projection acts only inside the
    # boundary layer of lambda^ (two efficiencies drift just above 1), where it can only add
    # dissipation, and barely does: V does not fall faster than the integral either
    assert excess.min() >= -5e-3 * V0
    # the check has teeth: the same data with the divergence weighted 2/gamma instead of 1/gamma
    parts = run["parts"]
    wrong = parts[:, 0] + parts[:, 1] + parts[:, 2] + 2.0 * parts[:, 3]
    wrong_excess = wrong + dissipated - wrong[0]
    assert np.abs(wrong_excess).max() > 10 * 5e-3 * V0


def test_lyapunov_excess_is_first_order_in_dt(lyapunov_runs):
    """Halving dt halves the excess (discretization, not a flaw of the law): measured worst excess
    5.02e-3 at dt = 0.004 s and 2.44e-3 at dt = 0.002 s, ratio 2.06."""
    coarse, fine = (float(lyapunov_runs[dt]["excess"].max()) for dt in (0.004, 0.002))
    assert fine > 0
    ratio = coarse / fine
    assert 1.6 < ratio < 2.5, f"excess {coarse:.3g} at dt=0.004 and {fine:.3g} at dt=0.002: ratio {ratio:.3g}"


# ----------------------------------------------------------------------------------------
# 2. Convergence (tracking, velocity estimate, aggregate wrench)
# ----------------------------------------------------------------------------------------
FAULT_T = 30.0


@pytest.fixture(scope="module")
def convergence_run() -> dict:
    """paper-2 noise-free, 80 s, faults moved to t = 30 s, pose offset and observer kick.

    Per step: |p~|, |sigma~|, |xi~|, the team's predicted total wrench ``tau^ = sum_i Hbar(R,
    lambda^_i, rho^_i) u_i``, the delivered one ``tau = sum_i H(R, r_i) Lambda_i u_i`` and what the
    agents' inertia estimate needs for the true motion, ``Y(x, xdot, xddot, xdot) theta^_mean``.
    """
    faults = (FaultEvent(FAULT_T, 1, 0.3), FaultEvent(FAULT_T, 3, (0.3, 0.5, 1.0, 0.3, 0.5, 1.0)))
    env = CoopManipEnv("paper-2", sensor_noise_std=0.0, duration=80.0, initial_pose_offset=OFFSET, faults=faults)
    cfg = env.config
    theta, grasp = cfg.theta, cfg.grasp_array
    obs, infos = env.reset(seed=0)
    ctrl = IndirectAdaptiveController.from_env(env)
    ctrl.reset(obs, infos)
    kick_observers(ctrl, XI_KICK_SMALL)
    rows = []
    while env.agents:
        actions = ctrl(obs)
        x = env.state()
        R, v, w, xdot = quat_to_rot(x[3:7]), x[7:10], x[10:13], x[7:13]
        lam = true_efficiency(cfg, env.time)  # efficiencies over [t_k, t_k+1) (faults at multiples of dt)
        xi_err = sum(a.xi for a in ctrl.team) - xdot
        hbar = [Hbar(R, a.lambda_hat.copy(), a.rho_hat.copy()) for a in ctrl.team]
        theta_mean = np.mean([a.theta_hat for a in ctrl.team], axis=0)
        obs, _r, _te, _tr, infos = env.step(actions)
        u = np.stack([infos[a]["produced"] for a in env.possible_agents])
        tau_hat = sum(hbar[i] @ u[i] for i in range(cfg.n_agents))
        tau = sum(grasp_map(R, grasp[i]) @ (lam[i] * u[i]) for i in range(cfg.n_agents))
        xddot = np.linalg.solve(mass_matrix(R, theta), tau - coriolis_matrix(R, v, w, theta) @ xdot)
        need = regressor(R, v, w, xddot, xdot) @ theta_mean
        inf0 = infos["agent_0"]
        rows.append((inf0["t"], inf0["position_error"], inf0["orientation_error"], np.linalg.norm(xi_err),
                     np.linalg.norm(tau_hat - tau), np.linalg.norm(tau_hat - need), np.linalg.norm(tau), theta_mean[0]))
    a = np.array(rows)
    return {k: a[:, j] for j, k in enumerate(("t", "p", "s", "xi", "pred_err", "resid", "tau", "mass"))}


def _window(run: dict, key: str, t0: float, t1: float) -> np.ndarray:
    m = (run["t"] > t0) & (run["t"] <= t1)
    return run[key][m]


def _rel(run: dict, key: str, t0: float, t1: float) -> float:
    return float(_window(run, key, t0, t1).sum() / _window(run, "tau", t0, t1).sum())


def test_tracking_and_velocity_estimate_converge(convergence_run):
    """From 50 mm / 0.05 rad off and a kicked observer: |p~| and |xi~| fall by large factors.

    Measured: |p~| 50 mm -> 2.3 mm (mean over 25-30 s), |sigma~| 0.0125 -> 0.0015, |xi~| 0.0245
    -> 1.3e-3; after the fault at 30 s |p~| peaks at 7 mm and is back to 1.7 mm at 70-80 s,
    |xi~| peaks at 5.5e-3 and is back to 1.8e-3. Convergence is slow (no persistent excitation:
    the errors are set by the parameter errors, which the adaptation reduces slowly).
    """
    r = convergence_run
    p0, s0, xi0 = r["p"][0], r["s"][0], r["xi"][0]
    assert p0 > 0.045 and xi0 > 0.02
    p_late = _window(r, "p", 25.0, 30.0).mean()
    s_late = _window(r, "s", 25.0, 30.0).mean()
    xi_late = _window(r, "xi", 25.0, 30.0).mean()
    assert p_late < p0 / 15, f"|p~| {1e3 * p0:.1f} mm -> {1e3 * p_late:.2f} mm"
    assert s_late < s0 / 5, f"|sigma~| {s0:.3g} -> {s_late:.3g}"
    assert xi_late < xi0 / 10, f"|xi~| {xi0:.3g} -> {xi_late:.3g}"
    # after the fault: the error rises, then tracking and the observer recover
    p_fault = _window(r, "p", FAULT_T, FAULT_T + 15.0).max()
    assert p_fault > 2 * p_late, "the fault must disturb the loop for the recovery check to mean anything"
    assert _window(r, "p", 70.0, 80.0).mean() < p_fault / 3
    xi_fault, xi_after = _window(r, "xi", FAULT_T, FAULT_T + 10.0).max(), _window(r, "xi", 70.0, 80.0).mean()
    assert xi_fault > 2 * xi_after and xi_after < 2 * xi_late, (xi_late, xi_fault, xi_after)


def test_predicted_wrench_aggregate(convergence_run):
    """What the observers pin down is the team's wrench-inertia pair, not each lambda^_i.

    - Healthy (before the fault): lambda^ starts at the truth and the predicted total wrench
      stays within 2% of the delivered one (its error is the grasp-offset error rho~).
    - The consistency residual ``tau^ - Y(x, xdot, xddot, xdot) theta^`` (predicted wrench against
      what the inertia estimate needs for the true motion; zero when xi~ and its rate vanish)
      decreases, before and after the fault.
    - After the fault the predicted total itself does NOT approach the delivered one with the
      default gains (measured: ~45% off at the end): lambda^ adapts slowly (t_gain = 0.5) and
      theta^ absorbs the lost efficiency (the mass estimate rises above the true 100 kg). This is
      asserted only as "the residual converges much better than the wrench", which is the
      aggregate statement of SPEC "Known behaviours" 1.
    """
    r = convergence_run
    healthy = [_rel(r, "pred_err", t0, t0 + 5.0) for t0 in range(0, int(FAULT_T), 5)]
    assert max(healthy) < 0.02, healthy
    early, before = _rel(r, "resid", 0.0, 5.0), _rel(r, "resid", 25.0, FAULT_T)
    assert before < early / 1.5, (early, before)
    after, late = _rel(r, "resid", FAULT_T, FAULT_T + 10.0), _rel(r, "resid", 70.0, 80.0)
    assert after > 2 * before, "the fault must break the consistency for the check to mean anything"
    assert late < after / 3, (after, late)
    assert late < 0.25
    assert late < 0.5 * _rel(r, "pred_err", 70.0, 80.0)
    assert _window(r, "mass", 70.0, 80.0).mean() > make_scenario("paper-2").theta[0]


# ----------------------------------------------------------------------------------------
# 3. Estimates in their boxes, J(theta^) PD, Hbar invertible
# ----------------------------------------------------------------------------------------
#: the runner's termination codes by reason (0 = ran to the end, 2 = object lost, ...)
_CODES = {reason: code for code, reason in _REASONS.items()}


def replay(scenario, seed: int = 0, gains=None, **overrides) -> dict:
    """A run of the compiled runner (:func:`controllers.runner.simulate`) with each agent's whole
    state (xi, theta^, lambda^, rho^) after every step, and the bounds the agents were given."""
    res = simulate(scenario, "indirect", seed=seed, gains=gains, **overrides)
    env = CoopManipEnv(scenario, **overrides)
    ctrl = make_controller("indirect", env, None, gains)
    team = ctrl.team
    return {"states": res.traces["controller_state"], "commanded": res.traces["commanded"], "produced": res.traces["produced"],
            "t": res.traces["t"], "lo": np.stack([a.lo for a in team]), "hi": np.stack([a.hi for a in team]),
            "eps": np.stack([a.eps for a in team]), "steps": res.steps, "code": _CODES[res.reason], "cfg": env.config,
            "lambda_min": ctrl.prior.lambda_min}


def check_estimates(run: dict, xi_bound: float) -> None:
    """Every estimate in its enlarged box, J(theta^) PD, lambda^ >= lambda_min - eps > 0 (so Hbar,
    block lower-triangular with diagonal lambda^, is invertible), xi finite and bounded: every step."""
    S = run["states"]
    assert S.shape[0] > 0 and np.all(np.isfinite(S))
    est = S[:, :, EST]
    lo, hi = run["lo"] - run["eps"], run["hi"] + run["eps"]
    below, above = np.argwhere(est < lo[None]), np.argwhere(est > hi[None])
    assert below.size == 0 and above.size == 0, f"estimates outside the enlarged box at (step, agent, index) {below[:3]} {above[:3]}"
    J = np.einsum("tna,aij->tnij", S[:, :, THETA], PSEUDO_INERTIA_BASIS)
    eig = np.linalg.eigvalsh(J)
    assert eig[..., 0].min() > 0, f"J(theta^) not positive definite: smallest eigenvalue {eig[..., 0].min():.3g}"
    lam = S[:, :, LAM]
    floor = run["lambda_min"] - run["eps"][:, 10:16]
    assert np.all(floor > 0)
    assert np.all(lam >= floor[None]) and lam.min() > 0
    assert np.abs(S[:, :, XI]).max() < xi_bound
    # Hbar itself, at a few steps: its determinant is the product of lambda^
    R = np.eye(3)
    for k in np.linspace(0, S.shape[0] - 1, 7).astype(int):
        for s in S[k]:
            Hb = Hbar(R, s[LAM].copy(), s[RHO].copy())
            assert np.isclose(np.linalg.det(Hb), np.prod(s[LAM]), rtol=1e-9) and np.prod(s[LAM]) > 0


@pytest.fixture(scope="module")
def paper_replays() -> dict:
    return {name: replay(name) for name in ("paper-1", "paper-2", "paper-3")}


@pytest.mark.parametrize("name", ["paper-1", "paper-2", "paper-3"])
def test_estimates_stay_consistent_in_paper_scenarios(paper_replays, name):
    run = paper_replays[name]
    check_estimates(run, xi_bound=1.0)
    if name != "paper-3":  # paper-3 lives on a knife edge (SPEC "Known behaviours" 4): may be lost
        assert run["code"] == 0 and run["steps"] == run["cfg"].n_steps


def test_recorded_states_are_those_of_the_kernels_called_from_python():
    """The compiled runner's recorded agent states equal those of the public-API loop, in which
    the controller calls its kernels one by one from Python."""
    kw = dict(duration=8.0, faults=(FaultEvent(3.0, 1, 0.3),))
    fast = simulate("paper-3", "indirect", seed=0, **kw)
    slow = simulate_api("paper-3", "indirect", seed=0, **kw)
    assert fast.steps == slow.steps == 800
    np.testing.assert_array_equal(fast.traces["controller_state"], slow.traces["controller_state"])
    np.testing.assert_array_equal(fast.traces["theta_hat"], fast.traces["controller_state"][:, :, THETA])


STRESS = IndirectGains(gamma=1e4, t_gain=50.0, upsilon=50.0)


def test_stress_large_noise_and_gains_saturated():
    """paper-3 with the faults at 5 s, noise std 0.05 (50x the paper's), gamma = 1e4, T = 50,
    Upsilon = 50, 20 s: the estimates reach the edges of their boxes within a few steps, M(theta^)
    becomes nearly singular (the observer is stiff: forward Euler alone blew xi up to inf and
    the controller raised LinAlgError), yet nothing is NaN and everything stays in its box and
    bounded. (With such noise the object may be lost before the end, code 2: a reported outcome
    of the run, not a numerical failure.)"""
    run = replay("paper-3", gains=STRESS, sensor_noise_std=0.05, duration=20.0,
                 faults=(FaultEvent(5.0, 1, 0.3), FaultEvent(5.0, 3, (0.3, 0.5, 1.0, 0.3, 0.5, 1.0))))
    assert run["code"] in (0, 2) and run["steps"] > 500
    check_estimates(run, xi_bound=10.0)
    est = run["states"][:, :, EST]
    at_edge = np.isclose(est, (run["lo"] - run["eps"])[None]) | np.isclose(est, (run["hi"] + run["eps"])[None])
    assert at_edge.any(), "the stress must push some estimate to the edge of its box"


def test_stress_large_noise_and_gains_unsaturated():
    """The same gains and noise without saturation: the loop may be lost (it is, within a fraction
    of a second: the estimates jump to the edges of their boxes), but as a reported loss of the
    object with finite, in-box estimates up to that step, never NaN or an exception."""
    run = replay("paper-1", gains=STRESS, sensor_noise_std=0.05, duration=5.0)
    check_estimates(run, xi_bound=10.0)
    res = simulate("paper-1", gains=STRESS, sensor_noise_std=0.05, duration=5.0)
    assert res.steps == run["steps"]
    assert res.diverged == (run["code"] != 0)


# ----------------------------------------------------------------------------------------
# 4. Public face only; the leader
# ----------------------------------------------------------------------------------------
class PublicFace:
    """Everything a real agent knows about the environment: names, spaces, control period."""

    __slots__ = ("possible_agents", "dt", "_act", "_obs")

    def __init__(self, env: CoopManipEnv) -> None:
        self.possible_agents = list(env.possible_agents)
        self.dt = float(env.dt)
        self._act = {a: gymnasium.spaces.Box(-np.inf, np.inf, (6,), np.float64) for a in self.possible_agents}
        self._obs = {a: gymnasium.spaces.Box(-np.inf, np.inf, env.observation_space(a).shape, np.float64) for a in self.possible_agents}

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._act[agent]

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._obs[agent]


def test_controller_reads_only_the_public_face():
    env = CoopManipEnv("paper-3", duration=3.0, initial_pose_offset=(0.3, 0, 0, 0, 0, 0.2),
                       faults=(FaultEvent(1.0, 1, 0.3),))  # noise on, saturation, a fault
    cfg = env.config
    prior = default_prior(cfg.n_agents, mass=130.0, grasp_margin=0.15)
    assert not np.allclose(prior.theta, cfg.theta) and not np.allclose(prior.grasp, cfg.grasp_array)
    face = PublicFace(env)
    with pytest.raises(AttributeError):
        face.config  # noqa: B018  (the stand-in really has nothing else)
    blind = IndirectAdaptiveController.from_env(face, prior)
    real = IndirectAdaptiveController.from_env(env, prior)
    other = IndirectAdaptiveController.from_env(env)  # default prior: must behave differently
    obs, infos = env.reset(seed=7)
    blind.reset({a: o.copy() for a, o in obs.items()})  # no infos
    real.reset(obs, infos)
    other.reset(obs, infos)
    differs, saturated = False, False
    while env.agents:
        act = real(obs)
        act_blind = blind({a: o.copy() for a, o in obs.items()})
        act_other = other(obs)
        for a in env.possible_agents:
            assert np.array_equal(act[a], act_blind[a])
        differs |= any(not np.array_equal(act[a], act_other[a]) for a in env.possible_agents)
        obs, _r, _te, _tr, infos = env.step(act)
        saturated |= any(not np.array_equal(infos[a]["commanded"], infos[a]["produced"]) for a in env.possible_agents)
    assert differs and saturated


def test_leader_broadcasts_the_sum_and_honours_its_channel():
    env = CoopManipEnv("paper-1", duration=1.0)
    obs, infos = env.reset(seed=1)
    ctrl = IndirectAdaptiveController.from_env(env)
    drop0 = lambda msgs: msgs[1:]  # noqa: E731  (agent 0's message is lost)
    lossy = IndirectAdaptiveController(env.possible_agents, env.dt, ctrl.prior, channel=drop0)
    assert lossy.leader.channel is drop0
    ctrl.reset(obs, infos)
    lossy.reset(obs, infos)
    first_diff = None
    for k in range(20):
        act, act_lossy = ctrl(obs), lossy(obs)
        msgs = [a.message() for a in ctrl.team]
        assert np.array_equal(ctrl.leader.last_broadcast, np.sum(ctrl.leader.last_messages, axis=0))
        assert all(np.array_equal(m, x) for m, x in zip(ctrl.leader.last_messages, msgs))
        np.testing.assert_allclose(ctrl.leader.last_broadcast, sum(msgs), rtol=1e-15, atol=0)
        lossy_msgs = [a.message() for a in lossy.team]
        assert np.array_equal(lossy.leader.last_broadcast, np.sum(lossy_msgs[1:], axis=0))
        assert not np.allclose(lossy.leader.last_broadcast, sum(lossy_msgs))
        if first_diff is None and any(not np.array_equal(act[a], act_lossy[a]) for a in act):
            first_diff = k
        obs, *_ = env.step(act)
    # the first command precedes any update; from the first update on, xi~ differs
    assert first_diff == 1
    leader = Leader(3, channel=lambda msgs: [m * 0.5 for m in msgs])
    out = leader.broadcast([np.ones(6), 2 * np.ones(6), 3 * np.ones(6)])
    assert np.array_equal(out, np.full(6, 3.0)) and np.array_equal(leader.last_broadcast, out)
    with pytest.raises(ValueError, match="expected 3 messages"):
        leader.broadcast([np.ones(6)] * 2)


# ----------------------------------------------------------------------------------------
# 5. Anti-windup
# ----------------------------------------------------------------------------------------
def test_inertial_estimates_stay_bounded_after_the_fault_under_saturation(paper_replays):
    """paper-3, full length (the compiled runner's run, replayed with full traces): after the fault,
    with saturation active for long stretches, the relative error of every agent's theta^ stays
    below 1, i.e. the error never exceeds the parameter vector itself. Justification of the
    bound: the error is 0.05 at the fault (0.19 at most before it) and, measured, 0.44 at most
    after it (the mass estimate absorbs the lost efficiency, SPEC "Known behaviours" 1); a
    wound-up estimate (SPEC "Known behaviours" 2: thousands of kg) is >= 10; the projection
    alone would allow errors up to the extent of the box (computed below, > 4)."""
    run = paper_replays["paper-3"]
    theta = run["cfg"].theta
    t, th = run["t"], run["states"][:, :, THETA]
    rel = np.linalg.norm(th - theta, axis=2) / np.linalg.norm(theta)
    after = t > PAPER_FAULT_TIME
    assert after.sum() > 1000, "the run must cover a good stretch after the fault"
    sat = np.any(np.abs(run["commanded"] - run["produced"]) > 1e-12, axis=2)
    assert sat[after].mean() > 0.2, f"saturation active {sat[after].mean():.0%} of the time after the fault"
    prior = default_prior(4)
    lo, hi = prior.theta_lo - prior.theta_eps, prior.theta_hi + prior.theta_eps
    corners = np.where(np.abs(lo - theta) > np.abs(hi - theta), lo, hi)
    box_extent = np.linalg.norm(corners - theta) / np.linalg.norm(theta)
    assert box_extent > 4
    assert rel[after].max() < 1.0, f"max relative error after the fault {rel[after].max():.3g}"


def test_observer_is_driven_by_the_produced_wrench():
    """Under saturation (commanded != produced) each agent's update equals indirect_update with the
    produced wrench of its observation, and differs from the same update with the command."""
    env = CoopManipEnv("paper-3", sensor_noise_std=0.0, duration=1.0, initial_pose_offset=(0.3, 0, 0, 0, 0, 0.2))
    obs, infos = env.reset(seed=0)
    ctrl = IndirectAdaptiveController.from_env(env)
    ctrl.reset(obs, infos)
    for _ in range(3):  # from the second update on xi~ != 0, so every law is active
        act = ctrl(obs)
        obs_prev = {a: o.copy() for a, o in obs.items()}
        obs, _r, _te, _tr, infos = env.step(act)
    names = env.possible_agents
    assert all(not np.array_equal(infos[a]["commanded"], infos[a]["produced"]) for a in names)
    before = [a.s.copy() for a in ctrl.team]
    xi_sum = ctrl.leader.last_broadcast.copy()
    ctrl(obs)
    for i, (name, agent) in enumerate(zip(names, ctrl.team)):
        assert np.array_equal(obs[name][43:49], infos[name]["produced"])
        with_produced, with_command = before[i].copy(), before[i].copy()
        args = (xi_sum, agent.gains, agent.lo, agent.hi, agent.eps, env.dt)
        indirect_update(with_produced, obs_prev[name], infos[name]["produced"].copy(), *args)
        indirect_update(with_command, obs_prev[name], infos[name]["commanded"].copy(), *args)
        assert np.array_equal(agent.s, with_produced)
        for part in (XI, THETA, LAM, RHO):  # every law's step depends on which wrench is used
            step_produced = with_produced[part] - before[i][part]
            step_command = with_command[part] - before[i][part]
            assert np.linalg.norm(step_produced) > 0
            assert np.linalg.norm(step_produced - step_command) > 0.1 * np.linalg.norm(step_produced), part
