"""The plant as pure compiled functions: sensing, tracking errors, one control step (SPEC 2-4).

The environment class is a thin shell over these. Frames and units as in SPEC 1; the state is
the 13-vector ``[p, q(w,x,y,z), v, w]`` of :mod:`coopmanip_env.dynamics`.
"""

from __future__ import annotations

import numpy as np

from coopmanip_env._jit import njit
from coopmanip_env.actuation import actuate
from coopmanip_env.dynamics import integrate
from coopmanip_env.observation import OBS_DIM
from coopmanip_env.so3 import expm_so3, mm, mv, quat_to_rot, rot_to_mrp
from coopmanip_env.trajectory import lemniscate_eval

#: Standard normal draws used by :func:`sense` per measurement.
NOISE_DIM = 12


@njit
def sense(x: np.ndarray, noise_std: np.ndarray, z: np.ndarray) -> tuple:
    """Measured (p, R, v, w) from the true state x (13,) and standard normal draws z (12,).

    Position, velocity and angular velocity get additive noise; the attitude gets a small random
    rotation ``R_m = exp([noise_std[1] z_att]x) R`` so the measurement stays on SO(3).
    """
    R = quat_to_rot(x[3:7])
    p = x[0:3] + noise_std[0] * z[0:3]
    Rm = mm(expm_so3(noise_std[1] * z[3:6]), R)
    v = x[7:10] + noise_std[2] * z[6:9]
    w = x[10:13] + noise_std[3] * z[9:12]
    return p, Rm, v, w


@njit
def tracking_errors(
    p: np.ndarray, R: np.ndarray, v: np.ndarray, w: np.ndarray,
    p_ref: np.ndarray, R_ref: np.ndarray, v_ref: np.ndarray, w_ref: np.ndarray,
) -> tuple:
    """SPEC 4 errors: p~ = p - p_ref, sigma~ = MRP(R R_ref^T) (|sigma~| <= 1), v~, w~ = w - R~ w_ref."""
    Rt = mm(R, R_ref.T)
    return p - p_ref, rot_to_mrp(Rt), v - v_ref, w - mv(Rt, w_ref)


@njit
def build_observations(
    t: float, p: np.ndarray, R: np.ndarray, v: np.ndarray, w: np.ndarray,
    p_ref: np.ndarray, R_ref: np.ndarray, v_ref: np.ndarray, w_ref: np.ndarray,
    a_ref: np.ndarray, alpha_ref: np.ndarray, produced: np.ndarray,
) -> np.ndarray:
    """(N, OBS_DIM) observations in the layout of :mod:`coopmanip_env.observation`."""
    n = produced.shape[0]
    obs = np.empty((n, OBS_DIM))
    for i in range(n):
        o = obs[i]
        o[0] = t
        o[1:4] = p
        o[4:13] = R.ravel()
        o[13:16] = v
        o[16:19] = w
        o[19:22] = p_ref
        o[22:31] = R_ref.ravel()
        o[31:34] = v_ref
        o[34:37] = w_ref
        o[37:40] = a_ref
        o[40:43] = alpha_ref
        o[43:49] = produced[i]
    return obs


@njit
def observe(
    t: float, x: np.ndarray, noise_std: np.ndarray, z: np.ndarray,
    p_ref: np.ndarray, R_ref: np.ndarray, v_ref: np.ndarray, w_ref: np.ndarray,
    a_ref: np.ndarray, alpha_ref: np.ndarray, produced: np.ndarray,
) -> tuple:
    """Observations of every agent and the *true* tracking errors at time t.

    Returns (obs (N, OBS_DIM), errors (8,) = [|p~|, |sigma~|, p~ (3), sigma~ (3)]).
    """
    p, R, v, w = sense(x, noise_std, z)
    obs = build_observations(t, p, R, v, w, p_ref, R_ref, v_ref, w_ref, a_ref, alpha_ref, produced)
    pe, se, _, _ = tracking_errors(x[0:3], quat_to_rot(x[3:7]), x[7:10], x[10:13], p_ref, R_ref, v_ref, w_ref)
    err = np.empty(8)
    err[0] = np.sqrt(pe[0] * pe[0] + pe[1] * pe[1] + pe[2] * pe[2])
    err[1] = np.sqrt(se[0] * se[0] + se[1] * se[1] + se[2] * se[2])
    err[2:5] = pe
    err[5:8] = se
    return obs, err


@njit
def control_step(
    x: np.ndarray, u_cmd: np.ndarray, lam: np.ndarray, limit: np.ndarray, mode: int,
    duration: float, n_sub: int, m: float, r_b: np.ndarray, Ic: np.ndarray, Ic_inv: np.ndarray, grasp: np.ndarray,
) -> tuple:
    """Hold the commands (N, 6) for ``duration`` [s]: actuate, then integrate ``n_sub`` RK4 steps.

    Returns (next state (13,), produced (N, 6), delivered (N, 6)).
    """
    produced, delivered = actuate(u_cmd, lam, limit, mode)
    xn = integrate(x, duration, n_sub, m, r_b, Ic, Ic_inv, grasp, delivered)
    return xn, produced, delivered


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


@njit
def unpack_reference(ref: np.ndarray) -> tuple:
    """(p, R, v, w, a, alpha) views of a packed (24,) reference."""
    return ref[0:3], ref[3:12].reshape(3, 3), ref[12:15], ref[15:18], ref[18:21], ref[21:24]


@njit
def env_step(
    x: np.ndarray, u_cmd: np.ndarray, lam: np.ndarray, limit: np.ndarray, mode: int,
    k: int, dt: float, n_sub: int, body: tuple, grasp: np.ndarray,
    fault_times: np.ndarray, fault_agents: np.ndarray, fault_lams: np.ndarray, next_fault: np.ndarray,
    noise_std: np.ndarray, z: np.ndarray, traj_params: np.ndarray, ref_given: np.ndarray,
    inv_scale2: np.ndarray, obs_out: np.ndarray, wrench_out: np.ndarray, diag_out: np.ndarray,
) -> int:
    """One environment step from t_k = k dt to t_{k+1}, writing into preallocated outputs.

    - Faults due at or before a time are applied to ``lam`` (in place; ``next_fault[0]`` is the
      index of the next pending event). A period that contains a fault time is integrated in
      pieces, so each fault acts exactly at its time; the reported wrenches of such a period are
      the duration-weighted means of the pieces.
    - ``x`` is advanced in place, unless the new state is not finite (then x is left as it was).
    - Reference at t_{k+1}: the lemniscate of ``traj_params`` (if non-empty) or ``ref_given``.
    - ``obs_out`` (N, OBS_DIM) <- the agents' observations at t_{k+1}; ``wrench_out`` (2, N, 6)
      <- produced and delivered wrenches; ``diag_out`` (DIAG_DIM,) <- true errors and the
      effort ``sum_i u_i^2 . inv_scale2``.

    Returns 0 on success, 1 if the state became non-finite.
    """
    tol = 1e-9 * dt
    t0 = k * dt
    t1 = (k + 1) * dt
    n_faults = fault_times.shape[0]
    t = t0
    xn = x.copy()
    n = u_cmd.shape[0]
    for i in range(n):
        for j in range(6):
            wrench_out[0, i, j] = 0.0
            wrench_out[1, i, j] = 0.0
    while True:
        while next_fault[0] < n_faults and fault_times[next_fault[0]] <= t + tol:
            lam[fault_agents[next_fault[0]]] = fault_lams[next_fault[0]]
            next_fault[0] += 1
        t_end = t1
        if next_fault[0] < n_faults and fault_times[next_fault[0]] < t1 - tol:
            t_end = fault_times[next_fault[0]]
        h = t_end - t
        ns = max(1, int(round(n_sub * h / dt)))
        produced, delivered = actuate(u_cmd, lam, limit, mode)
        xn = integrate(xn, h, ns, body[0], body[1], body[2], body[3], grasp, delivered)
        wgt = h / (t1 - t0)  # weights sum to 1: exactly 1.0 for an undivided period
        for i in range(n):
            for j in range(6):
                wrench_out[0, i, j] += wgt * produced[i, j]
                wrench_out[1, i, j] += wgt * delivered[i, j]
        t = t_end
        if t_end >= t1 - tol:
            break
    while next_fault[0] < n_faults and fault_times[next_fault[0]] <= t1 + tol:
        lam[fault_agents[next_fault[0]]] = fault_lams[next_fault[0]]
        next_fault[0] += 1
    status = 0
    for i in range(xn.shape[0]):
        if not np.isfinite(xn[i]):
            status = 1
            break
    if status == 0:
        x[:] = xn
    if traj_params.shape[0] > 0:
        p_ref, R_ref, v_ref, w_ref, a_ref, al_ref = lemniscate_eval(t1, traj_params)
    else:
        p_ref, R_ref, v_ref, w_ref, a_ref, al_ref = unpack_reference(ref_given)
    obs, err = observe(t1, x, noise_std, z, p_ref, R_ref, v_ref, w_ref, a_ref, al_ref, wrench_out[0])
    obs_out[:, :] = obs
    diag_out[0:8] = err
    effort = 0.0
    for i in range(n):
        for j in range(6):
            effort += wrench_out[0, i, j] * wrench_out[0, i, j] * inv_scale2[j]
    diag_out[8] = effort
    return status
