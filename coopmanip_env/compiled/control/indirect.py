"""The indirect adaptive controller's law for one agent and for the team (compiled); the shells are in :mod:`controllers.indirect`."""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.actuation import (
    Hbar,
    Hbar_mv_into,
    Hbar_solve_into,
    Y_rho_T_into,
)
from coopmanip_env.compiled.control.adaptation import (
    NATURAL_VELOCITY_WORK,
    PROJECT_THETA_WORK,
    THETA_STEP_WORK,
    _natural_velocity_ws,
    _project_theta_ws,
    _theta_step_ws,
    box_step1,
    project_diag1,
)
from coopmanip_env.compiled.control.signals import (
    command_signals_tuple,
    copy_observation_rows,
    measured_pose_views,
)
from coopmanip_env.compiled.dynamics import (
    coriolis_matrix,
    coriolis_matrix_into,
    mass_matrix,
    mass_matrix_into,
    mass_matrix_solve_into,
    regressor_into,
)
from coopmanip_env.compiled.jit import njit
from coopmanip_env.compiled.linalg import gauss_solve_into, mtv_into, mv, solve_small
from coopmanip_env.compiled.views import matrix_view, row_view, vector_view
from coopmanip_env.observation import OBS, OBS_DIM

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


G_KOBS0, G_N0, G_T0, G_UPS0 = G_KOBS.start, G_N.start, G_T.start, G_UPS.start


GAINS_DIM = 31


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


# Scratch sizes (float64 entries) of the allocation-free kernels ``_*_ws(..., work)``. The public
# kernels allocate one such buffer per call; the team step passes one buffer for every agent.
OBSERVER_WORK = 36 + 42 + 6 + 36


_UPD_SCRATCH = 123  # offset of the nested kernels' scratch in _indirect_update_ws's work


UPDATE_WORK = _UPD_SCRATCH + max(OBSERVER_WORK, NATURAL_VELOCITY_WORK, PROJECT_THETA_WORK, THETA_STEP_WORK)


COMMAND_WORK = 36 + 36 + 6 + 6 + 18


#: scratch of :func:`indirect_team_step`
TEAM_WORK = max(UPDATE_WORK, COMMAND_WORK)


_U = OBS.slices["u"].start


@njit
def _observer_step_rate_ws(
    s: np.ndarray, R: np.ndarray, v: np.ndarray, w: np.ndarray, xdot: np.ndarray, u: np.ndarray, g: np.ndarray, dt: float,
    out: np.ndarray, work: np.ndarray,
) -> None:
    """``out (6,) <- observer_step_rate(...)`` (no allocation); work: :data:`OBSERVER_WORK`."""
    theta = vector_view(s, 6, 10)
    C = matrix_view(work, 0, 6, 6)
    B = matrix_view(work, 36, 6, 7)  # [C + K_obs | rhs], overwritten by M^-1 [C + K_obs | rhs]
    rhs = vector_view(work, 78, 6)
    coriolis_matrix_into(R, v, w, theta, C)
    # rhs = Hbar u - C xi - K_obs (xi - alpha xdot), in the operation order of the array form
    Hbar_mv_into(R, vector_view(s, 16, 6), vector_view(s, 22, 9), u, rhs)
    alpha = g[G_ALPHA]
    for i in range(6):
        cx = 0.0
        for l in range(6):
            cx += C[i, l] * s[l]  # s[0:6] = xi
        rhs[i] = (rhs[i] - cx) - g[G_KOBS0 + i] * (s[i] - alpha * xdot[i])
    for i in range(6):
        for j in range(6):
            B[i, j] = C[i, j] + g[G_KOBS0 + j] if i == j else C[i, j]
        B[i, 6] = rhs[i]
    # one block solve with M (no 6x6 factorisation) serves the stiffness test
    # Z = M^-1 (C + K_obs) (six columns) and the explicit rate M^-1 rhs (the seventh)
    if not mass_matrix_solve_into(R, theta, B):
        raise np.linalg.LinAlgError("Matrix is singular.")
    stiff = 0.0
    for i in range(6):
        row = 0.0
        for j in range(6):
            row += abs(B[i, j])
        stiff = max(stiff, row)
    if dt * stiff <= MAX_EXPLICIT_OBSERVER_STEP:
        for i in range(6):
            out[i] = B[i, 6]
        return
    # stiff (rare): linearly implicit Euler, (M + dt (C + K_obs)) rate = rhs, by elimination
    M = matrix_view(work, 84, 6, 6)
    X = matrix_view(work, 36, 6, 1)
    mass_matrix_into(R, theta, M)
    for i in range(6):
        for j in range(6):
            M[i, j] = M[i, j] + dt * (C[i, j] + g[G_KOBS0 + j] if i == j else C[i, j])
        X[i, 0] = rhs[i]
    if not gauss_solve_into(M, X):
        raise np.linalg.LinAlgError("Matrix is singular.")
    for i in range(6):
        out[i] = X[i, 0]


@njit
def observer_step_rate(
    s: np.ndarray, R: np.ndarray, v: np.ndarray, w: np.ndarray, xdot: np.ndarray, u: np.ndarray, g: np.ndarray, dt: float,
) -> np.ndarray:
    """The rate (6,) by which xi_i is advanced over one period dt: ``xi_i <- xi_i + dt * rate``.

    :func:`observer_rate` (forward Euler) unless the observer is stiff for this dt
    (``dt ||M^-1 (C + K_obs)||_inf > MAX_EXPLICIT_OBSERVER_STEP``); then the linearly implicit
    Euler rate ``(M + dt (C + K_obs))^-1 (Hbar u - C xi - K_obs (xi - alpha xdot))``.
    s (31,), R (3, 3), v, w (3,), xdot (6,) = [v; w], u (6,), g packed gains, dt [s].
    """
    out = np.empty(6)
    _observer_step_rate_ws(s, R, v, w, xdot, u, g, dt, out, np.empty(OBSERVER_WORK))
    return out


@njit
def _check_agent(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> None:
    if s.shape[0] != STATE_DIM or obs.shape[0] != OBS_DIM or g.shape[0] != GAINS_DIM:
        raise ValueError("indirect controller: need s (31,), obs (OBS_DIM,) and packed gains (31,)")


@njit
def _check_bounds(lo: np.ndarray, hi: np.ndarray, eps: np.ndarray) -> None:
    if lo.shape[0] != 25 or hi.shape[0] != 25 or eps.shape[0] != 25:
        raise ValueError("indirect_update: lo, hi, eps must have shape (25,) ([theta, lambda, rho])")


@njit
def _indirect_update_ws(
    s: np.ndarray, obs_prev: np.ndarray, u: np.ndarray, xi_sum_prev: np.ndarray,
    g: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, dt: float, work: np.ndarray,
) -> None:
    """:func:`indirect_update` without allocation; work: :data:`UPDATE_WORK` (shapes not checked)."""
    R, v, w = measured_pose_views(obs_prev)
    xdot = vector_view(work, 0, 6)
    xi = vector_view(work, 6, 6)
    xi_dot = vector_view(work, 12, 6)
    xi_err = vector_view(work, 18, 6)
    b = vector_view(work, 24, 10)
    nat = vector_view(work, 34, 10)
    th_dot = vector_view(work, 44, 10)
    Y = matrix_view(work, 54, 6, 10)
    yr = vector_view(work, 114, 9)
    scratch = vector_view(work, _UPD_SCRATCH, work.shape[0] - _UPD_SCRATCH)
    for k in range(3):
        xdot[k] = v[k]
        xdot[3 + k] = w[k]
    for k in range(6):
        xi[k] = s[k]
    _observer_step_rate_ws(s, R, v, w, xdot, u, g, dt, xi_dot, scratch)
    for k in range(6):
        xi_err[k] = xi_sum_prev[k] - xdot[k]
    # inertial parameters: natural gradient, projection, geodesic step (stays consistent); the
    # step writes s[THETA] in place (theta_step reads theta only before its first write)
    regressor_into(R, v, w, xi_dot, xi, Y)
    mtv_into(Y, xi_err, b)
    theta = vector_view(s, 6, 10)
    tlo, thi, teps = vector_view(lo, 0, 10), vector_view(hi, 0, 10), vector_view(eps, 0, 10)
    _natural_velocity_ws(theta, b, g[G_GAMMA], nat, scratch)
    _project_theta_ws(theta, nat, tlo, thi, teps, th_dot, scratch)
    _theta_step_ws(theta, th_dot, dt, tlo, thi, teps, theta, scratch)
    # efficiencies and grasp offsets: projected rate and clipped Euler step, coordinate by coordinate
    for k in range(6):
        j = 16 + k
        rate = project_diag1(s[j], (-g[G_T0 + k] * u[k]) * xi_err[k], lo[10 + k], hi[10 + k], eps[10 + k])
        s[j] = box_step1(s[j], rate, dt, lo[10 + k], hi[10 + k], eps[10 + k])
    Y_rho_T_into(R, u, xi_err, yr)
    for k in range(9):
        j = 22 + k
        rate = project_diag1(s[j], -g[G_UPS0 + k] * yr[k], lo[16 + k], hi[16 + k], eps[16 + k])
        s[j] = box_step1(s[j], rate, dt, lo[16 + k], hi[16 + k], eps[16 + k])
    for k in range(6):
        s[k] = xi[k] + dt * xi_dot[k]


@njit
def indirect_update(
    s: np.ndarray, obs_prev: np.ndarray, u: np.ndarray, xi_sum_prev: np.ndarray,
    g: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, dt: float,
) -> None:
    """Advance agent state s (31,) in place over one period dt [s] (step 1 of the module doc).

    obs_prev (OBS_DIM,): the agent's observation at t_{k-1}; u (6,): the wrench its actuator
    produced over [t_{k-1}, t_k]; xi_sum_prev (6,): the leader's broadcast at t_{k-1};
    g: packed gains (31,); lo, hi, eps (25,): bounds of [theta, lambda, rho].
    """
    _check_agent(s, obs_prev, g)
    _check_bounds(lo, hi, eps)
    if u.shape[0] != 6 or xi_sum_prev.shape[0] != 6:
        raise ValueError("indirect_update: u and xi_sum_prev must have shape (6,)")
    _indirect_update_ws(s, obs_prev, u, xi_sum_prev, g, lo, hi, eps, dt, np.empty(UPDATE_WORK))


@njit
def _indirect_command_ws(s: np.ndarray, obs: np.ndarray, g: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """``out (6,) <- indirect_command(s, obs, g)`` (no allocation); work: :data:`COMMAND_WORK`."""
    R, v, w = measured_pose_views(obs)
    cs = command_signals_tuple(obs, g[G_KP], g[G_KS])  # xdot, xdot_cmd, xddot_cmd, p~, sigma~
    theta = vector_view(s, 6, 10)
    M = matrix_view(work, 0, 6, 6)
    C = matrix_view(work, 36, 6, 6)
    a = vector_view(work, 72, 6)
    y = vector_view(work, 78, 6)
    sig = vector_view(work, 84, 18)
    for k in range(18):
        sig[k] = cs[k]
    mass_matrix_into(R, theta, M)
    coriolis_matrix_into(R, v, w, theta, C)
    alpha = g[G_ALPHA]
    # y = C xi + K_obs (xi - alpha xdot) + M (alpha xddot_cmd - N z), z = xi - alpha xdot_cmd
    for j in range(6):
        z = s[j] - alpha * sig[6 + j]
        a[j] = alpha * sig[12 + j] - g[G_N0 + j] * z
    for i in range(6):
        cx = 0.0
        ma = 0.0
        for l in range(6):
            cx += C[i, l] * s[l]
            ma += M[i, l] * a[l]
        y[i] = (cx + g[G_KOBS0 + i] * (s[i] - alpha * sig[i])) + ma
    Hbar_solve_into(R, vector_view(s, 16, 6), vector_view(s, 22, 9), y, out)


@njit
def indirect_command(s: np.ndarray, obs: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Commanded wrench u_i_cmd (6,) of agent state s (31,) at observation obs (control law (20))."""
    _check_agent(s, obs, g)
    out = np.empty(6)
    _indirect_command_ws(s, obs, g, out, np.empty(COMMAND_WORK))
    return out


@njit
def indirect_team_step(
    S: np.ndarray, obs: np.ndarray, obs_prev: np.ndarray, started: bool, xi_sum: np.ndarray, messages: np.ndarray,
    broadcast: np.ndarray, G: np.ndarray, LO: np.ndarray, HI: np.ndarray, EPS: np.ndarray, dt: float,
    u_cmd: np.ndarray, work: np.ndarray,
) -> None:
    """One control step of the whole team with the ideal leader (steps 1-3 of the module doc):
    what :class:`IndirectAdaptiveController` does per step, in one compiled call; the runner's
    loop calls it too.

    S (N, 31): every agent's state, advanced in place; obs (N, OBS_DIM): the observations at
    t_k; obs_prev (N, OBS_DIM): those at t_{k-1} (read if ``started``, then overwritten by obs);
    xi_sum (6,): the broadcast of t_{k-1} in, that of t_k out; messages (N, 6), broadcast (6,):
    out, the leader's record (each ``xi_i`` sent, and their sum); G (N, 31), LO, HI, EPS (N, 25):
    gains and bounds; u_cmd (N, 6): out, the commanded wrenches; work: :data:`TEAM_WORK`
    scratch. ``started`` False (the first step after reset): no update, commands only.
    """
    n = S.shape[0]
    if (S.shape[1] != STATE_DIM or obs.shape[0] != n or obs.shape[1] != OBS_DIM or obs_prev.shape[0] != n
            or obs_prev.shape[1] != OBS_DIM or G.shape[0] != n or G.shape[1] != GAINS_DIM or LO.shape[0] != n
            or LO.shape[1] != 25 or HI.shape[0] != n or HI.shape[1] != 25 or EPS.shape[0] != n or EPS.shape[1] != 25
            or messages.shape[0] != n or u_cmd.shape[0] != n or xi_sum.shape[0] != 6 or work.shape[0] < TEAM_WORK):
        raise ValueError("indirect_team_step: inconsistent shapes")
    if started:
        for i in range(n):
            _indirect_update_ws(row_view(S, i), row_view(obs_prev, i), vector_view(row_view(obs, i), _U, 6), xi_sum, row_view(G, i),
                                row_view(LO, i), row_view(HI, i), row_view(EPS, i), dt, work)
        # the leader: xi = sum_i xi_i, summed in agent order (as np.sum over the messages)
        for k in range(6):
            xi_sum[k] = 0.0
        for i in range(n):
            for k in range(6):
                xi_sum[k] += S[i, k]
    for i in range(n):
        for k in range(6):
            messages[i, k] = S[i, k]
    for k in range(6):
        broadcast[k] = xi_sum[k]
    for i in range(n):
        _indirect_command_ws(row_view(S, i), row_view(obs, i), row_view(G, i), row_view(u_cmd, i), work)
    obs_prev[:, :] = obs


@njit
def policy_layout(n: int) -> tuple:
    """Offsets (float64 entries) of the arrays in the buffer of :func:`indirect_policy_step` for
    n agents: (S, obs, obs_prev, xi_sum, messages, broadcast, G, LO, HI, EPS, work, size).
    Entry 0 is the ``started`` flag (0 or 1), entry 1 the period dt [s]."""
    o_s = 2
    o_obs = o_s + n * STATE_DIM
    o_prev = o_obs + n * OBS_DIM
    o_xi = o_prev + n * OBS_DIM
    o_msg = o_xi + 6
    o_bc = o_msg + 6 * n
    o_g = o_bc + 6
    o_lo = o_g + n * GAINS_DIM
    o_hi = o_lo + 25 * n
    o_eps = o_hi + 25 * n
    o_work = o_eps + 25 * n
    return o_s, o_obs, o_prev, o_xi, o_msg, o_bc, o_g, o_lo, o_hi, o_eps, o_work, o_work + TEAM_WORK


@njit
def indirect_policy_step(buf: np.ndarray, rows: tuple, u_cmd: np.ndarray) -> int:
    """:class:`IndirectAdaptiveController`'s step with the ideal leader: the rows (a tuple of the
    N agents' (OBS_DIM,) observations, in agent order) are copied into the buffer's obs, then
    :func:`indirect_team_step` runs on the buffer's arrays (layout :func:`policy_layout`);
    u_cmd (N, 6): out. Why a buffer: one dispatch of three arguments instead of fourteen plus a
    numpy copy of every row (~3 us of Python glue per step). Returns 0, or i + 1 if row i has
    the wrong shape (nothing done)."""
    n = u_cmd.shape[0]
    o_s, o_obs, o_prev, o_xi, o_msg, o_bc, o_g, o_lo, o_hi, o_eps, o_work, size = policy_layout(n)
    if buf.shape[0] != size or u_cmd.shape[1] != 6:
        raise ValueError("indirect_policy_step: buffer or u_cmd of the wrong size")
    obs = matrix_view(buf, o_obs, n, OBS_DIM)
    bad = copy_observation_rows(rows, obs)
    if bad != 0:
        return bad
    indirect_team_step(matrix_view(buf, o_s, n, STATE_DIM), obs, matrix_view(buf, o_prev, n, OBS_DIM), buf[0] != 0.0,
                       vector_view(buf, o_xi, 6), matrix_view(buf, o_msg, n, 6), vector_view(buf, o_bc, 6),
                       matrix_view(buf, o_g, n, GAINS_DIM), matrix_view(buf, o_lo, n, 25), matrix_view(buf, o_hi, n, 25),
                       matrix_view(buf, o_eps, n, 25), buf[1], u_cmd, vector_view(buf, o_work, TEAM_WORK))
    buf[0] = 1.0
    return 0
