"""Rigid-body dynamics of the passive object at the measurement point P (docs/mathematics.md#2-object-dynamics).

Notation (docs/mathematics.md section 1): ``x = (p, R)``, ``xdot = [v; w]`` (velocity of P and angular velocity, both
in inertial coordinates), wrenches ``tau = [f; t]`` in inertial coordinates with the torque about
P. Inertial parameters in the order

    theta = [m, h_x, h_y, h_z, I_xx, I_yy, I_zz, I_xy, I_yz, I_zx]

with ``h = m r_b`` (centre of mass seen from P, P coordinates, kg m) and ``I`` the inertia about
P in P coordinates (kg m^2). All functions are pure and compiled (:mod:`coopmanip_env.compiled.jit`);
the compiled function is the implementation that tests check against first principles.

``M(x, theta) xddot + C(x, xdot, theta) xdot = tau_p`` with (docs/errata.md#erratum-1-coriolis-matrix-c applied)

    M = [[ m I3,     -[c]x                 ],      c = R h,  I_P = R I R^T
         [ [c]x,      I_P                  ]]
    C = [[ 0,        -[w]x [c]x             ],
         [ [w]x [c]x, [w]x I_P + [[c]x v]x  ]]
"""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.jit import njit, njit_inline
from coopmanip_env.compiled.linalg import inv3, mat3_mul, mat3_transpose, mat3_tuple
from coopmanip_env.compiled.rotations import quat_to_rot9, skew9

#: Names of the entries of theta, in order.
THETA_NAMES = ("m", "h_x", "h_y", "h_z", "I_xx", "I_yy", "I_zz", "I_xy", "I_yz", "I_zx")
#: Layout of the 13-vector of the true state ``[p(3), q(4: w, x, y, z), v(3), w(3)]``.
STATE_SLICES = {"p": slice(0, 3), "q": slice(3, 7), "v": slice(7, 10), "w": slice(10, 13)}
STATE_DIM = 13


# ----------------------------------------------------------------------------------------
# Parameter vector <-> physical quantities
# ----------------------------------------------------------------------------------------
@njit
def inertia_matrix(theta: np.ndarray) -> np.ndarray:
    """The 3x3 inertia tensor about P in P coordinates encoded in theta[4:10]."""
    I = np.empty((3, 3))
    I[0, 0] = theta[4]
    I[1, 1] = theta[5]
    I[2, 2] = theta[6]
    I[0, 1] = I[1, 0] = theta[7]
    I[1, 2] = I[2, 1] = theta[8]
    I[0, 2] = I[2, 0] = theta[9]
    return I


def theta_from_physical(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """theta (10,) from mass [kg], centre of mass r_b seen from P [m, P coordinates] and the
    inertia tensor about the centre of mass [kg m^2, P axes] (parallel-axis theorem)."""
    r = np.asarray(com, dtype=float).reshape(3)
    Ic = np.asarray(inertia_com, dtype=float).reshape(3, 3)
    I = Ic + mass * (r @ r * np.eye(3) - np.outer(r, r))
    h = mass * r
    return np.array([mass, *h, I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[1, 2], I[0, 2]])


def physical_from_theta(theta: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Inverse of :func:`theta_from_physical`: (mass, r_b (3,), inertia about the CoM (3, 3))."""
    theta = np.asarray(theta, dtype=float)
    m = float(theta[0])
    r = theta[1:4] / m
    I = inertia_matrix(theta)
    Ic = I - m * (r @ r * np.eye(3) - np.outer(r, r))
    return m, r, Ic


# ----------------------------------------------------------------------------------------
# Pseudo-inertia (physical consistency)
# ----------------------------------------------------------------------------------------
def _pseudo_inertia_basis() -> np.ndarray:
    E = np.zeros((10, 4, 4))
    E[0, 3, 3] = 1.0
    for k in range(3):
        E[1 + k, k, 3] = E[1 + k, 3, k] = 1.0
    # 0.5 tr(I) I3 - I: the diagonal entry (j, j) is 0.5 (I_kk + I_ll - I_jj) for {j, k, l}
    for a in range(3):
        for j in range(3):
            E[4 + a, j, j] = 0.5 if j != a else -0.5
    # off-diagonals enter with a minus sign: Ixy -> (0,1), Iyz -> (1,2), Izx -> (0,2)
    for a, (i, j) in enumerate(((0, 1), (1, 2), (0, 2))):
        E[7 + a, i, j] = E[7 + a, j, i] = -1.0
    return E


#: ``PSEUDO_INERTIA_BASIS[a] = dJ/dtheta_a``, constant (10, 4, 4).
PSEUDO_INERTIA_BASIS = _pseudo_inertia_basis()


@njit_inline
def pseudo_inertia_into(theta: np.ndarray, J: np.ndarray) -> None:
    """``J <- pseudo_inertia(theta)`` (4, 4), preallocated (no allocation)."""
    # inertia entries I_xx, I_yy, I_zz, I_xy, I_yz, I_zx = theta[4:10]
    tr = theta[4] + theta[5] + theta[6]
    half = 0.5 * tr
    J[0, 0] = -theta[4] + half
    J[1, 1] = -theta[5] + half
    J[2, 2] = -theta[6] + half
    J[0, 1] = J[1, 0] = -theta[7]
    J[1, 2] = J[2, 1] = -theta[8]
    J[0, 2] = J[2, 0] = -theta[9]
    for i in range(3):
        J[i, 3] = theta[1 + i]
        J[3, i] = theta[1 + i]
    J[3, 3] = theta[0]


@njit
def pseudo_inertia(theta: np.ndarray) -> np.ndarray:
    """J(theta) (4, 4), the paper's f(theta): [[0.5 tr(I) I3 - I, h], [h^T, m]]. Linear in theta."""
    J = np.empty((4, 4))
    pseudo_inertia_into(theta, J)
    return J


@njit_inline
def theta_from_pseudo_inertia_into(J: np.ndarray, theta: np.ndarray) -> None:
    """``theta (10,) <- theta_from_pseudo_inertia(J)``, preallocated (theta must not alias J)."""
    # the symmetric part Js = 0.5 (J + J^T), entry by entry (Js_kk = J_kk exactly)
    s00 = 0.5 * (J[0, 0] + J[0, 0])
    s11 = 0.5 * (J[1, 1] + J[1, 1])
    s22 = 0.5 * (J[2, 2] + J[2, 2])
    theta[0] = 0.5 * (J[3, 3] + J[3, 3])
    for i in range(3):
        theta[1 + i] = 0.5 * (J[i, 3] + J[3, i])
    # Sigma = 0.5 tr(I) I3 - I  =>  tr(Sigma) = 0.5 tr(I),  I = tr(Sigma) I3 - Sigma
    trS = s00 + s11 + s22
    theta[4] = trS - s00
    theta[5] = trS - s11
    theta[6] = trS - s22
    theta[7] = -(0.5 * (J[0, 1] + J[1, 0]))
    theta[8] = -(0.5 * (J[1, 2] + J[2, 1]))
    theta[9] = -(0.5 * (J[0, 2] + J[2, 0]))


@njit
def theta_from_pseudo_inertia(J: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pseudo_inertia` (reads the symmetric part of J)."""
    theta = np.empty(10)
    theta_from_pseudo_inertia_into(J, theta)
    return theta


def is_physically_consistent(theta: np.ndarray, tol: float = 0.0) -> bool:
    """True iff J(theta) is positive definite (smallest eigenvalue > tol) (Wensing et al. 2017)."""
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (10,) or not np.all(np.isfinite(theta)):
        return False
    return bool(np.linalg.eigvalsh(pseudo_inertia(theta)).min() > tol)


# ----------------------------------------------------------------------------------------
# M, C and the regressor
# ----------------------------------------------------------------------------------------
@njit_inline
def _inertia_at_p9(R: tuple, theta: np.ndarray) -> tuple:
    """I_P = R I R^T (row-major 9-tuple) in the operation order of ``mm(mm(R, I), R.T)``."""
    I = (theta[4], theta[7], theta[9], theta[7], theta[5], theta[8], theta[9], theta[8], theta[6])
    return mat3_mul(mat3_mul(R, I), mat3_transpose(R))


@njit_inline
def _com_offset3(R: tuple, theta: np.ndarray) -> tuple:
    """c = R h (h = theta[1:4]) in the order of ``mv``."""
    return (R[0] * theta[1] + R[1] * theta[2] + R[2] * theta[3],
            R[3] * theta[1] + R[4] * theta[2] + R[5] * theta[3],
            R[6] * theta[1] + R[7] * theta[2] + R[8] * theta[3])


@njit_inline
def mass_matrix_into(R: np.ndarray, theta: np.ndarray, M: np.ndarray) -> None:
    """``M <- mass_matrix(R, theta)`` (6, 6), preallocated (no allocation)."""
    R9 = mat3_tuple(R)
    c0, c1, c2 = _com_offset3(R9, theta)
    Sc = skew9(c0, c1, c2)
    IP = _inertia_at_p9(R9, theta)
    for i in range(3):
        for j in range(3):
            M[i, j] = theta[0] if i == j else 0.0
            M[i, 3 + j] = -Sc[3 * i + j]
            M[3 + i, j] = Sc[3 * i + j]
            M[3 + i, 3 + j] = IP[3 * i + j]


@njit
def mass_matrix(R: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """M(x, theta) (6, 6), symmetric; positive definite for physically consistent theta."""
    M = np.empty((6, 6))
    mass_matrix_into(R, theta, M)
    return M


@njit
def mass_matrix_solve_into(R: np.ndarray, theta: np.ndarray, B: np.ndarray) -> bool:
    """``B (6, k) <- M(x, theta)^-1 B`` in place for k right-hand sides (no allocation, no 6x6
    factorisation).

    Block elimination: with c = R h, ``M [x_v; x_w] = [a_v; a_w]`` gives
    ``S x_w = a_w - c x (a_v / m)`` and ``x_v = a_v / m + (c x x_w) / m``, where the Schur
    complement ``S = I_P + [c]x [c]x / m`` is the inertia about the centre of mass in inertial
    axes (positive definite for physically consistent theta), inverted by cofactors. Returns
    False (B unchanged) if M is singular (m = 0 or det S = 0).
    """
    R9 = mat3_tuple(R)
    c0, c1, c2 = _com_offset3(R9, theta)
    IP = _inertia_at_p9(R9, theta)
    m = theta[0]
    if m == 0.0:
        return False
    im = 1.0 / m
    cc = c0 * c0 + c1 * c1 + c2 * c2
    # S = I_P + (c c^T - |c|^2 I3) / m
    s00 = IP[0] + (c0 * c0 - cc) * im
    s01 = IP[1] + (c0 * c1) * im
    s02 = IP[2] + (c0 * c2) * im
    s10 = IP[3] + (c1 * c0) * im
    s11 = IP[4] + (c1 * c1 - cc) * im
    s12 = IP[5] + (c1 * c2) * im
    s20 = IP[6] + (c2 * c0) * im
    s21 = IP[7] + (c2 * c1) * im
    s22 = IP[8] + (c2 * c2 - cc) * im
    k00 = s11 * s22 - s12 * s21
    k10 = s12 * s20 - s10 * s22
    k20 = s10 * s21 - s11 * s20
    det = s00 * k00 + s01 * k10 + s02 * k20
    if det == 0.0:
        return False
    idet = 1.0 / det
    # S^-1 (cofactors)
    i00, i10, i20 = k00 * idet, k10 * idet, k20 * idet
    i01 = (s02 * s21 - s01 * s22) * idet
    i11 = (s00 * s22 - s02 * s20) * idet
    i21 = (s01 * s20 - s00 * s21) * idet
    i02 = (s01 * s12 - s02 * s11) * idet
    i12 = (s02 * s10 - s00 * s12) * idet
    i22 = (s00 * s11 - s01 * s10) * idet
    for j in range(B.shape[1]):
        u0, u1, u2 = B[0, j] * im, B[1, j] * im, B[2, j] * im
        r0 = B[3, j] - (c1 * u2 - c2 * u1)
        r1 = B[4, j] - (c2 * u0 - c0 * u2)
        r2 = B[5, j] - (c0 * u1 - c1 * u0)
        x0 = i00 * r0 + i01 * r1 + i02 * r2
        x1 = i10 * r0 + i11 * r1 + i12 * r2
        x2 = i20 * r0 + i21 * r1 + i22 * r2
        B[0, j] = u0 + (c1 * x2 - c2 * x1) * im
        B[1, j] = u1 + (c2 * x0 - c0 * x2) * im
        B[2, j] = u2 + (c0 * x1 - c1 * x0) * im
        B[3, j] = x0
        B[4, j] = x1
        B[5, j] = x2
    return True


@njit_inline
def coriolis_matrix_into(R: np.ndarray, v: np.ndarray, w: np.ndarray, theta: np.ndarray, C: np.ndarray) -> None:
    """``C <- coriolis_matrix(R, v, w, theta)`` (6, 6), preallocated (no allocation)."""
    R9 = mat3_tuple(R)
    c0, c1, c2 = _com_offset3(R9, theta)
    IP = _inertia_at_p9(R9, theta)
    Sw = skew9(w[0], w[1], w[2])
    WC = mat3_mul(Sw, skew9(c0, c1, c2))
    SwIP = mat3_mul(Sw, IP)
    # [c x v]x
    Scv = skew9(c1 * v[2] - c2 * v[1], c2 * v[0] - c0 * v[2], c0 * v[1] - c1 * v[0])
    for i in range(3):
        for j in range(3):
            C[i, j] = 0.0
            C[i, 3 + j] = -WC[3 * i + j]
            C[3 + i, j] = WC[3 * i + j]
            C[3 + i, 3 + j] = SwIP[3 * i + j] + Scv[3 * i + j]


@njit
def coriolis_matrix(R: np.ndarray, v: np.ndarray, w: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """C(x, xdot, theta) (6, 6) with the signs of docs/errata.md, erratum 1; ``Mdot - 2C`` is skew."""
    C = np.empty((6, 6))
    coriolis_matrix_into(R, v, w, theta, C)
    return C


@njit_inline
def _cross3(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> tuple:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit_inline
def _inertia_action_column(al0: float, al1: float, al2: float, k: int) -> tuple:
    """Column k (3-tuple, zeros included) of the (3, 6) matrix L(alpha) with
    ``I @ alpha = L(alpha) @ theta[4:10]``, alpha = (al0, al1, al2)."""
    if k == 0:
        return al0, 0.0, 0.0
    if k == 1:
        return 0.0, al1, 0.0
    if k == 2:
        return 0.0, 0.0, al2
    if k == 3:
        return al1, al0, 0.0
    if k == 4:
        return 0.0, al2, al1
    return al2, 0.0, al0


@njit
def regressor_into(R: np.ndarray, v: np.ndarray, w: np.ndarray, a: np.ndarray, b: np.ndarray, Y: np.ndarray) -> None:
    """``Y <- regressor(R, v, w, a, b)`` (6, 10), preallocated (no allocation)."""
    # only the structural zeros are cleared (the mass column's torque rows, the inertia
    # columns' force rows); every other entry is written below
    for i in range(3):
        Y[i, 0] = a[i]
        Y[3 + i, 0] = 0.0
        for k in range(4, 10):
            Y[i, k] = 0.0
    w0, w1, w2 = w[0], w[1], w[2]
    for j in range(3):
        c0, c1, c2 = R[0, j], R[1, j], R[2, j]
        # force rows: a_w x c + w x (b_w x c)
        t0, t1, t2 = _cross3(b[3], b[4], b[5], c0, c1, c2)
        u0, u1, u2 = _cross3(w0, w1, w2, t0, t1, t2)
        t0, t1, t2 = _cross3(a[3], a[4], a[5], c0, c1, c2)
        Y[0, 1 + j] = t0 + u0
        Y[1, 1 + j] = t1 + u1
        Y[2, 1 + j] = t2 + u2
        # torque rows: -w x (b_v x c) - a_v x c + b_w x (v x c)
        t0, t1, t2 = _cross3(b[0], b[1], b[2], c0, c1, c2)
        u0, u1, u2 = _cross3(w0, w1, w2, t0, t1, t2)
        t0, t1, t2 = _cross3(a[0], a[1], a[2], c0, c1, c2)
        y0, y1, y2 = -u0 - t0, -u1 - t1, -u2 - t2
        t0, t1, t2 = _cross3(v[0], v[1], v[2], c0, c1, c2)
        u0, u1, u2 = _cross3(b[3], b[4], b[5], t0, t1, t2)
        Y[3, 1 + j] = y0 + u0
        Y[4, 1 + j] = y1 + u1
        Y[5, 1 + j] = y2 + u2
    # inertia columns, with alpha = R^T a_w and beta = R^T b_w (body coordinates)
    al0 = ((0.0 + R[0, 0] * a[3]) + R[1, 0] * a[4]) + R[2, 0] * a[5]
    al1 = ((0.0 + R[0, 1] * a[3]) + R[1, 1] * a[4]) + R[2, 1] * a[5]
    al2 = ((0.0 + R[0, 2] * a[3]) + R[1, 2] * a[4]) + R[2, 2] * a[5]
    be0 = ((0.0 + R[0, 0] * b[3]) + R[1, 0] * b[4]) + R[2, 0] * b[5]
    be1 = ((0.0 + R[0, 1] * b[3]) + R[1, 1] * b[4]) + R[2, 1] * b[5]
    be2 = ((0.0 + R[0, 2] * b[3]) + R[1, 2] * b[4]) + R[2, 2] * b[5]
    for k in range(6):
        # q1 = R L(alpha)[:, k], q2 = R L(beta)[:, k]
        la0, la1, la2 = _inertia_action_column(al0, al1, al2, k)
        lb0, lb1, lb2 = _inertia_action_column(be0, be1, be2, k)
        q10 = R[0, 0] * la0 + R[0, 1] * la1 + R[0, 2] * la2
        q11 = R[1, 0] * la0 + R[1, 1] * la1 + R[1, 2] * la2
        q12 = R[2, 0] * la0 + R[2, 1] * la1 + R[2, 2] * la2
        q20 = R[0, 0] * lb0 + R[0, 1] * lb1 + R[0, 2] * lb2
        q21 = R[1, 0] * lb0 + R[1, 1] * lb1 + R[1, 2] * lb2
        q22 = R[2, 0] * lb0 + R[2, 1] * lb1 + R[2, 2] * lb2
        t0, t1, t2 = _cross3(w0, w1, w2, q20, q21, q22)
        Y[3, 4 + k] = q10 + t0
        Y[4, 4 + k] = q11 + t1
        Y[5, 4 + k] = q12 + t2


@njit
def regressor(R: np.ndarray, v: np.ndarray, w: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Y(x, xdot, a, b) (6, 10) with ``Y @ theta = M(x, theta) a + C(x, xdot, theta) b``.

    ``xdot = [v; w]``; ``a``, ``b`` are 6-vectors. The paper's ``Y_theta(x, xdot, xddot)`` is
    ``regressor(R, v, w, xddot, xdot)`` and its ``Ybar_theta(x, xdot, xi, xidot)`` (11) is
    ``regressor(R, v, w, xidot, xi)``.

    Column by column (c_j = R e_j, the body axes in I):
    - m:   [a_v; 0]
    - h_j: [a_w x c_j + w x (b_w x c_j);  -a_v x c_j - w x (b_v x c_j) + b_w x (v x c_j)]
    - I_k: [0; R E_k R^T a_w + w x (R E_k R^T b_w)], E_k the unit symmetric matrix of entry k.
    """
    Y = np.empty((6, 10))
    regressor_into(R, v, w, a, b, Y)
    return Y


# ----------------------------------------------------------------------------------------
# Forward dynamics and integration (the plant)
# ----------------------------------------------------------------------------------------
@njit
def com_form(theta: np.ndarray) -> tuple:
    """(m, r_b (3,), Ic (3, 3), Ic^-1 (3, 3)): mass, CoM seen from P and inertia about the CoM
    (body axes), the form the integrator uses."""
    m = theta[0]
    r = theta[1:4] / m
    Ic = inertia_matrix(theta) - m * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    return m, r, Ic, inv3(Ic)


@njit_inline
def body_tuple(m: float, r_b: np.ndarray, Ic: np.ndarray, Ic_inv: np.ndarray) -> tuple:
    """The integrator's form of the body (:func:`com_form`) as scalars: ``(m, r_b (3-tuple),
    Ic (row-major 9-tuple), Ic^-1 (9-tuple))``. Tuples live in registers: the stage loop then
    reads no array (no view, no reference count)."""
    return (
        m,
        (r_b[0], r_b[1], r_b[2]),
        (Ic[0, 0], Ic[0, 1], Ic[0, 2], Ic[1, 0], Ic[1, 1], Ic[1, 2], Ic[2, 0], Ic[2, 1], Ic[2, 2]),
        (Ic_inv[0, 0], Ic_inv[0, 1], Ic_inv[0, 2], Ic_inv[1, 0], Ic_inv[1, 1], Ic_inv[1, 2],
         Ic_inv[2, 0], Ic_inv[2, 1], Ic_inv[2, 2]),
    )


@njit_inline
def accelerations9(R: tuple, w0: float, w1: float, w2: float, tau: tuple, body: tuple) -> tuple:
    """:func:`forward_dynamics` on scalars: R a row-major 9-tuple, tau_p a 6-tuple, ``body`` of
    :func:`body_tuple`; returns (vdot (3), wdot (3)) as a 6-tuple. The operation order is that
    of the array form ``c = R r_b``, ``t_c = t - c x f``, ``wdot = R Ic^-1 (R^T t_c - wb x Ic wb)``,
    ``vdot = f/m - wdot x c - w x (w x c)``."""
    m, r_b, Ic, Ici = body
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = R
    f0, f1, f2, t0, t1, t2 = tau
    c0 = R00 * r_b[0] + R01 * r_b[1] + R02 * r_b[2]
    c1 = R10 * r_b[0] + R11 * r_b[1] + R12 * r_b[2]
    c2 = R20 * r_b[0] + R21 * r_b[1] + R22 * r_b[2]
    tc0 = t0 - (c1 * f2 - c2 * f1)
    tc1 = t1 - (c2 * f0 - c0 * f2)
    tc2 = t2 - (c0 * f1 - c1 * f0)
    # rotational dynamics in body axes: Ic wbdot = R^T t_c - wb x Ic wb (wb = R^T w)
    wb0 = R00 * w0 + R10 * w1 + R20 * w2
    wb1 = R01 * w0 + R11 * w1 + R21 * w2
    wb2 = R02 * w0 + R12 * w1 + R22 * w2
    h0 = Ic[0] * wb0 + Ic[1] * wb1 + Ic[2] * wb2
    h1 = Ic[3] * wb0 + Ic[4] * wb1 + Ic[5] * wb2
    h2 = Ic[6] * wb0 + Ic[7] * wb1 + Ic[8] * wb2
    a0 = (R00 * tc0 + R10 * tc1 + R20 * tc2) - (wb1 * h2 - wb2 * h1)
    a1 = (R01 * tc0 + R11 * tc1 + R21 * tc2) - (wb2 * h0 - wb0 * h2)
    a2 = (R02 * tc0 + R12 * tc1 + R22 * tc2) - (wb0 * h1 - wb1 * h0)
    b0 = Ici[0] * a0 + Ici[1] * a1 + Ici[2] * a2
    b1 = Ici[3] * a0 + Ici[4] * a1 + Ici[5] * a2
    b2 = Ici[6] * a0 + Ici[7] * a1 + Ici[8] * a2
    wd0 = R00 * b0 + R01 * b1 + R02 * b2
    wd1 = R10 * b0 + R11 * b1 + R12 * b2
    wd2 = R20 * b0 + R21 * b1 + R22 * b2
    wc0 = w1 * c2 - w2 * c1
    wc1 = w2 * c0 - w0 * c2
    wc2 = w0 * c1 - w1 * c0
    return (
        (f0 / m - (wd1 * c2 - wd2 * c1)) - (w1 * wc2 - w2 * wc1),
        (f1 / m - (wd2 * c0 - wd0 * c2)) - (w2 * wc0 - w0 * wc2),
        (f2 / m - (wd0 * c1 - wd1 * c0)) - (w0 * wc1 - w1 * wc0),
        wd0, wd1, wd2,
    )


#: The load of no agent (:func:`grasp_load`).
ZERO_LOAD = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit_inline
def load_add(load: tuple, g0: float, g1: float, g2: float, f0: float, f1: float, f2: float,
             t0: float, t1: float, t2: float) -> tuple:
    """``load`` (:func:`grasp_load`) plus one agent: grasp point g (body axes) and wrench [f; t]."""
    F0, F1, F2, T0, T1, T2, K00, K01, K02, K10, K11, K12, K20, K21, K22 = load
    return (F0 + f0, F1 + f1, F2 + f2, T0 + t0, T1 + t1, T2 + t2,
            K00 + g0 * f0, K01 + g0 * f1, K02 + g0 * f2,
            K10 + g1 * f0, K11 + g1 * f1, K12 + g1 * f2,
            K20 + g2 * f0, K21 + g2 * f1, K22 + g2 * f2)


@njit_inline
def grasp_load(grasp: np.ndarray, go: int, delivered: np.ndarray, do: int, n: int) -> tuple:
    """The part of the agents' wrenches that does not depend on the attitude, as a 15-tuple
    ``(F (3), T (3), K (row-major 3x3))``: ``F = sum_i f_i``, ``T = sum_i t_i``,
    ``K[d, c] = sum_i g_i[d] f_i[c]`` (:func:`load_add` per agent, from :data:`ZERO_LOAD`).

    ``grasp``: the N grasp points (body axes, m) stored row-major from ``grasp[go]``;
    ``delivered``: the N inertial wrenches [N, N m] stored row-major from ``delivered[do]``
    (both 1-D arrays, read flat). With it the moment of the forces at P is
    ``sum_i (R g_i) x f_i = eps_abc (R K)_bc`` (:func:`wrench_from_load`): one 3x3 product per
    RK4 stage instead of N cross products, and the grasp data is read once per step, not once
    per stage.
    """
    load = ZERO_LOAD
    for i in range(n):
        g = go + 3 * i
        r = do + 6 * i
        load = load_add(load, grasp[g], grasp[g + 1], grasp[g + 2], delivered[r], delivered[r + 1], delivered[r + 2],
                        delivered[r + 3], delivered[r + 4], delivered[r + 5])
    return load


@njit_inline
def wrench_from_load(R: tuple, load: tuple) -> tuple:
    """tau_p (6-tuple) = sum_i H(R, r_i) tau_i from :func:`grasp_load` and R (row-major 9-tuple):
    ``[F; T + m]`` with ``m_a = eps_abc P_bc``, ``P = R K`` (only its off-diagonal entries)."""
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = R
    F0, F1, F2, T0, T1, T2, K00, K01, K02, K10, K11, K12, K20, K21, K22 = load
    P01 = R00 * K01 + R01 * K11 + R02 * K21
    P02 = R00 * K02 + R01 * K12 + R02 * K22
    P10 = R10 * K00 + R11 * K10 + R12 * K20
    P12 = R10 * K02 + R11 * K12 + R12 * K22
    P20 = R20 * K00 + R21 * K10 + R22 * K20
    P21 = R20 * K01 + R21 * K11 + R22 * K21
    return F0, F1, F2, T0 + (P12 - P21), T1 + (P20 - P02), T2 + (P01 - P10)


@njit
def forward_dynamics(
    R: np.ndarray, w: np.ndarray, tau_p: np.ndarray, m: float, r_b: np.ndarray, Ic: np.ndarray, Ic_inv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Accelerations (vdot, wdot) of P for the wrench tau_p at P (Newton-Euler about the CoM).

    Equivalent to ``solve(M, tau_p - C xdot)``, but closed form: the translational dynamics act
    on the centre of mass, the rotational ones about it, and P's acceleration follows by rigid
    kinematics ``vdot_P = a_c - wdot x c - w x (w x c)`` with ``c = R r_b``. ``v`` does not enter.
    """
    tau = (tau_p[0], tau_p[1], tau_p[2], tau_p[3], tau_p[4], tau_p[5])
    acc = np.empty(6)
    acc[0], acc[1], acc[2], acc[3], acc[4], acc[5] = accelerations9(mat3_tuple(R), w[0], w[1], w[2], tau,
                                                                    body_tuple(m, r_b, Ic, Ic_inv))
    return acc[0:3], acc[3:6]


@njit
def total_wrench(R: np.ndarray, grasp: np.ndarray, delivered: np.ndarray) -> np.ndarray:
    """tau_p (6,) = sum_i H(R, r_i) tau_i for delivered grasp wrenches (N, 6) at grasp (N, 3)."""
    g = np.ascontiguousarray(grasp).ravel()
    tau = np.empty(6)
    load = grasp_load(g, 0, np.ascontiguousarray(delivered).ravel(), 0, delivered.shape[0])
    tau[0], tau[1], tau[2], tau[3], tau[4], tau[5] = wrench_from_load(mat3_tuple(R), load)
    return tau


@njit_inline
def state_derivative_at(x: np.ndarray, xo: int, body: tuple, load: tuple, dx: np.ndarray, do: int) -> None:
    """:func:`state_derivative` of the state ``x[xo:xo+13]`` into ``dx[do:do+13]`` (no allocation;
    the two ranges must not overlap); ``body`` of :func:`body_tuple`, ``load`` of :func:`grasp_load`."""
    q0, q1, q2, q3 = x[xo + 3], x[xo + 4], x[xo + 5], x[xo + 6]
    w0, w1, w2 = x[xo + 10], x[xo + 11], x[xo + 12]
    R = quat_to_rot9(q0, q1, q2, q3)
    tau = wrench_from_load(R, load)
    dx[do + 7], dx[do + 8], dx[do + 9], dx[do + 10], dx[do + 11], dx[do + 12] = accelerations9(R, w0, w1, w2, tau, body)
    dx[do + 0] = x[xo + 7]
    dx[do + 1] = x[xo + 8]
    dx[do + 2] = x[xo + 9]
    # 0.5 [0, w] * q (Hamilton product, the scalar part of the left factor is zero)
    dx[do + 3] = 0.5 * (-w0 * q1 - w1 * q2 - w2 * q3)
    dx[do + 4] = 0.5 * (w0 * q0 + w1 * q3 - w2 * q2)
    dx[do + 5] = 0.5 * (-w0 * q3 + w1 * q0 + w2 * q1)
    dx[do + 6] = 0.5 * (w0 * q2 - w1 * q1 + w2 * q0)


@njit
def state_derivative(
    x: np.ndarray, m: float, r_b: np.ndarray, Ic: np.ndarray, Ic_inv: np.ndarray, grasp: np.ndarray, delivered: np.ndarray
) -> np.ndarray:
    """d/dt of the 13-state ``[p, q, v, w]`` with the grasp wrenches (inertial) held constant.

    Quaternion kinematics for a spatial angular velocity: ``qdot = 0.5 [0, w] * q``.
    """
    dx = np.empty(13)
    g = np.ascontiguousarray(grasp).ravel()
    load = grasp_load(g, 0, np.ascontiguousarray(delivered).ravel(), 0, delivered.shape[0])
    state_derivative_at(x, 0, body_tuple(m, r_b, Ic, Ic_inv), load, dx, 0)
    return dx


#: Size of the scratch vector of :func:`rk4_inplace` / :func:`integrate_inplace`.
RK4_WORK = 65


@njit
def rk4_inplace(x: np.ndarray, dt: float, body: tuple, load: tuple, work: np.ndarray) -> None:
    """:func:`rk4_step` overwriting x (13,); ``work`` (>= RK4_WORK,) is scratch (no allocation).

    ``work[13 s : 13 s + 13]`` holds k_{s+1} and ``work[52:65]`` the stage state (x, x + dt/2 k_1,
    x + dt/2 k_2, x + dt k_3); one call site, so the inlined derivative is compiled once.
    """
    hd = 0.5 * dt
    for i in range(13):
        work[52 + i] = x[i]
    for s in range(4):
        state_derivative_at(work, 52, body, load, work, 13 * s)
        if s < 3:
            h = dt if s == 2 else hd
            for i in range(13):
                work[52 + i] = x[i] + h * work[13 * s + i]
    c = dt / 6.0
    for i in range(13):
        x[i] = x[i] + c * (work[i] + 2.0 * work[13 + i] + 2.0 * work[26 + i] + work[39 + i])
    nq = np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    for i in range(3, 7):
        x[i] = x[i] / nq


@njit_inline
def integrate_inplace(x: np.ndarray, duration: float, n_sub: int, body: tuple, load: tuple, work: np.ndarray) -> None:
    """:func:`integrate` overwriting x (13,), ``body`` of :func:`body_tuple`, ``load`` of
    :func:`grasp_load`; ``work`` (>= RK4_WORK,) is scratch (no allocation)."""
    h = duration / n_sub
    for _ in range(n_sub):
        rk4_inplace(x, h, body, load, work)


@njit
def rk4_step(
    x: np.ndarray,
    dt: float,
    m: float,
    r_b: np.ndarray,
    Ic: np.ndarray,
    Ic_inv: np.ndarray,
    grasp: np.ndarray,
    delivered: np.ndarray,
) -> np.ndarray:
    """One classical RK4 step of length dt [s]; the quaternion is renormalised afterwards.

    The renormalisation is a projection onto the unit sphere that changes the state by
    O(dt^5), so the scheme stays 4th order, and R = quat_to_rot(q) is orthogonal to rounding
    error at every step however many steps are taken.
    """
    return integrate(x, dt, 1, m, r_b, Ic, Ic_inv, grasp, delivered)


@njit
def integrate(
    x: np.ndarray,
    duration: float,
    n_sub: int,
    m: float,
    r_b: np.ndarray,
    Ic: np.ndarray,
    Ic_inv: np.ndarray,
    grasp: np.ndarray,
    delivered: np.ndarray,
) -> np.ndarray:
    """Advance the state by ``duration`` [s] in ``n_sub`` RK4 sub-steps (wrenches held constant)."""
    xn = x.copy()
    g = np.ascontiguousarray(grasp).ravel()
    load = grasp_load(g, 0, np.ascontiguousarray(delivered).ravel(), 0, delivered.shape[0])
    integrate_inplace(xn, duration, n_sub, body_tuple(m, r_b, Ic, Ic_inv), load, np.empty(RK4_WORK))
    return xn
