"""Reference trajectories (compiled): one packed trajectory vector, one kernel for every kind.

A trajectory reaches compiled code as one float64 vector ``traj``: ``traj[0]`` is the kind code
(``KIND_*``) and ``traj[1:]`` the kind's parameters, laid out as declared by the kind's
:class:`~coopmanip_env.compiled.layout.Layout` (:data:`LAYOUTS`). :func:`reference_into` writes
the packed reference (:data:`REFERENCE`, REF_DIM = 24 entries) of control step k (time
t = k dt) for any kind:

- ``KIND_LEMNISCATE``: the closed-form eight (:func:`lemniscate_into`),
- ``KIND_CIRCLE``: the closed-form circle (:func:`circle_into`),
- ``KIND_POINT_TO_POINT``: the closed-form rest-to-rest move (:func:`point_to_point_into`),
- ``KIND_TABLE``: the reference tabulated at the control instants, row k being the reference at
  t = k dt (how a trajectory without a closed form here reaches compiled code: its Python
  ``evaluate`` is called once per control instant, before the run,
  :func:`coopmanip_env.trajectory.pack_trajectory`).

The vectors are built in Python by :func:`coopmanip_env.trajectory.pack_trajectory`.
"""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.jit import njit, njit_inline
from coopmanip_env.compiled.layout import Layout
from coopmanip_env.compiled.views import vector_view

#: The packed reference of P at one instant, every vector in inertial coordinates:
#: p [m], R (rotation P -> I, row-major), v [m/s], w [rad/s] (spatial: [w]x = dR/dt R^T),
#: a = dv/dt [m/s^2], alpha = dw/dt [rad/s^2].
REFERENCE = Layout("reference", [("p", 3), ("R", (3, 3)), ("v", 3), ("w", 3), ("a", 3), ("alpha", 3)])
REF_DIM = REFERENCE.size()

#: Kind codes (``traj[0]``). 0 is no trajectory: :func:`reference_into` writes NaN.
KIND_LEMNISCATE = 1
KIND_CIRCLE = 2
KIND_POINT_TO_POINT = 3
KIND_TABLE = 4

#: Where the kind code and the kind's parameters sit in a packed trajectory vector.
TRAJ_HEADER = Layout("trajectory header", [("kind", 1)])
TRAJ_KIND = TRAJ_HEADER["kind"].offset
TRAJ_PARAMS = TRAJ_HEADER.fixed_size

#: Lemniscate parameters (``traj[1:]``; :attr:`coopmanip_env.trajectory.Lemniscate.packed`).
LEMNISCATE = Layout("lemniscate parameters", [
    ("size", 1),           # half-width a of the eight along x [m]
    ("omega", 1),          # cruise phase rate 2 pi / period [rad/s]
    ("turns", 1),          # object turns about z per lap
    ("ramp_time", 1),      # [s]
    ("height", 1),         # amplitude b of the z motion [m]
    ("path_centre", 3),    # centre of the eight [m]
    ("centre_offset", 3),  # geometric centre seen from P, in P coordinates [m]
    ("R0", (3, 3)),        # attitude at phase 0, row-major
])

#: Circle parameters (``traj[1:]``; :attr:`coopmanip_env.trajectory.Circle.packed`).
CIRCLE = Layout("circle parameters", [
    ("radius", 1),         # [m]
    ("omega", 1),          # cruise phase rate 2 pi / period [rad/s]
    ("turns", 1),          # object turns about z per lap
    ("ramp_time", 1),      # [s]
    ("start_angle", 1),    # polar angle of the start point on the circle [rad]
    ("path_centre", 3),    # centre of the circle [m]
    ("centre_offset", 3),  # geometric centre seen from P, in P coordinates [m]
    ("R0", (3, 3)),        # attitude at phase 0, row-major
])

#: Point-to-point parameters (``traj[1:]``; :attr:`coopmanip_env.trajectory.PointToPoint.packed`).
POINT_TO_POINT = Layout("point-to-point parameters", [
    ("start_time", 1),     # the move begins [s]
    ("duration", 1),       # [s]
    ("start", 3),          # geometric centre before the move [m]
    ("end", 3),            # geometric centre after the move [m]
    ("axis", 3),           # unit rotation axis, inertial coordinates
    ("angle", 1),          # rotation about the axis over the move [rad]
    ("centre_offset", 3),  # geometric centre seen from P, in P coordinates [m]
    ("R0", (3, 3)),        # attitude before the move, row-major
])

#: Table parameters: the number of rows, the control period they were sampled with, then one
#: packed reference (REFERENCE) per control instant (the layout's repeated part: row k at
#: ``TABLE.agent_offset(k, "row")`` of the parameters).
TABLE = Layout("reference table parameters", [("n_rows", 1), ("dt", 1)], per_agent=[("row", REF_DIM)])

#: The parameter layout of each kind.
LAYOUTS = {KIND_LEMNISCATE: LEMNISCATE, KIND_CIRCLE: CIRCLE, KIND_POINT_TO_POINT: POINT_TO_POINT, KIND_TABLE: TABLE}

_R_P = REFERENCE["p"].offset
_R_R = REFERENCE["R"].offset
_R_V = REFERENCE["v"].offset
_R_W = REFERENCE["w"].offset
_R_A = REFERENCE["a"].offset
_R_AL = REFERENCE["alpha"].offset

_L_SIZE = LEMNISCATE["size"].offset
_L_OMEGA = LEMNISCATE["omega"].offset
_L_TURNS = LEMNISCATE["turns"].offset
_L_RAMP = LEMNISCATE["ramp_time"].offset
_L_HEIGHT = LEMNISCATE["height"].offset
_L_C0 = LEMNISCATE["path_centre"].offset
_L_RGC = LEMNISCATE["centre_offset"].offset
_L_R0 = LEMNISCATE["R0"].offset
_L_DIM = LEMNISCATE.fixed_size

_C_RADIUS = CIRCLE["radius"].offset
_C_OMEGA = CIRCLE["omega"].offset
_C_TURNS = CIRCLE["turns"].offset
_C_RAMP = CIRCLE["ramp_time"].offset
_C_ANGLE0 = CIRCLE["start_angle"].offset
_C_C0 = CIRCLE["path_centre"].offset
_C_RGC = CIRCLE["centre_offset"].offset
_C_R0 = CIRCLE["R0"].offset
_C_DIM = CIRCLE.fixed_size

_M_T0 = POINT_TO_POINT["start_time"].offset
_M_T = POINT_TO_POINT["duration"].offset
_M_START = POINT_TO_POINT["start"].offset
_M_END = POINT_TO_POINT["end"].offset
_M_AXIS = POINT_TO_POINT["axis"].offset
_M_ANGLE = POINT_TO_POINT["angle"].offset
_M_RGC = POINT_TO_POINT["centre_offset"].offset
_M_R0 = POINT_TO_POINT["R0"].offset
_M_DIM = POINT_TO_POINT.fixed_size

_T_NROWS = TABLE["n_rows"].offset
_T_ROWS = TABLE.fixed_size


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
    """The lemniscate reference at time t [s] for the parameters ``params`` (:data:`LEMNISCATE`),
    written into ``out`` (REF_DIM,) (packed as :data:`REFERENCE`; no allocation).

    Geometric centre: ``c(phi) = c0 + [a sin(phi), (a/2) sin(2 phi), b sin(phi)]``; attitude
    ``R_ref = Rz(n phi) R0`` (n = number of turns per lap); ``p_ref = c - R_ref r_gc``.
    """
    a = params[_L_SIZE]
    omega = params[_L_OMEGA]
    n = params[_L_TURNS]
    t_ramp = params[_L_RAMP]
    b = params[_L_HEIGHT]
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
        r0j = params[_L_R0 + j]
        r1j = params[_L_R0 + 3 + j]
        out[_R_R + j] = cz * r0j + -sz * r1j
        out[_R_R + 3 + j] = sz * r0j + cz * r1j
        out[_R_R + 6 + j] = params[_L_R0 + 6 + j]
    nphd = n * phd
    nphdd = n * phdd
    w0, w1, w2 = 0.0 * nphd, 0.0 * nphd, 1.0 * nphd
    al0, al1, al2 = 0.0 * nphdd, 0.0 * nphdd, 1.0 * nphdd
    # P = c - R r_gc: d = R r_gc is a body-fixed vector of the reference
    rg0, rg1, rg2 = params[_L_RGC], params[_L_RGC + 1], params[_L_RGC + 2]
    d0 = out[_R_R] * rg0 + out[_R_R + 1] * rg1 + out[_R_R + 2] * rg2
    d1 = out[_R_R + 3] * rg0 + out[_R_R + 4] * rg1 + out[_R_R + 5] * rg2
    d2 = out[_R_R + 6] * rg0 + out[_R_R + 7] * rg1 + out[_R_R + 8] * rg2
    wd0 = w1 * d2 - w2 * d1
    wd1 = w2 * d0 - w0 * d2
    wd2 = w0 * d1 - w1 * d0
    out[_R_P] = (params[_L_C0] + f_0) - d0
    out[_R_P + 1] = (params[_L_C0 + 1] + f_1) - d1
    out[_R_P + 2] = (params[_L_C0 + 2] + f_2) - d2
    out[_R_V] = g_0 * phd - wd0
    out[_R_V + 1] = g_1 * phd - wd1
    out[_R_V + 2] = g_2 * phd - wd2
    out[_R_W] = w0
    out[_R_W + 1] = w1
    out[_R_W + 2] = w2
    out[_R_A] = (h_0 * phd * phd + g_0 * phdd) - (al1 * d2 - al2 * d1) - (w1 * wd2 - w2 * wd1)
    out[_R_A + 1] = (h_1 * phd * phd + g_1 * phdd) - (al2 * d0 - al0 * d2) - (w2 * wd0 - w0 * wd2)
    out[_R_A + 2] = (h_2 * phd * phd + g_2 * phdd) - (al0 * d1 - al1 * d0) - (w0 * wd1 - w1 * wd0)
    out[_R_AL] = al0
    out[_R_AL + 1] = al1
    out[_R_AL + 2] = al2


@njit
def lemniscate_eval(t: float, params: np.ndarray) -> tuple:
    """:func:`lemniscate_into` returning (p, R, v, w, a, alpha) (views of one new (REF_DIM,) array)."""
    out = np.empty(REF_DIM)
    lemniscate_into(t, params, out)
    return out[0:3], out[3:12].reshape((3, 3)), out[12:15], out[15:18], out[18:21], out[21:24]


@njit_inline
def _centre_to_P_into(out: np.ndarray, c0: float, c1: float, c2: float, vc0: float, vc1: float, vc2: float,
                      ac0: float, ac1: float, ac2: float, w0: float, w1: float, w2: float,
                      al0: float, al1: float, al2: float, rg0: float, rg1: float, rg2: float) -> None:
    """Complete ``out`` (REF_DIM,), whose R block is already written, from the geometric centre's
    position, velocity and acceleration c, vc, ac, the spatial angular velocity and acceleration
    w, alpha and the centre seen from P in P coordinates r_gc: with the body-fixed d = R r_gc,
    p = c - d, v = vc - w x d, a = ac - alpha x d - w x (w x d)."""
    d0 = out[_R_R] * rg0 + out[_R_R + 1] * rg1 + out[_R_R + 2] * rg2
    d1 = out[_R_R + 3] * rg0 + out[_R_R + 4] * rg1 + out[_R_R + 5] * rg2
    d2 = out[_R_R + 6] * rg0 + out[_R_R + 7] * rg1 + out[_R_R + 8] * rg2
    wd0 = w1 * d2 - w2 * d1
    wd1 = w2 * d0 - w0 * d2
    wd2 = w0 * d1 - w1 * d0
    out[_R_P] = c0 - d0
    out[_R_P + 1] = c1 - d1
    out[_R_P + 2] = c2 - d2
    out[_R_V] = vc0 - wd0
    out[_R_V + 1] = vc1 - wd1
    out[_R_V + 2] = vc2 - wd2
    out[_R_W] = w0
    out[_R_W + 1] = w1
    out[_R_W + 2] = w2
    out[_R_A] = ac0 - (al1 * d2 - al2 * d1) - (w1 * wd2 - w2 * wd1)
    out[_R_A + 1] = ac1 - (al2 * d0 - al0 * d2) - (w2 * wd0 - w0 * wd2)
    out[_R_A + 2] = ac2 - (al0 * d1 - al1 * d0) - (w0 * wd1 - w1 * wd0)
    out[_R_AL] = al0
    out[_R_AL + 1] = al1
    out[_R_AL + 2] = al2


@njit
def circle_into(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """The circle reference at time t [s] for the parameters ``params`` (:data:`CIRCLE`),
    written into ``out`` (REF_DIM,).

    Geometric centre ``c = c0 + r [cos(th0 + phi), sin(th0 + phi), 0]`` (counter-clockwise
    about +z for a positive phase rate), attitude ``R = Rz(n phi) R0``; the phase phi is that of
    the lemniscate (:func:`_phase`: at rest at t = 0, rate ramped smoothly to 2 pi / period).
    """
    r = params[_C_RADIUS]
    n = params[_C_TURNS]
    phi, phd, phdd = _phase(t, params[_C_OMEGA], params[_C_RAMP])
    th = params[_C_ANGLE0] + phi
    ct, st = np.cos(th), np.sin(th)
    # d c / d phi = r [-sin, cos, 0], d^2 c / d phi^2 = r [-cos, -sin, 0]
    ang = n * phi
    cz, sz = np.cos(ang), np.sin(ang)
    for j in range(3):
        r0j = params[_C_R0 + j]
        r1j = params[_C_R0 + 3 + j]
        out[_R_R + j] = cz * r0j - sz * r1j
        out[_R_R + 3 + j] = sz * r0j + cz * r1j
        out[_R_R + 6 + j] = params[_C_R0 + 6 + j]
    phd2 = phd * phd
    _centre_to_P_into(
        out,
        params[_C_C0] + r * ct, params[_C_C0 + 1] + r * st, params[_C_C0 + 2],
        -r * st * phd, r * ct * phd, 0.0,
        -r * ct * phd2 - r * st * phdd, -r * st * phd2 + r * ct * phdd, 0.0,
        0.0, 0.0, n * phd,
        0.0, 0.0, n * phdd,
        params[_C_RGC], params[_C_RGC + 1], params[_C_RGC + 2],
    )


@njit
def _min_jerk(t: float, t0: float, duration: float) -> tuple[float, float, float]:
    """Minimum-jerk progress s(t) from 0 (t <= t0) to 1 (t >= t0 + duration): the quintic
    s = 10x^3 - 15x^4 + 6x^5 of x = (t - t0) / duration, zero rate and acceleration at both
    ends. Returns (s, ds/dt, d^2s/dt^2); exactly (0, 0, 0) before and (1, 0, 0) after."""
    x = (t - t0) / duration
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    x2 = x * x
    x3 = x2 * x
    s = 10.0 * x3 - 15.0 * x2 * x2 + 6.0 * x3 * x2
    sd = (30.0 * x2 - 60.0 * x3 + 30.0 * x2 * x2) / duration
    sdd = (60.0 * x - 180.0 * x2 + 120.0 * x3) / (duration * duration)
    return s, sd, sdd


@njit
def point_to_point_into(t: float, params: np.ndarray, out: np.ndarray) -> None:
    """The point-to-point reference at time t [s] for the parameters ``params``
    (:data:`POINT_TO_POINT`), written into ``out`` (REF_DIM,).

    With the minimum-jerk progress s(t) (:func:`_min_jerk`): geometric centre
    ``c = (1 - s) start + s end`` (exactly ``start`` before the move and ``end`` after it),
    attitude ``R = Rot(u, s angle) R0`` about the fixed unit axis u (Rodrigues:
    ``Rot = I + sin(th) [u]x + (1 - cos(th)) [u]x^2``), so w = s' angle u, alpha = s'' angle u.
    """
    s, sd, sdd = _min_jerk(t, params[_M_T0], params[_M_T])
    u0, u1, u2 = params[_M_AXIS], params[_M_AXIS + 1], params[_M_AXIS + 2]
    angle = params[_M_ANGLE]
    th = s * angle
    sn = np.sin(th)
    vc = 1.0 - np.cos(th)
    # Rot = I + sin K + (1 - cos) K^2 with K = [u]x and K^2 = u u^T - I (|u| = 1)
    q00 = 1.0 + vc * (u0 * u0 - 1.0)
    q11 = 1.0 + vc * (u1 * u1 - 1.0)
    q22 = 1.0 + vc * (u2 * u2 - 1.0)
    q01 = vc * u0 * u1 - sn * u2
    q10 = vc * u0 * u1 + sn * u2
    q02 = vc * u0 * u2 + sn * u1
    q20 = vc * u0 * u2 - sn * u1
    q12 = vc * u1 * u2 - sn * u0
    q21 = vc * u1 * u2 + sn * u0
    for j in range(3):
        r0j = params[_M_R0 + j]
        r1j = params[_M_R0 + 3 + j]
        r2j = params[_M_R0 + 6 + j]
        out[_R_R + j] = q00 * r0j + q01 * r1j + q02 * r2j
        out[_R_R + 3 + j] = q10 * r0j + q11 * r1j + q12 * r2j
        out[_R_R + 6 + j] = q20 * r0j + q21 * r1j + q22 * r2j
    e0 = params[_M_END] - params[_M_START]
    e1 = params[_M_END + 1] - params[_M_START + 1]
    e2 = params[_M_END + 2] - params[_M_START + 2]
    ws = sd * angle
    als = sdd * angle
    _centre_to_P_into(
        out,
        (1.0 - s) * params[_M_START] + s * params[_M_END],
        (1.0 - s) * params[_M_START + 1] + s * params[_M_END + 1],
        (1.0 - s) * params[_M_START + 2] + s * params[_M_END + 2],
        sd * e0, sd * e1, sd * e2,
        sdd * e0, sdd * e1, sdd * e2,
        ws * u0, ws * u1, ws * u2,
        als * u0, als * u1, als * u2,
        params[_M_RGC], params[_M_RGC + 1], params[_M_RGC + 2],
    )


@njit_inline
def table_into(k: int, params: np.ndarray, out: np.ndarray) -> None:
    """Row k of a reference table (parameters :data:`TABLE`) into ``out`` (REF_DIM,); NaN
    everywhere if the table has no row k (a step beyond the tabulated horizon is not silently
    given another instant's reference: the run's observations become non-finite)."""
    n_rows = int(params[_T_NROWS])
    if k < 0 or k >= n_rows:
        for j in range(REF_DIM):
            out[j] = np.nan
        return
    o = _T_ROWS + k * REF_DIM
    for j in range(REF_DIM):
        out[j] = params[o + j]


@njit_inline
def reference_into(k: int, t: float, traj: np.ndarray, out: np.ndarray) -> None:
    """The packed reference (REF_DIM,) of control step k, at time ``t = k dt`` [s], of the packed
    trajectory ``traj`` (``traj[0]`` the kind, then its parameters), written into ``out``.

    Closed-form kinds read t, the table reads row k (the caller passes both, computed as it
    computes its own clock: ``t = k * dt``). An unknown kind, or a zero vector, writes NaN.
    The lemniscate (the default) and the table are inlined into the caller; the other kinds are
    out-of-line calls (keeps the compiled step small).
    """
    kind = traj[TRAJ_KIND]
    n_par = traj.shape[0] - TRAJ_PARAMS
    if kind == KIND_LEMNISCATE:
        lemniscate_into(t, vector_view(traj, TRAJ_PARAMS, _L_DIM), out)
    elif kind == KIND_CIRCLE:
        circle_into(t, vector_view(traj, TRAJ_PARAMS, _C_DIM), out)
    elif kind == KIND_POINT_TO_POINT:
        point_to_point_into(t, vector_view(traj, TRAJ_PARAMS, _M_DIM), out)
    elif kind == KIND_TABLE:
        table_into(k, vector_view(traj, TRAJ_PARAMS, n_par), out)
    else:
        for j in range(REF_DIM):
            out[j] = np.nan


@njit
def reference_eval(k: int, t: float, traj: np.ndarray) -> np.ndarray:
    """:func:`reference_into` into a new (REF_DIM,) array (tests, Python callers)."""
    out = np.empty(REF_DIM)
    reference_into(k, t, traj, out)
    return out
