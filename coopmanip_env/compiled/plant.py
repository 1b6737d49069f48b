"""The plant as pure compiled functions: sensing, tracking errors, one control step (SPEC 2-4).

The environment class is a thin shell over these. Frames and units as in SPEC 1; the state is
the 13-vector ``[p, q(w,x,y,z), v, w]`` of :mod:`coopmanip_env.dynamics`.

Hot path
--------
:func:`transition` is one control step of one copy of the environment, the function that the
PettingZoo environment (:class:`coopmanip_env.env.CoopManipEnv`), the batched environment
(:mod:`coopmanip_env.vector`) and the closed-loop runner (:mod:`controllers.runner`) all call:
check the commands, clip and scale normalized actions, :func:`env_step` (faults, actuation,
RK4, reference, observation), then the reward and the termination code (:func:`step_outcome`).
Its constant inputs are one packed float vector (:func:`pack_params`, layout ``P_*``) and the
fault schedule (:func:`pack_faults`); its outputs are
written into preallocated arrays. The kernels below it allocate one scratch vector per call and
nothing else (each small allocation costs ~50-100 ns, more than the arithmetic of a 3x3
product), and each keeps the operation order of the array formulas it implements, so the
results are those of the array forms bit for bit.
"""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.actuation import SATURATION_MODES, actuate1
from coopmanip_env.compiled.dynamics import (
    RK4_WORK,
    ZERO_LOAD,
    com_form,
    integrate_inplace,
    load_add,
)
from coopmanip_env.compiled.jit import njit, njit_inline
from coopmanip_env.compiled.linalg import mm9, rot9, t9
from coopmanip_env.compiled.rotations import mrp9, quat_exp4, quat_to_rot9
from coopmanip_env.compiled.trajectories import lemniscate_into
from coopmanip_env.observation import OBS_DIM
from coopmanip_env.trajectory import Lemniscate

#: Standard normal draws used by :func:`sense` per measurement.
NOISE_DIM = 12


# ----------------------------------------------------------------------------------------
# Sensing, tracking errors, observations
# ----------------------------------------------------------------------------------------
@njit_inline
def tracking_errors9(p: tuple, R: tuple, v: tuple, w: tuple, p_ref: tuple, R_ref: tuple, v_ref: tuple, w_ref: tuple) -> tuple:
    """:func:`tracking_errors` on tuples (3-vectors, row-major 3x3): (p~, sigma~, v~, w~) as a 12-tuple."""
    Rt = mm9(R, t9(R_ref))  # R R_ref^T
    s0, s1, s2 = mrp9(Rt)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = Rt
    return (
        p[0] - p_ref[0], p[1] - p_ref[1], p[2] - p_ref[2],
        s0, s1, s2,
        v[0] - v_ref[0], v[1] - v_ref[1], v[2] - v_ref[2],
        w[0] - (r00 * w_ref[0] + r01 * w_ref[1] + r02 * w_ref[2]),
        w[1] - (r10 * w_ref[0] + r11 * w_ref[1] + r12 * w_ref[2]),
        w[2] - (r20 * w_ref[0] + r21 * w_ref[1] + r22 * w_ref[2]),
    )


@njit_inline
def _vec3(a: np.ndarray, o: int) -> tuple:
    return a[o], a[o + 1], a[o + 2]


@njit
def tracking_errors(
    p: np.ndarray, R: np.ndarray, v: np.ndarray, w: np.ndarray,
    p_ref: np.ndarray, R_ref: np.ndarray, v_ref: np.ndarray, w_ref: np.ndarray,
) -> tuple:
    """SPEC 4 errors: p~ = p - p_ref, sigma~ = MRP(R R_ref^T) (|sigma~| <= 1), v~, w~ = w - R~ w_ref."""
    e = tracking_errors9(_vec3(p, 0), rot9(R), _vec3(v, 0), _vec3(w, 0), _vec3(p_ref, 0), rot9(R_ref), _vec3(v_ref, 0), _vec3(w_ref, 0))
    out = np.empty(12)
    for i in range(12):
        out[i] = e[i]
    return out[0:3], out[3:6], out[6:9], out[9:12]


@njit_inline
def sense9(x: np.ndarray, R: tuple, noise_std: np.ndarray, z: np.ndarray) -> tuple:
    """Measured (p (3), R (9, row-major), v (3), w (3)) as an 18-tuple, from the true state x,
    its attitude R (9-tuple) and the standard normal draws z (12,)."""
    n0, n1, n2, n3 = noise_std[0], noise_std[1], noise_std[2], noise_std[3]
    e0, e1, e2, e3 = quat_exp4(n1 * z[3], n1 * z[4], n1 * z[5])
    Rm = mm9(quat_to_rot9(e0, e1, e2, e3), R)
    return (
        x[0] + n0 * z[0], x[1] + n0 * z[1], x[2] + n0 * z[2],
        Rm[0], Rm[1], Rm[2], Rm[3], Rm[4], Rm[5], Rm[6], Rm[7], Rm[8],
        x[7] + n2 * z[6], x[8] + n2 * z[7], x[9] + n2 * z[8],
        x[10] + n3 * z[9], x[11] + n3 * z[10], x[12] + n3 * z[11],
    )


@njit
def sense(x: np.ndarray, noise_std: np.ndarray, z: np.ndarray) -> tuple:
    """Measured (p, R, v, w) from the true state x (13,) and standard normal draws z (12,).

    Position, velocity and angular velocity get additive noise; the attitude gets a small random
    rotation ``R_m = exp([noise_std[1] z_att]x) R`` so the measurement stays on SO(3).
    """
    m = sense9(x, quat_to_rot9(x[3], x[4], x[5], x[6]), noise_std, z)
    o = np.empty(18)
    for i in range(18):
        o[i] = m[i]
    return o[0:3], o[3:12].reshape((3, 3)), o[12:15], o[15:18]


@njit
def observe_into(
    t: float, x: np.ndarray, noise_std: np.ndarray, z: np.ndarray, ref: np.ndarray, produced: np.ndarray, po: int,
    obs_out: np.ndarray, err_out: np.ndarray,
) -> None:
    """:func:`observe` for a packed reference ``ref`` (REF_DIM,), into ``obs_out`` (N, OBS_DIM)
    and ``err_out`` (8,) (no allocation); agent i's produced wrench is row ``po + i`` of
    ``produced`` (rows, 6)."""
    R = quat_to_rot9(x[3], x[4], x[5], x[6])
    n = obs_out.shape[0]
    o = obs_out
    o[0, 0] = t
    # p, R, v, w (measured), unpacked with constant indices (a tuple indexed in a loop would be
    # copied to the stack first)
    (o[0, 1], o[0, 2], o[0, 3], o[0, 4], o[0, 5], o[0, 6], o[0, 7], o[0, 8], o[0, 9], o[0, 10], o[0, 11], o[0, 12],
     o[0, 13], o[0, 14], o[0, 15], o[0, 16], o[0, 17], o[0, 18]) = sense9(x, R, noise_std, z)
    for j in range(24):  # p_ref, R_ref, v_ref, w_ref, a_ref, alpha_ref: the packed layout
        o[0, 19 + j] = ref[j]
    for i in range(1, n):  # every agent sees the same measurement and reference
        for j in range(43):
            o[i, j] = o[0, j]
    for i in range(n):
        for j in range(6):
            o[i, 43 + j] = produced[po + i, j]
    Rr = (ref[3], ref[4], ref[5], ref[6], ref[7], ref[8], ref[9], ref[10], ref[11])
    e = tracking_errors9(_vec3(x, 0), R, _vec3(x, 7), _vec3(x, 10), _vec3(ref, 0), Rr, _vec3(ref, 12), _vec3(ref, 15))
    err_out[2], err_out[3], err_out[4] = e[0], e[1], e[2]
    err_out[5], err_out[6], err_out[7] = e[3], e[4], e[5]
    err_out[0] = np.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    err_out[1] = np.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])


@njit
def observe(
    t: float, x: np.ndarray, noise_std: np.ndarray, z: np.ndarray,
    p_ref: np.ndarray, R_ref: np.ndarray, v_ref: np.ndarray, w_ref: np.ndarray,
    a_ref: np.ndarray, alpha_ref: np.ndarray, produced: np.ndarray,
) -> tuple:
    """Observations of every agent and the *true* tracking errors at time t.

    Returns (obs (N, OBS_DIM), errors (8,) = [|p~|, |sigma~|, p~ (3), sigma~ (3)]).
    """
    ref = np.empty(REF_DIM)
    ref[0:3] = p_ref
    ref[3:12] = R_ref.ravel()
    ref[12:15] = v_ref
    ref[15:18] = w_ref
    ref[18:21] = a_ref
    ref[21:24] = alpha_ref
    obs = np.empty((produced.shape[0], OBS_DIM))
    err = np.empty(8)
    observe_into(t, x, noise_std, z, ref, produced, 0, obs, err)
    return obs, err


@njit
def validate_commands(u: np.ndarray) -> int:
    """Index of the first agent whose command (row of u) is not finite, or -1."""
    for i in range(u.shape[0]):
        for j in range(u.shape[1]):
            if not np.isfinite(u[i, j]):
                return i
    return -1


#: Layout of the per-step diagnostics written by :func:`env_step`.
DIAG_SLICES = {"position_error": 0, "orientation_error": 1, "p_error": slice(2, 5), "sigma_error": slice(5, 8), "effort": 8}
DIAG_DIM = 9
#: Packed reference (24,) = p (3), R (9, row-major), v (3), w (3), a (3), alpha (3).
REF_DIM = 24


#: Length of the scratch vector of one step (:func:`transition_into`): next state (13),
#: RK4 stages (RK4_WORK), reference (REF_DIM); the same for any number of agents.
STEP_WORK = 13 + RK4_WORK + REF_DIM


@njit
def unpack_reference(ref: np.ndarray) -> tuple:
    """(p, R, v, w, a, alpha) views of a packed (24,) reference."""
    return ref[0:3], ref[3:12].reshape(3, 3), ref[12:15], ref[15:18], ref[18:21], ref[21:24]


@njit_inline
def _apply_faults(t: float, fault_times: np.ndarray, fault_agents: np.ndarray, fault_lams: np.ndarray,
                  lam: np.ndarray, next_fault: np.ndarray) -> None:
    """Apply every pending fault due at or before time t (``next_fault[0]``: the next pending one)."""
    while next_fault[0] < fault_times.shape[0] and fault_times[next_fault[0]] <= t:
        f = next_fault[0]
        a = fault_agents[f]
        for j in range(6):
            lam[a, j] = fault_lams[f, j]
        next_fault[0] += 1


@njit_inline
def _accumulate6(wr: np.ndarray, r: int, wgt: float, first: bool, a0: float, a1: float, a2: float, a3: float, a4: float,
                 a5: float) -> None:
    """Row r of wr (rows, 6) <- (first: =, else: +=) wgt * a."""
    if first:
        wr[r, 0], wr[r, 1], wr[r, 2], wr[r, 3], wr[r, 4], wr[r, 5] = wgt * a0, wgt * a1, wgt * a2, wgt * a3, wgt * a4, wgt * a5
    else:
        wr[r, 0] += wgt * a0
        wr[r, 1] += wgt * a1
        wr[r, 2] += wgt * a2
        wr[r, 3] += wgt * a3
        wr[r, 4] += wgt * a4
        wr[r, 5] += wgt * a5


@njit_inline
def env_step(
    x: np.ndarray, wr: np.ndarray, lam: np.ndarray, params: np.ndarray, k: int,
    fault_times: np.ndarray, fault_agents: np.ndarray, fault_lams: np.ndarray, next_fault: np.ndarray,
    z: np.ndarray, ref_given: np.ndarray, obs_out: np.ndarray, diag_out: np.ndarray, work: np.ndarray,
) -> int:
    """One environment step from t_k = k dt to t_{k+1} for the commands in rows 0..N-1 of ``wr``
    (4 N, 6), with the packed constants ``params`` (:func:`pack_params`), writing into
    preallocated outputs (``work`` (>= :data:`STEP_WORK`,) is scratch).

    - Faults due at or before a time are applied to ``lam`` (N, 6) (in place; ``next_fault[0]``
      is the index of the next pending event; ``fault_times`` sorted, ``fault_agents`` int,
      ``fault_lams`` (F, 6)). A period that contains a fault time is integrated in pieces, so
      each fault acts exactly at its time; the reported wrenches of such a period are the
      duration-weighted means of the pieces.
    - ``x`` is advanced in place, unless the new state is not finite (then x is left as it was).
    - Reference at t_{k+1}: the lemniscate of the parameters (if they carry one) or ``ref_given``.
    - ``obs_out`` (N, OBS_DIM) <- the agents' observations at t_{k+1} (measurement noise from the
      standard normal draws ``z`` (12,)); rows N..3N-1 of ``wr`` <- produced and delivered
      wrenches; ``diag_out`` (DIAG_DIM,) <- true errors and the effort ``sum_i u_i^2 . inv_scale2``.

    Returns 0 on success, 1 if the state became non-finite.
    """
    n = obs_out.shape[0]
    dt = params[P_DT]
    n_sub = int(params[P_NSUB])
    mode = int(params[P_MODE])
    lim_o = P_AGENTS  # limits (N * 6) and grasp points (N * 3), flat in params
    grasp_o = P_AGENTS + 6 * n
    body = (params[P_MASS], (params[P_RB], params[P_RB + 1], params[P_RB + 2]),
            (params[P_IC], params[P_IC + 1], params[P_IC + 2], params[P_IC + 3], params[P_IC + 4], params[P_IC + 5],
             params[P_IC + 6], params[P_IC + 7], params[P_IC + 8]),
            (params[P_ICINV], params[P_ICINV + 1], params[P_ICINV + 2], params[P_ICINV + 3], params[P_ICINV + 4],
             params[P_ICINV + 5], params[P_ICINV + 6], params[P_ICINV + 7], params[P_ICINV + 8]))
    tol = 1e-9 * dt
    t0 = k * dt
    t1 = (k + 1) * dt
    n_faults = fault_times.shape[0]
    # scratch: next state (13) | RK4 (RK4_WORK) | reference (REF_DIM)
    xo = 0
    rko = 13
    refo = 13 + RK4_WORK
    rk = work[rko : rko + RK4_WORK]
    for i in range(13):
        work[xo + i] = x[i]
    t = t0
    first = True
    while True:
        _apply_faults(t + tol, fault_times, fault_agents, fault_lams, lam, next_fault)
        t_end = t1
        if next_fault[0] < n_faults and fault_times[next_fault[0]] < t1 - tol:
            t_end = fault_times[next_fault[0]]
        h = t_end - t
        ns = max(1, int(round(n_sub * h / dt)))
        wgt = h / (t1 - t0)  # weights sum to 1: exactly 1.0 for an undivided period
        # one pass per agent: saturation and efficiency, the attitude-free load, the reported
        # (duration-weighted) wrenches (fused: each separate pass over the N x 6 arrays costs
        # as much as its arithmetic)
        load = ZERO_LOAD
        for i in range(n):
            lo = lim_o + 6 * i
            p0, d0 = actuate1(wr[i, 0], params[lo], lam[i, 0], mode)
            p1, d1 = actuate1(wr[i, 1], params[lo + 1], lam[i, 1], mode)
            p2, d2 = actuate1(wr[i, 2], params[lo + 2], lam[i, 2], mode)
            p3, d3 = actuate1(wr[i, 3], params[lo + 3], lam[i, 3], mode)
            p4, d4 = actuate1(wr[i, 4], params[lo + 4], lam[i, 4], mode)
            p5, d5 = actuate1(wr[i, 5], params[lo + 5], lam[i, 5], mode)
            g = grasp_o + 3 * i
            load = load_add(load, params[g], params[g + 1], params[g + 2], d0, d1, d2, d3, d4, d5)
            _accumulate6(wr, n + i, wgt, first, p0, p1, p2, p3, p4, p5)
            _accumulate6(wr, 2 * n + i, wgt, first, d0, d1, d2, d3, d4, d5)
        integrate_inplace(work[xo : xo + 13], h, ns, body, load, rk)
        first = False
        t = t_end
        if t_end >= t1 - tol:
            break
    _apply_faults(t1 + tol, fault_times, fault_agents, fault_lams, lam, next_fault)
    status = 0
    for i in range(13):
        if not np.isfinite(work[xo + i]):
            status = 1
            break
    if status == 0:
        for i in range(13):
            x[i] = work[xo + i]
    ref = work[refo : refo + REF_DIM]
    if params[P_HAS_TRAJ] != 0.0:
        lemniscate_into(t1, params[P_TRAJ : P_TRAJ + 20], ref)
    else:
        for j in range(REF_DIM):
            ref[j] = ref_given[j]
    noise_std = (params[P_NOISE], params[P_NOISE + 1], params[P_NOISE + 2], params[P_NOISE + 3])
    observe_into(t1, x, noise_std, z, ref, wr, n, obs_out, diag_out)
    effort = 0.0
    for i in range(n):
        for j in range(6):
            effort += wr[n + i, j] * wr[n + i, j] * params[P_INV_SCALE2 + j]
    diag_out[8] = effort
    return status


# ----------------------------------------------------------------------------------------
# One step of one environment: the function every caller uses
# ----------------------------------------------------------------------------------------
#: Termination codes of :func:`step_outcome` / :func:`transition` (0: the episode goes on).
TERM_NONFINITE, TERM_POSITION, TERM_SPEED = 1, 2, 3

# Packed constant parameters of one environment (:func:`pack_params`), float64:
P_DT, P_NSUB, P_MODE, P_NORMALIZED, P_MAX_POS, P_MAX_SPEED = 0, 1, 2, 3, 4, 5
P_RW = 6  # 3: reward weights over scales (w_p / s_p, w_o / s_o, w_u / N)
P_MASS = 9
P_RB = 10  # 3: centre of mass seen from P
P_IC = 13  # 9: inertia about the CoM, row-major
P_ICINV = 22  # 9: its inverse
P_SCALE = 31  # 6: action scale per axis (normalized actions)
P_INV_SCALE2 = 37  # 6: 1 / scale^2 (effort term)
P_NOISE = 43  # 4: sensor noise std
P_HAS_TRAJ = 47  # 1.0: the Lemniscate of P_TRAJ is evaluated in the step; 0.0: ref_given
P_TRAJ = 48  # 20: Lemniscate.packed
P_AGENTS = 68  # then limits (N * 6, row-major), grasp points (N * 3, row-major)


def param_dim(n_agents: int) -> int:
    """Length of the packed parameter vector for N agents."""
    return P_AGENTS + 9 * n_agents


def pack_params(cfg) -> np.ndarray:
    """The constant plant data of a :class:`coopmanip_env.scenario.ScenarioConfig`, packed (``P_*``)."""
    n = cfg.n_agents
    p = np.zeros(param_dim(n))
    p[P_DT] = cfg.dt
    p[P_NSUB] = cfg.physics_substeps
    p[P_MODE] = SATURATION_MODES[cfg.saturation_mode]
    p[P_NORMALIZED] = 1.0 if cfg.action_mode == "normalized" else 0.0
    p[P_MAX_POS] = cfg.max_position_error
    p[P_MAX_SPEED] = cfg.max_speed
    wp, wo, wu = cfg.reward_weights
    sp, so = cfg.reward_scales
    p[P_RW : P_RW + 3] = (wp / sp, wo / so, wu / n)
    m, r_b, Ic, Ic_inv = com_form(np.ascontiguousarray(cfg.theta))
    p[P_MASS] = m
    p[P_RB : P_RB + 3] = r_b
    p[P_IC : P_IC + 9] = Ic.ravel()
    p[P_ICINV : P_ICINV + 9] = Ic_inv.ravel()
    scale = np.repeat(np.asarray(cfg.action_scale, dtype=float), 3)
    p[P_SCALE : P_SCALE + 6] = scale
    p[P_INV_SCALE2 : P_INV_SCALE2 + 6] = 1.0 / scale**2
    p[P_NOISE : P_NOISE + 4] = cfg.noise_std
    if isinstance(cfg.trajectory, Lemniscate):
        p[P_HAS_TRAJ] = 1.0
        p[P_TRAJ : P_TRAJ + 20] = cfg.trajectory.packed
    p[P_AGENTS : P_AGENTS + 6 * n] = np.asarray(cfg.limits, dtype=float).ravel()
    p[P_AGENTS + 6 * n : P_AGENTS + 9 * n] = np.asarray(cfg.grasp_array, dtype=float).ravel()
    return p


def pack_faults(cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fault schedule of a config (sorted by time): (times (F,), agents (F,) int, efficiencies (F, 6))."""
    times = np.array([e.time for e in cfg.faults], dtype=float)
    agents = np.array([e.agent for e in cfg.faults], dtype=np.int64)
    lams = np.array([e.efficiency for e in cfg.faults], dtype=float).reshape(-1, 6)
    return times, agents, lams


@njit_inline
def step_outcome(status: int, diag: np.ndarray, x: np.ndarray, params: np.ndarray) -> tuple:
    """(termination code, team reward) after a step.

    Code: TERM_NONFINITE if the state is not finite (``status != 0``), else TERM_POSITION if
    the true |p~| exceeds max_position_error, else TERM_SPEED if |v| or |w| exceeds max_speed,
    else 0. Reward ``-(w_p/s_p |p~| + w_o/s_o |sigma~| + w_u/N effort)``.
    """
    p_err = diag[0]
    code = 0
    if status != 0:
        code = TERM_NONFINITE
    elif p_err > params[P_MAX_POS]:
        code = TERM_POSITION
    else:
        sv = np.sqrt(x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
        sw = np.sqrt(x[10] * x[10] + x[11] * x[11] + x[12] * x[12])
        if max(sv, sw) > params[P_MAX_SPEED]:
            code = TERM_SPEED
    r = -(params[P_RW] * p_err + params[P_RW + 1] * diag[1] + params[P_RW + 2] * diag[8])
    return code, r


@njit_inline
def transition_into(
    params: np.ndarray, x: np.ndarray, lam: np.ndarray, next_fault: np.ndarray,
    fault_times: np.ndarray, fault_agents: np.ndarray, fault_lams: np.ndarray, k: int,
    u_in: np.ndarray, z: np.ndarray, ref_given: np.ndarray, wrenches: np.ndarray, obs_out: np.ndarray, diag_out: np.ndarray,
    work: np.ndarray,
) -> tuple:
    """One control step of one environment (packed parameters ``params``, :func:`pack_params`),
    with the scratch vector ``work`` (>= :data:`STEP_WORK`,): no allocation, and inlined into
    its compiled callers (saves a call with 15 array arguments per copy and step).

    - ``u_in`` (N, 6): the actions. If a row is not finite, returns ``(-1 - i, 0.0)`` for the
      first such agent i and changes nothing.
    - ``wrenches`` (4 N, 6) <- four blocks of N rows: commanded (``u_in`` for raw actions,
      ``clip(u_in, -1, 1) * scale`` for normalized ones), produced, delivered, dead zone
      (commanded - produced). (One 2-D array: its rows are what the environment's infos show.)
    - :func:`env_step` with those commands: x, lam, next_fault updated in place (the fault
      schedule of :func:`pack_faults`), ``obs_out`` (N, OBS_DIM) and
      ``diag_out`` (DIAG_DIM,) written; ``z`` (12,) the measurement noise draws, ``ref_given``
      (REF_DIM,) the reference at t_{k+1} when the parameters carry no Lemniscate.

    Returns ``(code, reward)`` of :func:`step_outcome`.
    """
    n = u_in.shape[0]
    for i in range(n):
        for j in range(6):
            if not np.isfinite(u_in[i, j]):
                return -1 - i, 0.0
    if params[P_NORMALIZED] != 0.0:
        for i in range(n):
            for j in range(6):
                wrenches[i, j] = min(max(u_in[i, j], -1.0), 1.0) * params[P_SCALE + j]
    else:
        for i in range(n):
            for j in range(6):
                wrenches[i, j] = u_in[i, j]
    status = env_step(x, wrenches, lam, params, k, fault_times, fault_agents, fault_lams, next_fault, z, ref_given,
                      obs_out, diag_out, work)
    for i in range(n):
        for j in range(6):
            wrenches[3 * n + i, j] = wrenches[i, j] - wrenches[n + i, j]
    return step_outcome(status, diag_out, x, params)


@njit
def transition(
    params: np.ndarray, x: np.ndarray, lam: np.ndarray, next_fault: np.ndarray,
    fault_times: np.ndarray, fault_agents: np.ndarray, fault_lams: np.ndarray, k: int,
    u_in: np.ndarray, z: np.ndarray, ref_given: np.ndarray, wrenches: np.ndarray, obs_out: np.ndarray, diag_out: np.ndarray,
) -> tuple:
    """One control step of one environment: :func:`transition_into` with its own scratch vector.

    The function the PettingZoo environment and the closed-loop runner call; the batched
    environment calls :func:`transition_into` (same arithmetic) with per-copy scratch.
    """
    return transition_into(params, x, lam, next_fault, fault_times, fault_agents, fault_lams, k, u_in, z, ref_given,
                           wrenches, obs_out, diag_out, np.empty(STEP_WORK))
