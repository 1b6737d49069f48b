"""The direct adaptive controller's law for one agent and for the team (compiled); the shells are in :mod:`controllers.direct`."""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.actuation import Y_r_T_into, grasp_map_inverse_mv_into
from coopmanip_env.compiled.control.geodesic import (
    MIN_REL_EIG,
    SPD_GEODESIC_STEP_WORK,
    THETA_STEP_WORK,
    WELL_CONDITIONED_WORK,
    _spd_geodesic_step_ws,
    _theta_step_ws,
    _well_conditioned,
)
from coopmanip_env.compiled.control.natural_gradient import NATURAL_VELOCITY_WORK, THETA_DIM, _natural_velocity_ws
from coopmanip_env.compiled.control.projection import PROJECT_THETA_WORK, _project_theta_ws, box_step1, project_diag1
from coopmanip_env.compiled.control.signals import (
    SIG_XDDOT_CMD,
    SIG_XDOT,
    SIG_XDOT_CMD,
    command_signals_tuple,
    measured_pose_views,
    unpack_observation,
)
from coopmanip_env.compiled.control.team_buffer import affine_offset, affine_size, offset_at, team_law_params
from coopmanip_env.compiled.dynamics import regressor_into
from coopmanip_env.compiled.jit import njit, njit_inline
from coopmanip_env.compiled.layout import Layout
from coopmanip_env.compiled.linalg import mtv_into
from coopmanip_env.compiled.views import block_matrix, block_vector, row_view, vector_view
from coopmanip_env.observation import OBS_DIM

# ---- declared layouts of an agent's vectors --------------------------------------------------
#: The estimates, in the order of the state vector and of the bounds lo, hi, eps.
_ESTIMATES = (("theta", THETA_DIM), ("r", 3))

#: An agent's state s = [theta^_i (10,), r^_i (3,)] (its share alpha_i theta, its grasp point [m]).
STATE = Layout("direct agent state", _ESTIMATES)
STATE_DIM = STATE.size()

#: The boxes (lo, hi) and boundary layers (eps) of [theta, r] (theta's already scaled by alpha_i).
BOUNDS = Layout("direct estimate bounds", _ESTIMATES)
BOUNDS_DIM = BOUNDS.size()

#: An agent's packed gains: alpha_i, k_p, k_s [1/s], gamma, the diagonals of K_D (6,) and
#: Gamma_r (3,), the dead band on |s|, the projection and adaptation flags (1.0 / 0.0) and the
#: divergence factor.
GAINS = Layout("direct gains", [
    ("alpha", 1), ("k_p", 1), ("k_s", 1), ("gamma", 1), ("k_d", 6), ("gamma_r", 3), ("dead_band", 1),
    ("projection", 1), ("adapt", 1), ("divergence_factor", 1),
])
GAINS_DIM = GAINS.size()

# the blocks the kernels read
STATE_THETA, STATE_R = STATE["theta"], STATE["r"]
BOUND_THETA, BOUND_R = BOUNDS["theta"], BOUNDS["r"]
GAIN_K_D, GAIN_GAMMA_R = GAINS["k_d"], GAINS["gamma_r"]

# slices and indices for Python code (the shells and the runner)
THETA, R_HAT = STATE_THETA.slice, STATE_R.slice
G_ALPHA, G_KP, G_KS, G_GAMMA = (GAINS[k].offset for k in ("alpha", "k_p", "k_s", "gamma"))
G_KD, G_GR = GAIN_K_D.slice, GAIN_GAMMA_R.slice
G_DEAD, G_PROJ, G_ADAPT, G_DIVF = (GAINS[k].offset for k in ("dead_band", "projection", "adapt", "divergence_factor"))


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
# Declared scratch of the allocation-free kernels ``_*_ws(..., work)`` (float64 entries; nothing is
# kept in it between calls); the public kernels allocate one buffer per call, the team law one for
# the whole team.
#: :func:`_direct_wrench_ws`: F = Y theta^ - K_D s, the sliding variable s, the regressor Y, and
#: the reference velocity and acceleration xdot_r, xddot_r.
WRENCH_SCRATCH = Layout("direct wrench scratch", [
    ("F", 6), ("s", 6), ("Y", (6, THETA_DIM)), ("xdot_r", 6), ("xddot_r", 6),
])
WRENCH_WORK = WRENCH_SCRATCH.size()

#: :func:`_direct_rates_ws`: the wrench's scratch, c = -Y^T s, the natural velocity's scratch.
RATES_SCRATCH = Layout("direct rates scratch", [
    ("wrench", WRENCH_WORK), ("c", THETA_DIM), ("natural_velocity", NATURAL_VELOCITY_WORK),
])
RATES_WORK = RATES_SCRATCH.size()

#: :func:`_direct_update_ws`: the rates' scratch, the rates, the estimates before and after the
#: step, then the nested kernels' scratch (projection, theta step, geodesic step, J test).
UPDATE_SCRATCH = Layout("direct update scratch", [
    ("rates", RATES_WORK), ("theta_dot", THETA_DIM), ("r_dot", 3), ("theta", THETA_DIM), ("r", 3),
    ("theta_new", THETA_DIM), ("r_new", 3),
    ("nested", max(PROJECT_THETA_WORK, THETA_STEP_WORK, SPD_GEODESIC_STEP_WORK, WELL_CONDITIONED_WORK)),
])
UPDATE_WORK = UPDATE_SCRATCH.size()

#: :func:`_direct_command_ws`: the wrench's scratch.
COMMAND_SCRATCH = Layout("direct command scratch", [("wrench", WRENCH_WORK)])
COMMAND_WORK = COMMAND_SCRATCH.size()

_WR_F, _WR_S, _WR_Y, _WR_XDOT_R, _WR_XDDOT_R = (WRENCH_SCRATCH[k] for k in ("F", "s", "Y", "xdot_r", "xddot_r"))
_RT_WRENCH, _RT_C, _RT_NESTED = (RATES_SCRATCH[k] for k in ("wrench", "c", "natural_velocity"))
_UPD_RATES, _UPD_THETA_DOT, _UPD_R_DOT, _UPD_THETA, _UPD_R, _UPD_THETA_NEW, _UPD_R_NEW, _UPD_NESTED = (
    UPDATE_SCRATCH[k] for k in ("rates", "theta_dot", "r_dot", "theta", "r", "theta_new", "r_new", "nested"))
_CMD_WRENCH = COMMAND_SCRATCH["wrench"]
_SL_F, _SL_S, _SL_Y = _WR_F.slice, _WR_S.slice, _WR_Y.slice


#: scratch of the team law (:func:`direct_law_update`, :func:`direct_law_command`), one for every agent
TEAM_WORK = max(UPDATE_WORK, COMMAND_WORK)


@njit
def _direct_wrench_ws(s: np.ndarray, obs: np.ndarray, g: np.ndarray, work: np.ndarray) -> None:
    """F = Y theta^ - K_D s, the sliding variable s and Y (6, 10) into their blocks of work
    (:data:`WRENCH_SCRATCH`, with xdot_r and xddot_r); no allocation."""
    R, v, w = measured_pose_views(obs)
    cs = command_signals_tuple(obs, g[G_KP], g[G_KS])  # xdot, xdot_r, xddot_r, p~, sigma~
    theta = block_vector(s, STATE_THETA)
    k_d = block_vector(g, GAIN_K_D)
    F = block_vector(work, _WR_F)
    sv = block_vector(work, _WR_S)
    Y = block_matrix(work, _WR_Y)
    xdot_r = block_vector(work, _WR_XDOT_R)
    xddot_r = block_vector(work, _WR_XDDOT_R)
    for k in range(6):
        xdot_r[k] = cs[SIG_XDOT_CMD + k]
        xddot_r[k] = cs[SIG_XDDOT_CMD + k]
        sv[k] = cs[SIG_XDOT + k] - cs[SIG_XDOT_CMD + k]
    regressor_into(R, v, w, xddot_r, xdot_r, Y)
    for i in range(6):
        acc = 0.0
        for l in range(THETA_DIM):
            acc += Y[i, l] * theta[l]
        F[i] = acc - k_d[i] * sv[i]


@njit
def _check_agent(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> None:
    if s.shape[0] != STATE_DIM or obs.shape[0] != OBS_DIM or g.shape[0] != GAINS_DIM:
        raise ValueError("direct controller: need s (STATE_DIM,), obs (OBS_DIM,) and packed gains (GAINS_DIM,)")


@njit
def direct_wrench(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> tuple:
    """The wanted wrench at P and its ingredients for agent state s (13,) at observation obs.

    Returns (F (6,) = Y theta^ - K_D s, sliding variable s (6,), Y (6, 10), R (3, 3)).
    """
    _check_agent(s, obs, g)
    work = np.empty(WRENCH_WORK)
    _direct_wrench_ws(s, obs, g, work)
    # R from unpack_observation: measured_pose_views' R must not outlive obs (matrix_view)
    return work[_SL_F], work[_SL_S], work[_SL_Y].reshape((_WR_Y.rows, _WR_Y.cols)), unpack_observation(obs)[1]


@njit
def _direct_command_ws(s: np.ndarray, obs: np.ndarray, g: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """``out (6,) <- direct_command(s, obs, g)`` (no allocation); work: :data:`COMMAND_WORK`."""
    wrench = block_vector(work, _CMD_WRENCH)
    _direct_wrench_ws(s, obs, g, wrench)
    R = measured_pose_views(obs)[0]
    grasp_map_inverse_mv_into(R, block_vector(s, STATE_R), block_vector(wrench, _WR_F), out)  # H(R, -r^) F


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
    """True iff x lies inside [lo - f (hi - lo), hi + f (hi - lo)] coordinate-wise."""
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
def _direct_rates_ws(s: np.ndarray, obs: np.ndarray, g: np.ndarray, th_dot: np.ndarray, r_dot: np.ndarray,
                     work: np.ndarray) -> float:
    """:func:`direct_rates` into th_dot (10,), r_dot (3,); returns |s|. work: :data:`RATES_WORK`."""
    wrench = block_vector(work, _RT_WRENCH)
    _direct_wrench_ws(s, obs, g, wrench)
    R = measured_pose_views(obs)[0]
    F = block_vector(wrench, _WR_F)
    sv = block_vector(wrench, _WR_S)
    Y = block_matrix(wrench, _WR_Y)
    c = block_vector(work, _RT_C)
    mtv_into(Y, sv, c)
    for k in range(THETA_DIM):
        c[k] = -c[k]
    _natural_velocity_ws(block_vector(s, STATE_THETA), c, g[G_GAMMA], th_dot, block_vector(work, _RT_NESTED))
    Y_r_T_into(R, F, sv, r_dot)
    gamma_r = block_vector(g, GAIN_GAMMA_R)
    for k in range(3):
        r_dot[k] = gamma_r[k] * r_dot[k]
    acc = 0.0
    for k in range(6):
        acc += sv[k] * sv[k]
    return np.sqrt(acc)


@njit
def direct_rates(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> tuple:
    """Unprojected adaptation rates at (s, obs): (theta^_dot (10,) = -gamma g^-1 Y^T s,
    r^_dot (3,) = Gamma_r Y_r(R, F)^T s, |s|)."""
    _check_agent(s, obs, g)
    th_dot = np.empty(THETA_DIM)
    r_dot = np.empty(STATE_R.size)
    s_norm = _direct_rates_ws(s, obs, g, th_dot, r_dot, np.empty(RATES_WORK))
    return th_dot, r_dot, s_norm


@njit
def _direct_update_ws(
    s: np.ndarray, obs_prev: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, dt: float,
    work: np.ndarray,
) -> int:
    """:func:`direct_update` without allocation (shapes not checked); work: :data:`UPDATE_WORK`."""
    if g[G_ADAPT] == 0.0:
        return 0
    th_dot, r_dot = block_vector(work, _UPD_THETA_DOT), block_vector(work, _UPD_R_DOT)
    theta, r = block_vector(work, _UPD_THETA), block_vector(work, _UPD_R)
    th_new, r_new = block_vector(work, _UPD_THETA_NEW), block_vector(work, _UPD_R_NEW)
    scratch = block_vector(work, _UPD_NESTED)
    s_norm = _direct_rates_ws(s, obs_prev, g, th_dot, r_dot, block_vector(work, _UPD_RATES))
    if s_norm < g[G_DEAD]:
        return 0
    if not (_all_finite(th_dot) and _all_finite(r_dot)):
        return 1
    s_theta, s_r = block_vector(s, STATE_THETA), block_vector(s, STATE_R)
    for k in range(THETA_DIM):
        theta[k] = s_theta[k]
    for k in range(3):
        r[k] = s_r[k]
    tlo, thi, teps = block_vector(lo, BOUND_THETA), block_vector(hi, BOUND_THETA), block_vector(eps, BOUND_THETA)
    rlo, rhi, reps = block_vector(lo, BOUND_R), block_vector(hi, BOUND_R), block_vector(eps, BOUND_R)
    f = g[G_DIVF]
    if g[G_PROJ] != 0.0:
        # the box bounds the estimate whatever the rate; only shorten absurd rates (a step of more
        # than divergence_factor box widths) so the geodesic's linear algebra cannot overflow.
        # Positive scaling commutes with the projection, and it is inactive for any sane rate.
        scale = _step_ratio(th_dot, dt, tlo, thi, f)
        if scale > 1.0:
            for k in range(THETA_DIM):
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
        if not _well_conditioned(theta, MIN_REL_EIG, scratch):
            return 2
        _spd_geodesic_step_ws(theta, th_dot, dt, th_new, scratch)
        for k in range(3):
            r_new[k] = r[k] + dt * r_dot[k]
    # theta_step only accepts well-conditioned candidates; the unprojected step must be checked
    if not _all_finite(th_new) or (g[G_PROJ] == 0.0 and not _well_conditioned(th_new, MIN_REL_EIG, scratch)):
        return 3
    if not _within(th_new, tlo, thi, f):
        return 4
    if not (_all_finite(r_new) and _within(r_new, rlo, rhi, f)):
        return 5
    for k in range(THETA_DIM):
        s_theta[k] = th_new[k]
    for k in range(3):
        s_r[k] = r_new[k]
    return 0


@njit
def direct_update(
    s: np.ndarray, obs_prev: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, dt: float,
) -> int:
    """Advance agent state s (13,) = [theta^_i, r^_i] in place over one control period dt [s].

    obs_prev (OBS_DIM,): the agent's observation at t_{k-1} (the one its previous command was
    computed from); g: packed gains; lo, hi, eps (BOUNDS_DIM,): boxes of [theta, r] (theta's
    already scaled by alpha_i). Forward Euler over the period; geodesic step for theta^.

    Returns 0 if the update was accepted (or adaptation is off / inside the dead band), else a
    code of :data:`DIVERGENCE_REASONS`; s is then left unchanged.
    """
    _check_agent(s, obs_prev, g)
    if lo.shape[0] != BOUNDS_DIM or hi.shape[0] != BOUNDS_DIM or eps.shape[0] != BOUNDS_DIM:
        raise ValueError("direct_update: lo, hi, eps must have shape (BOUNDS_DIM,) ([theta, r])")
    return _direct_update_ws(s, obs_prev, g, lo, hi, eps, dt, np.empty(UPDATE_WORK))


# ---------------------------------------------------------------------------------------------
# The team law as a compiled law (the protocol of controllers.protocol): update, then command
# ---------------------------------------------------------------------------------------------
#: One agent's part of the law state: its state s (:data:`STATE`), its blocks named as the
#: runner's traces name them (theta_hat, r_hat).
LAW_AGENT_FIELDS = tuple((f"{name}_hat", STATE[name].size) for name in STATE.names)


def law_state_layout(n: int) -> Layout:
    """The law state of :func:`direct_law_update` for a team of n agents: the kernels' scratch,
    the observations of the last step (n, OBS_DIM), each agent's ``alarm`` (n, 2) (the code of its
    rejected update, 0 while it adapts, and the time [s] of the observation at which it was
    rejected: it adapts no more), then per agent its state s (:data:`LAW_AGENT_FIELDS`)."""
    return Layout(f"direct law state ({n} agents)", [("work", TEAM_WORK), ("obs_prev", (n, OBS_DIM)), ("alarm", (n, 2))],
                  per_agent=LAW_AGENT_FIELDS)


#: The law's constants: the period dt [s], then per agent its packed gains (:data:`GAINS`) and
#: the bounds lo, hi, eps of its estimates (:data:`BOUNDS`).
LAW_PARAMS = team_law_params("direct law parameters", GAINS_DIM, BOUNDS_DIM)


# (base, per agent) of each block's offset in the law state (team_buffer); the agents' parts
# follow the fixed blocks (Layout): they start at the fixed part's size (affine_size counts only
# the fixed blocks, Layout.size() being the size for 0 agents)
_LS_WORK, _LS_OBS_PREV, _LS_ALARM = (affine_offset(law_state_layout, b) for b in ("work", "obs_prev", "alarm"))
_LS_AGENTS = affine_size(law_state_layout)
_LP_DT = LAW_PARAMS["dt"].offset
_LP_AGENT0, _LP_AGENT = LAW_PARAMS.fixed_size, LAW_PARAMS.agent_size
_LP_GAINS, _LP_LO, _LP_HI, _LP_EPS = (LAW_PARAMS.agent_block(b).offset for b in ("gains", "lo", "hi", "eps"))
assert law_state_layout(3).agent_size == STATE_DIM


@njit_inline
def _law_offsets(state: np.ndarray, params: np.ndarray, obs: np.ndarray) -> tuple:
    """(work, obs_prev, alarm, agent 0) offsets in the law state of the team of ``obs``
    (N, OBS_DIM); ValueError if the sizes do not describe that team."""
    n = obs.shape[0]
    o_agents = offset_at(n, _LS_AGENTS)
    if state.shape[0] != o_agents + n * STATE_DIM or params.shape[0] != _LP_AGENT0 + n * _LP_AGENT or obs.shape[1] != OBS_DIM:
        raise ValueError("direct law: state, params or obs (N, OBS_DIM) do not describe the same team")
    return offset_at(n, _LS_WORK), offset_at(n, _LS_OBS_PREV), offset_at(n, _LS_ALARM), o_agents


@njit
def direct_law_update(state: np.ndarray, params: np.ndarray, obs: np.ndarray, k: int) -> int:
    """Every agent's update at control step k (the module doc's discrete time), for the team.

    state: the law state (:func:`law_state_layout`), advanced in place; params:
    :data:`LAW_PARAMS`; obs (N, OBS_DIM): the observations of step k. k == 0 (the first call
    after reset): nothing to integrate yet. An agent whose update is rejected keeps its last
    accepted estimates and records (code, time of obs) in its alarm row; it adapts no more.
    Then obs becomes the previous observation. Returns 0, or the code (:data:`DIVERGENCE_REASONS`)
    of the first update rejected at this step.
    """
    n = obs.shape[0]
    o_work, o_prev, o_alarm, o_agents = _law_offsets(state, params, obs)
    work = vector_view(state, o_work, TEAM_WORK)
    first = 0
    if k > 0:
        dt = params[_LP_DT]
        for i in range(n):
            if state[o_alarm + 2 * i] != 0.0:
                continue
            p = _LP_AGENT0 + i * _LP_AGENT
            code = _direct_update_ws(vector_view(state, o_agents + i * STATE_DIM, STATE_DIM),
                                     vector_view(state, o_prev + i * OBS_DIM, OBS_DIM),
                                     vector_view(params, p + _LP_GAINS, GAINS_DIM),
                                     vector_view(params, p + _LP_LO, BOUNDS_DIM), vector_view(params, p + _LP_HI, BOUNDS_DIM),
                                     vector_view(params, p + _LP_EPS, BOUNDS_DIM), dt, work)
            if code != 0:
                state[o_alarm + 2 * i] = code
                state[o_alarm + 2 * i + 1] = obs[i, 0]
                if first == 0:
                    first = code
    for i in range(n):
        for j in range(OBS_DIM):
            state[o_prev + i * OBS_DIM + j] = obs[i, j]
    return first


@njit
def direct_law_command(state: np.ndarray, params: np.ndarray, obs: np.ndarray, u_out: np.ndarray) -> int:
    """u_out (N, 6) <- every agent's commanded wrench at obs (N, OBS_DIM), from the state
    :func:`direct_law_update` left. Returns 0 (no alarm)."""
    n = obs.shape[0]
    o_work, _o_prev, _o_alarm, o_agents = _law_offsets(state, params, obs)
    if u_out.shape[0] != n or u_out.shape[1] != 6:
        raise ValueError("direct_law_command: u_out must be (N, 6)")
    work = vector_view(state, o_work, TEAM_WORK)
    for i in range(n):
        _direct_command_ws(vector_view(state, o_agents + i * STATE_DIM, STATE_DIM), row_view(obs, i),
                           vector_view(params, _LP_AGENT0 + i * _LP_AGENT + _LP_GAINS, GAINS_DIM), row_view(u_out, i), work)
    return 0
