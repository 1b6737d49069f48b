"""Reference trajectories (compiled): the closed-form lemniscate kernel."""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.jit import njit, njit_inline


@njit
def _phase(t: float, omega: float, t_ramp: float) -> tuple[float, float, float]:
    """Phase phi(t) with phi(0) = 0 whose rate ramps smoothly from 0 to omega over t_ramp.

    The rate follows the quintic smoothstep s(x) = 10x^3 - 15x^4 + 6x^5, so phi, its rate and its
    acceleration are continuous (the reference acceleration is C^1). Returns (phi, phidot, phiddot).
    """
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t_ramp <= 0.0 or t >= t_ramp:
        return omega * (t - 0.5 * t_ramp), omega, 0.0
    x = t / t_ramp
    x2 = x * x
    x3 = x2 * x
    phi = omega * t_ramp * (2.5 * x2 * x2 - 3.0 * x3 * x2 + x3 * x3)
    phid = omega * (10.0 * x3 - 15.0 * x2 * x2 + 6.0 * x3 * x2)
    phidd = omega / t_ramp * (30.0 * x2 - 60.0 * x3 + 30.0 * x2 * x2)
    return phi, phid, phidd


@njit_inline
def lemniscate_into(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """:func:`lemniscate_eval` writing the packed reference (24,) ``[p, R (row-major), v, w, a,
    alpha]`` (the layout of :data:`coopmanip_env.plant.REF_DIM`) into ``out`` (no allocation)."""
    a = params[0]
    omega = params[1]
    n = params[2]
    t_ramp = params[3]
    b = params[4]
    phi, phd, phdd = _phase(t, omega, t_ramp)
    s1, c1 = np.sin(phi), np.cos(phi)
    s2, c2 = np.sin(2.0 * phi), np.cos(2.0 * phi)
    # shape and its derivatives with respect to phi
    f_0, f_1, f_2 = a * s1, 0.5 * a * s2, b * s1
    g_0, g_1, g_2 = a * c1, a * c2, b * c1  # d f / d phi
    h_0, h_1, h_2 = -a * s1, -2.0 * a * s2, -b * s1  # d^2 f / d phi^2
    # attitude R = Rz(n phi) R0
    ang = n * phi
    cz = np.cos(ang)
    sz = np.sin(ang)
    for j in range(3):
        r0j = params[11 + j]
        r1j = params[14 + j]
        out[3 + j] = cz * r0j + -sz * r1j
        out[6 + j] = sz * r0j + cz * r1j
        out[9 + j] = params[17 + j]
    nphd = n * phd
    nphdd = n * phdd
    w0, w1, w2 = 0.0 * nphd, 0.0 * nphd, 1.0 * nphd
    al0, al1, al2 = 0.0 * nphdd, 0.0 * nphdd, 1.0 * nphdd
    # P = c - R r_gc: d = R r_gc is a body-fixed vector of the reference
    rg0, rg1, rg2 = params[8], params[9], params[10]
    d0 = out[3] * rg0 + out[4] * rg1 + out[5] * rg2
    d1 = out[6] * rg0 + out[7] * rg1 + out[8] * rg2
    d2 = out[9] * rg0 + out[10] * rg1 + out[11] * rg2
    wd0 = w1 * d2 - w2 * d1
    wd1 = w2 * d0 - w0 * d2
    wd2 = w0 * d1 - w1 * d0
    out[0] = (params[5] + f_0) - d0
    out[1] = (params[6] + f_1) - d1
    out[2] = (params[7] + f_2) - d2
    out[12] = g_0 * phd - wd0
    out[13] = g_1 * phd - wd1
    out[14] = g_2 * phd - wd2
    out[15] = w0
    out[16] = w1
    out[17] = w2
    out[18] = (h_0 * phd * phd + g_0 * phdd) - (al1 * d2 - al2 * d1) - (w1 * wd2 - w2 * wd1)
    out[19] = (h_1 * phd * phd + g_1 * phdd) - (al2 * d0 - al0 * d2) - (w2 * wd0 - w0 * wd2)
    out[20] = (h_2 * phd * phd + g_2 * phdd) - (al0 * d1 - al1 * d0) - (w0 * wd1 - w1 * wd0)
    out[21] = al0
    out[22] = al1
    out[23] = al2


@njit
def lemniscate_eval(t: float, params: np.ndarray) -> tuple:
    """Closed-form lemniscate reference for P; ``params`` as packed by :meth:`Lemniscate.packed`.

    Geometric centre: ``c(phi) = c0 + [a sin(phi), (a/2) sin(2 phi), b sin(phi)]``; attitude
    ``R_ref = Rz(n phi) R0`` (n = number of turns per lap); ``p_ref = c - R_ref r_gc``.
    Returns (p, R, v, w, a, alpha) (views of one packed (24,) array).
    """
    out = np.empty(24)
    lemniscate_into(t, params, out)
    return out[0:3], out[3:12].reshape((3, 3)), out[12:15], out[15:18], out[18:21], out[21:24]
