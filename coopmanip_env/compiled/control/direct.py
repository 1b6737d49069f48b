"""The direct adaptive controller's law for one agent and for the team (compiled); the shells are in :mod:`controllers.direct`."""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.actuation import Y_r_T_into
from coopmanip_env.compiled.control.adaptation import (
    MIN_REL_EIG,
    NATURAL_VELOCITY_WORK,
    PROJECT_THETA_WORK,
    SPD_GEODESIC_STEP_WORK,
    THETA_STEP_WORK,
    _natural_velocity_ws,
    _project_theta_ws,
    _spd_geodesic_step_ws,
    _theta_step_ws,
    _well_conditioned,
    box_step1,
    project_diag1,
)
from coopmanip_env.compiled.control.signals import (
    command_signals_tuple,
    copy_observation_rows,
    measured_pose_views,
    unpack_observation,
)
from coopmanip_env.compiled.dynamics import regressor_into
from coopmanip_env.compiled.jit import njit
from coopmanip_env.compiled.linalg import mtv_into
from coopmanip_env.compiled.views import matrix_view, row_view, vector_view
from coopmanip_env.observation import OBS_DIM

# ---- layout of an agent's state vector s (13,) -------------------------------------------
THETA = slice(0, 10)


R_HAT = slice(10, 13)


STATE_DIM = 13


# ---- layout of the packed gains g (GAINS_DIM,) --------------------------------------------
G_ALPHA, G_KP, G_KS, G_GAMMA = 0, 1, 2, 3


G_KD = slice(4, 10)


G_GR = slice(10, 13)


G_KD0, G_GR0 = G_KD.start, G_GR.start


G_DEAD, G_PROJ, G_ADAPT, G_DIVF = 13, 14, 15, 16


GAINS_DIM = 17


#: Return codes of :func:`direct_update` (0 = update accepted or adaptation frozen on purpose).
DIVERGENCE_REASONS = {
    1: "adaptation rate non-finite, or (without projection) one step longer than divergence_factor box widths",
    2: "J(theta^) numerically singular before the step",
    3: "theta^ became non-finite or J(theta^) numerically singular",
    4: "theta^ left its box by more than divergence_factor box widths",
    5: "r^ became non-finite or left its box by more than divergence_factor box widths",
}


# ---------------------------------------------------------------------------------------------
# The law of one agent (compiled)
# ---------------------------------------------------------------------------------------------
# Scratch sizes (float64 entries) of the allocation-free kernels ``_*_ws(..., work)``; the
# public kernels allocate one buffer per call, the team step one for the whole team.
_WRENCH = 84  # F (6), sv (6), Y (60), xdot_r (6), xddot_r (6)


_RATES_SCRATCH = _WRENCH + 10  # + c (10), then the natural velocity's scratch


_UPD_SCRATCH = _RATES_SCRATCH + NATURAL_VELOCITY_WORK  # theta_dot etc. live below this offset


UPDATE_WORK = _UPD_SCRATCH + 10 + 3 + 10 + 10 + 3 + 10 + 3 + max(PROJECT_THETA_WORK, THETA_STEP_WORK, SPD_GEODESIC_STEP_WORK)


COMMAND_WORK = _WRENCH


#: scratch of :func:`direct_team_step`
TEAM_WORK = max(UPDATE_WORK, COMMAND_WORK)


@njit
def _direct_wrench_ws(s: np.ndarray, obs: np.ndarray, g: np.ndarray, work: np.ndarray) -> None:
    """F = Y theta^ - K_D s into work[0:6], the sliding variable s into work[6:12], Y (6, 10)
    into work[12:72] (xdot_r, xddot_r in work[72:84]); no allocation."""
    R, v, w = measured_pose_views(obs)
    cs = command_signals_tuple(obs, g[G_KP], g[G_KS])  # xdot, xdot_r, xddot_r, p~, sigma~
    F = vector_view(work, 0, 6)
    sv = vector_view(work, 6, 6)
    Y = matrix_view(work, 12, 6, 10)
    xdot_r = vector_view(work, 72, 6)
    xddot_r = vector_view(work, 78, 6)
    for k in range(6):
        xdot_r[k] = cs[6 + k]
        xddot_r[k] = cs[12 + k]
        sv[k] = cs[k] - cs[6 + k]
    regressor_into(R, v, w, xddot_r, xdot_r, Y)
    for i in range(6):
        acc = 0.0
        for l in range(10):
            acc += Y[i, l] * s[l]  # s[0:10] = theta^
        F[i] = acc - g[G_KD0 + i] * sv[i]


@njit
def _check_agent(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> None:
    if s.shape[0] != STATE_DIM or obs.shape[0] != OBS_DIM or g.shape[0] != GAINS_DIM:
        raise ValueError("direct controller: need s (13,), obs (OBS_DIM,) and packed gains (17,)")


@njit
def direct_wrench(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> tuple:
    """The wanted wrench at P and its ingredients for agent state s (13,) at observation obs.

    Returns (F (6,) = Y theta^ - K_D s, sliding variable s (6,), Y (6, 10), R (3, 3)).
    """
    _check_agent(s, obs, g)
    work = np.empty(_WRENCH)
    _direct_wrench_ws(s, obs, g, work)
    # R from unpack_observation: measured_pose_views' R must not outlive obs (matrix_view)
    return work[0:6], work[6:12], work[12:72].reshape((6, 10)), unpack_observation(obs)[1]


@njit
def _direct_command_ws(s: np.ndarray, obs: np.ndarray, g: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """``out (6,) <- direct_command(s, obs, g)`` (no allocation); work: :data:`COMMAND_WORK`."""
    _direct_wrench_ws(s, obs, g, work)
    R = measured_pose_views(obs)[0]
    F = vector_view(work, 0, 6)
    # arm = R r^ (in the order of mv)
    a0 = 0.0 + R[0, 0] * s[10] + R[0, 1] * s[11] + R[0, 2] * s[12]
    a1 = 0.0 + R[1, 0] * s[10] + R[1, 1] * s[11] + R[1, 2] * s[12]
    a2 = 0.0 + R[2, 0] * s[10] + R[2, 1] * s[11] + R[2, 2] * s[12]
    for k in range(6):
        out[k] = F[k]
    # torque of H(R, -r) F: t - (R r) x f
    out[3] -= a1 * F[2] - a2 * F[1]
    out[4] -= a2 * F[0] - a0 * F[2]
    out[5] -= a0 * F[1] - a1 * F[0]


@njit
def direct_command(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Commanded wrench u_i_cmd (6,) = H(R, -r^_i) F_i at the grasp point (inertial coordinates)."""
    _check_agent(s, obs, g)
    out = np.empty(6)
    _direct_command_ws(s, obs, g, out, np.empty(COMMAND_WORK))
    return out


@njit
def _all_finite(x: np.ndarray) -> bool:
    for k in range(x.shape[0]):
        if not np.isfinite(x[k]):
            return False
    return True


@njit
def _within(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, f: float) -> bool:
    """x inside [lo - f (hi - lo), hi + f (hi - lo)] coordinate-wise."""
    for k in range(x.shape[0]):
        width = hi[k] - lo[k]
        if x[k] < lo[k] - f * width or x[k] > hi[k] + f * width:
            return False
    return True


@njit
def _step_ratio(rate: np.ndarray, dt: float, lo: np.ndarray, hi: np.ndarray, f: float) -> float:
    """max_k |dt rate_k| / (f (hi_k - lo_k)): > 1 when one step would exceed the divergence bounds."""
    r = 0.0
    for k in range(rate.shape[0]):
        r = max(r, abs(dt * rate[k]) / (f * (hi[k] - lo[k])))
    return r


@njit
def _direct_rates_ws(s: np.ndarray, obs: np.ndarray, g: np.ndarray, th_dot: np.ndarray, r_dot: np.ndarray, work: np.ndarray) -> float:
    """:func:`direct_rates` into th_dot (10,), r_dot (3,); returns |s|. Uses work[0:_UPD_SCRATCH]."""
    _direct_wrench_ws(s, obs, g, work)
    R = measured_pose_views(obs)[0]
    F = vector_view(work, 0, 6)
    sv = vector_view(work, 6, 6)
    Y = matrix_view(work, 12, 6, 10)
    c = vector_view(work, _WRENCH, 10)
    mtv_into(Y, sv, c)
    for k in range(10):
        c[k] = -c[k]
    _natural_velocity_ws(vector_view(s, 0, 10), c, g[G_GAMMA], th_dot, vector_view(work, _RATES_SCRATCH, work.shape[0] - _RATES_SCRATCH))
    Y_r_T_into(R, F, sv, r_dot)
    for k in range(3):
        r_dot[k] = g[G_GR0 + k] * r_dot[k]
    acc = 0.0
    for k in range(6):
        acc += sv[k] * sv[k]
    return np.sqrt(acc)


@njit
def direct_rates(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> tuple:
    """Unprojected adaptation rates at (s, obs): (theta^_dot (10,) = -gamma g^-1 Y^T s,
    r^_dot (3,) = Gamma_r Y_r(R, F)^T s, |s|)."""
    _check_agent(s, obs, g)
    th_dot = np.empty(10)
    r_dot = np.empty(3)
    s_norm = _direct_rates_ws(s, obs, g, th_dot, r_dot, np.empty(_UPD_SCRATCH))
    return th_dot, r_dot, s_norm


@njit
def _direct_update_ws(
    s: np.ndarray, obs_prev: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, dt: float,
    work: np.ndarray,
) -> int:
    """:func:`direct_update` without allocation (shapes not checked); work: :data:`UPDATE_WORK`."""
    if g[G_ADAPT] == 0.0:
        return 0
    o = _UPD_SCRATCH
    th_dot, r_dot = vector_view(work, o, 10), vector_view(work, o + 10, 3)
    theta, r = vector_view(work, o + 13, 10), vector_view(work, o + 23, 3)
    th_new, r_new = vector_view(work, o + 26, 10), vector_view(work, o + 36, 3)
    scratch = vector_view(work, o + 39, work.shape[0] - (o + 39))
    s_norm = _direct_rates_ws(s, obs_prev, g, th_dot, r_dot, work)
    if s_norm < g[G_DEAD]:
        return 0
    if not (_all_finite(th_dot) and _all_finite(r_dot)):
        return 1
    for k in range(10):
        theta[k] = s[k]
    for k in range(3):
        r[k] = s[10 + k]
    tlo, thi, teps = vector_view(lo, 0, 10), vector_view(hi, 0, 10), vector_view(eps, 0, 10)
    rlo, rhi, reps = vector_view(lo, 10, 3), vector_view(hi, 10, 3), vector_view(eps, 10, 3)
    f = g[G_DIVF]
    if g[G_PROJ] != 0.0:
        # the box bounds the estimate whatever the rate; only shorten absurd rates (a step of more
        # than divergence_factor box widths) so the geodesic's linear algebra cannot overflow.
        # Positive scaling commutes with the projection, and it is inactive for any sane rate.
        scale = _step_ratio(th_dot, dt, tlo, thi, f)
        if scale > 1.0:
            for k in range(10):
                th_dot[k] = th_dot[k] / scale
        _project_theta_ws(theta, th_dot, tlo, thi, teps, th_dot, scratch)
        _theta_step_ws(theta, th_dot, dt, tlo, thi, teps, th_new, scratch)
        for k in range(3):
            r_new[k] = box_step1(r[k], project_diag1(r[k], r_dot[k], rlo[k], rhi[k], reps[k]), dt, rlo[k], rhi[k], reps[k])
    else:
        # unprojected: a single step longer than the divergence bounds is itself a divergence
        # (refused before any linear algebra, which it could overflow)
        if _step_ratio(th_dot, dt, tlo, thi, f) > 1.0 or _step_ratio(r_dot, dt, rlo, rhi, f) > 1.0:
            return 1
        if not _well_conditioned(theta, MIN_REL_EIG):
            return 2
        _spd_geodesic_step_ws(theta, th_dot, dt, th_new, scratch)
        for k in range(3):
            r_new[k] = r[k] + dt * r_dot[k]
    # theta_step only accepts well-conditioned candidates; the unprojected step must be checked
    if not _all_finite(th_new) or (g[G_PROJ] == 0.0 and not _well_conditioned(th_new, MIN_REL_EIG)):
        return 3
    if not _within(th_new, tlo, thi, f):
        return 4
    if not (_all_finite(r_new) and _within(r_new, rlo, rhi, f)):
        return 5
    for k in range(10):
        s[k] = th_new[k]
    for k in range(3):
        s[10 + k] = r_new[k]
    return 0


@njit
def direct_update(
    s: np.ndarray, obs_prev: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, dt: float,
) -> int:
    """Advance agent state s (13,) = [theta^_i, r^_i] in place over one control period dt [s].

    obs_prev (OBS_DIM,): the agent's observation at t_{k-1} (the one its previous command was
    computed from); g: packed gains; lo, hi, eps (13,): boxes of [theta, r] (theta's already
    scaled by alpha_i). Forward Euler over the period; geodesic step for theta^.

    Returns 0 if the update was accepted (or adaptation is off / inside the dead band), else a
    code of :data:`DIVERGENCE_REASONS`; s is then left unchanged.
    """
    _check_agent(s, obs_prev, g)
    if lo.shape[0] != STATE_DIM or hi.shape[0] != STATE_DIM or eps.shape[0] != STATE_DIM:
        raise ValueError("direct_update: lo, hi, eps must have shape (13,) ([theta, r])")
    return _direct_update_ws(s, obs_prev, g, lo, hi, eps, dt, np.empty(UPDATE_WORK))


@njit
def direct_team_step(
    S: np.ndarray, obs: np.ndarray, obs_prev: np.ndarray, started: bool, step: int, G: np.ndarray, LO: np.ndarray,
    HI: np.ndarray, EPS: np.ndarray, dt: float, frozen: np.ndarray, u_cmd: np.ndarray, work: np.ndarray,
) -> int:
    """One control step of the whole team (every agent's update, then its command) in one
    compiled call: what :class:`DirectAdaptiveController` does per step; the runner's loop calls
    it too.

    S (N, 13): states, advanced in place; obs (N, OBS_DIM) at t_k; obs_prev (N, OBS_DIM) at
    t_{k-1} (read if ``started``, then overwritten by obs); G, LO, HI, EPS: gains and bounds;
    frozen (N, 2) int: per agent the alarm code (0 = adapting) and the step at which it was
    raised, set here to (code, ``step``) when an update is rejected (that agent's adaptation is
    frozen from then on); u_cmd (N, 6): out, the commands; work: :data:`TEAM_WORK` scratch.
    Returns the number of agents frozen by this step.
    """
    n = S.shape[0]
    if (S.shape[1] != STATE_DIM or obs.shape[0] != n or obs.shape[1] != OBS_DIM or obs_prev.shape[0] != n
            or obs_prev.shape[1] != OBS_DIM or G.shape[0] != n or G.shape[1] != GAINS_DIM or LO.shape[0] != n
            or LO.shape[1] != STATE_DIM or HI.shape[0] != n or HI.shape[1] != STATE_DIM or EPS.shape[0] != n
            or EPS.shape[1] != STATE_DIM or frozen.shape[0] != n or u_cmd.shape[0] != n or work.shape[0] < TEAM_WORK):
        raise ValueError("direct_team_step: inconsistent shapes")
    new = 0
    for i in range(n):
        if started and frozen[i, 0] == 0:
            code = _direct_update_ws(row_view(S, i), row_view(obs_prev, i), row_view(G, i), row_view(LO, i), row_view(HI, i),
                                     row_view(EPS, i), dt, work)
            if code != 0:
                frozen[i, 0] = code
                frozen[i, 1] = step
                new += 1
        _direct_command_ws(row_view(S, i), row_view(obs, i), row_view(G, i), row_view(u_cmd, i), work)
    obs_prev[:, :] = obs
    return new


@njit
def policy_layout(n: int) -> tuple:
    """Offsets (float64 entries) of the arrays in the buffer of :func:`direct_policy_step` for n
    agents: (S, obs, obs_prev, G, LO, HI, EPS, work, size). Entry 0 is the ``started`` flag
    (0 or 1), entry 1 the period dt [s]."""
    o_s = 2
    o_obs = o_s + n * STATE_DIM
    o_prev = o_obs + n * OBS_DIM
    o_g = o_prev + n * OBS_DIM
    o_lo = o_g + n * GAINS_DIM
    o_hi = o_lo + n * STATE_DIM
    o_eps = o_hi + n * STATE_DIM
    o_work = o_eps + n * STATE_DIM
    return o_s, o_obs, o_prev, o_g, o_lo, o_hi, o_eps, o_work, o_work + TEAM_WORK


@njit
def direct_policy_step(buf: np.ndarray, frozen: np.ndarray, rows: tuple, u_cmd: np.ndarray) -> int:
    """:class:`DirectAdaptiveController`'s step: the rows (a tuple of the N agents' (OBS_DIM,)
    observations, in agent order) are copied into the buffer's obs, then :func:`direct_team_step`
    runs on the buffer's arrays (layout :func:`policy_layout`) with ``step = 0``; frozen (N, 2)
    int and u_cmd (N, 6) as there. Why a buffer: one dispatch of four arguments instead of
    thirteen plus a numpy copy of every row. Returns the team step's count of newly frozen
    agents, or -(i + 1) if row i has the wrong shape (nothing done)."""
    n = u_cmd.shape[0]
    o_s, o_obs, o_prev, o_g, o_lo, o_hi, o_eps, o_work, size = policy_layout(n)
    if buf.shape[0] != size or u_cmd.shape[1] != 6:
        raise ValueError("direct_policy_step: buffer or u_cmd of the wrong size")
    obs = matrix_view(buf, o_obs, n, OBS_DIM)
    bad = copy_observation_rows(rows, obs)
    if bad != 0:
        return -bad
    new = direct_team_step(matrix_view(buf, o_s, n, STATE_DIM), obs, matrix_view(buf, o_prev, n, OBS_DIM), buf[0] != 0.0, 0,
                           matrix_view(buf, o_g, n, GAINS_DIM), matrix_view(buf, o_lo, n, STATE_DIM),
                           matrix_view(buf, o_hi, n, STATE_DIM), matrix_view(buf, o_eps, n, STATE_DIM), buf[1], frozen, u_cmd,
                           vector_view(buf, o_work, TEAM_WORK))
    buf[0] = 1.0
    return new
