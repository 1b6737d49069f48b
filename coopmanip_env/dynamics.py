"""Rigid-body dynamics of the passive object at the measurement point P (SPEC 1-2).

Notation (SPEC 1): ``x = (p, R)``, ``xdot = [v; w]`` (velocity of P and angular velocity, both
in inertial coordinates), wrenches ``tau = [f; t]`` in inertial coordinates with the torque about
P. Inertial parameters in the order

    theta = [m, h_x, h_y, h_z, I_xx, I_yy, I_zz, I_xy, I_yz, I_zx]

with ``h = m r_b`` (centre of mass seen from P, P coordinates, kg m) and ``I`` the inertia about
P in P coordinates (kg m^2). All functions are pure and compiled (:mod:`coopmanip_env._jit`);
the compiled function is the implementation that tests check against first principles.

``M(x, theta) xddot + C(x, xdot, theta) xdot = tau_p`` with (erratum 1 applied)

    M = [[ m I3,     -[c]x                 ],      c = R h,  I_P = R I R^T
         [ [c]x,      I_P                  ]]
    C = [[ 0,        -[w]x [c]x             ],
         [ [w]x [c]x, [w]x I_P + [[c]x v]x  ]]
"""

from __future__ import annotations

import numpy as np

from coopmanip_env._jit import njit
from coopmanip_env.so3 import cross, inv3, mm, mtv, mv, quat_mul, quat_to_rot, skew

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


@njit
def pseudo_inertia(theta: np.ndarray) -> np.ndarray:
    """J(theta) (4, 4), the paper's f(theta): [[0.5 tr(I) I3 - I, h], [h^T, m]]. Linear in theta."""
    I = inertia_matrix(theta)
    J = np.zeros((4, 4))
    tr = I[0, 0] + I[1, 1] + I[2, 2]
    for i in range(3):
        for j in range(3):
            J[i, j] = -I[i, j]
        J[i, i] += 0.5 * tr
        J[i, 3] = theta[1 + i]
        J[3, i] = theta[1 + i]
    J[3, 3] = theta[0]
    return J


@njit
def theta_from_pseudo_inertia(J: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pseudo_inertia` (reads the symmetric part of J)."""
    Js = 0.5 * (J + J.T)
    theta = np.empty(10)
    theta[0] = Js[3, 3]
    theta[1:4] = Js[0:3, 3]
    # Sigma = 0.5 tr(I) I3 - I  =>  tr(Sigma) = 0.5 tr(I),  I = tr(Sigma) I3 - Sigma
    trS = Js[0, 0] + Js[1, 1] + Js[2, 2]
    theta[4] = trS - Js[0, 0]
    theta[5] = trS - Js[1, 1]
    theta[6] = trS - Js[2, 2]
    theta[7] = -Js[0, 1]
    theta[8] = -Js[1, 2]
    theta[9] = -Js[0, 2]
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
@njit
def mass_matrix(R: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """M(x, theta) (6, 6), symmetric; positive definite for physically consistent theta."""
    c = mv(R, theta[1:4])
    Sc = skew(c)
    IP = mm(mm(R, inertia_matrix(theta)), R.T)
    M = np.zeros((6, 6))
    for i in range(3):
        M[i, i] = theta[0]
        for j in range(3):
            M[i, 3 + j] = -Sc[i, j]
            M[3 + i, j] = Sc[i, j]
            M[3 + i, 3 + j] = IP[i, j]
    return M


@njit
def coriolis_matrix(R: np.ndarray, v: np.ndarray, w: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """C(x, xdot, theta) (6, 6) with the signs of erratum 1; ``Mdot - 2C`` is skew."""
    c = mv(R, theta[1:4])
    IP = mm(mm(R, inertia_matrix(theta)), R.T)
    Sw = skew(w)
    WC = mm(Sw, skew(c))
    B = mm(Sw, IP) + skew(cross(c, v))
    C = np.zeros((6, 6))
    for i in range(3):
        for j in range(3):
            C[i, 3 + j] = -WC[i, j]
            C[3 + i, j] = WC[i, j]
            C[3 + i, 3 + j] = B[i, j]
    return C


@njit
def _inertia_action(alpha: np.ndarray) -> np.ndarray:
    """L(alpha) (3, 6) with ``I @ alpha = L(alpha) @ theta[4:10]``."""
    L = np.zeros((3, 6))
    L[0, 0] = alpha[0]
    L[0, 3] = alpha[1]
    L[0, 5] = alpha[2]
    L[1, 1] = alpha[1]
    L[1, 3] = alpha[0]
    L[1, 4] = alpha[2]
    L[2, 2] = alpha[2]
    L[2, 4] = alpha[1]
    L[2, 5] = alpha[0]
    return L


@njit
def _cross_into(out: np.ndarray, a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> None:
    out[0] = a1 * b2 - a2 * b1
    out[1] = a2 * b0 - a0 * b2
    out[2] = a0 * b1 - a1 * b0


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
    Y = np.zeros((6, 10))
    for i in range(3):
        Y[i, 0] = a[i]
    t1 = np.empty(3)
    t2 = np.empty(3)
    for j in range(3):
        c0, c1, c2 = R[0, j], R[1, j], R[2, j]
        # force rows
        _cross_into(t1, b[3], b[4], b[5], c0, c1, c2)  # b_w x c
        _cross_into(t2, w[0], w[1], w[2], t1[0], t1[1], t1[2])  # w x (b_w x c)
        _cross_into(t1, a[3], a[4], a[5], c0, c1, c2)  # a_w x c
        for i in range(3):
            Y[i, 1 + j] = t1[i] + t2[i]
        # torque rows
        _cross_into(t1, b[0], b[1], b[2], c0, c1, c2)  # b_v x c
        _cross_into(t2, w[0], w[1], w[2], t1[0], t1[1], t1[2])  # w x (b_v x c)
        for i in range(3):
            Y[3 + i, 1 + j] = -t2[i]
        _cross_into(t1, a[0], a[1], a[2], c0, c1, c2)  # a_v x c
        for i in range(3):
            Y[3 + i, 1 + j] -= t1[i]
        _cross_into(t1, v[0], v[1], v[2], c0, c1, c2)  # v x c
        _cross_into(t2, b[3], b[4], b[5], t1[0], t1[1], t1[2])  # b_w x (v x c)
        for i in range(3):
            Y[3 + i, 1 + j] += t2[i]
    # inertia columns, with alpha = R^T a_w and beta = R^T b_w (body coordinates)
    al = np.zeros(3)
    be = np.zeros(3)
    for k in range(3):
        for i in range(3):
            al[k] += R[i, k] * a[3 + i]
            be[k] += R[i, k] * b[3 + i]
    la = _inertia_action(al)
    lb = _inertia_action(be)
    for k in range(6):
        # q1 = R L(alpha)[:, k], q2 = R L(beta)[:, k]
        q10 = R[0, 0] * la[0, k] + R[0, 1] * la[1, k] + R[0, 2] * la[2, k]
        q11 = R[1, 0] * la[0, k] + R[1, 1] * la[1, k] + R[1, 2] * la[2, k]
        q12 = R[2, 0] * la[0, k] + R[2, 1] * la[1, k] + R[2, 2] * la[2, k]
        q20 = R[0, 0] * lb[0, k] + R[0, 1] * lb[1, k] + R[0, 2] * lb[2, k]
        q21 = R[1, 0] * lb[0, k] + R[1, 1] * lb[1, k] + R[1, 2] * lb[2, k]
        q22 = R[2, 0] * lb[0, k] + R[2, 1] * lb[1, k] + R[2, 2] * lb[2, k]
        _cross_into(t1, w[0], w[1], w[2], q20, q21, q22)
        Y[3, 4 + k] = q10 + t1[0]
        Y[4, 4 + k] = q11 + t1[1]
        Y[5, 4 + k] = q12 + t1[2]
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


@njit
def forward_dynamics(
    R: np.ndarray, w: np.ndarray, tau_p: np.ndarray, m: float, r_b: np.ndarray, Ic: np.ndarray, Ic_inv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Accelerations (vdot, wdot) of P for the wrench tau_p at P (Newton-Euler about the CoM).

    Equivalent to ``solve(M, tau_p - C xdot)``, but closed form: the translational dynamics act
    on the centre of mass, the rotational ones about it, and P's acceleration follows by rigid
    kinematics ``vdot_P = a_c - wdot x c - w x (w x c)`` with ``c = R r_b``. ``v`` does not enter.
    """
    c = mv(R, r_b)
    f = tau_p[0:3]
    t_c = tau_p[3:6] - cross(c, f)
    # rotational dynamics in body axes: Ic wbdot = R^T t_c - wb x Ic wb (wb = R^T w)
    wb = mtv(R, w)
    wdot = mv(R, mv(Ic_inv, mtv(R, t_c) - cross(wb, mv(Ic, wb))))
    vdot = f / m - cross(wdot, c) - cross(w, cross(w, c))
    return vdot, wdot


@njit
def total_wrench(R: np.ndarray, grasp: np.ndarray, delivered: np.ndarray) -> np.ndarray:
    """tau_p (6,) = sum_i H(R, r_i) tau_i for delivered grasp wrenches (N, 6) at grasp (N, 3)."""
    tau = np.zeros(6)
    for i in range(grasp.shape[0]):
        ri = mv(R, grasp[i])
        f = delivered[i, 0:3]
        tau[0:3] += f
        tau[3:6] += delivered[i, 3:6] + cross(ri, f)
    return tau


@njit
def state_derivative(
    x: np.ndarray, m: float, r_b: np.ndarray, Ic: np.ndarray, Ic_inv: np.ndarray, grasp: np.ndarray, delivered: np.ndarray
) -> np.ndarray:
    """d/dt of the 13-state ``[p, q, v, w]`` with the grasp wrenches (inertial) held constant.

    Quaternion kinematics for a spatial angular velocity: ``qdot = 0.5 [0, w] * q``.
    """
    R = quat_to_rot(x[3:7])
    tau = total_wrench(R, grasp, delivered)
    vdot, wdot = forward_dynamics(R, x[10:13], tau, m, r_b, Ic, Ic_inv)
    wq = np.zeros(4)
    wq[1:4] = x[10:13]
    dx = np.empty(13)
    dx[0:3] = x[7:10]
    dx[3:7] = 0.5 * quat_mul(wq, x[3:7])
    dx[7:10] = vdot
    dx[10:13] = wdot
    return dx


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
    k1 = state_derivative(x, m, r_b, Ic, Ic_inv, grasp, delivered)
    k2 = state_derivative(x + 0.5 * dt * k1, m, r_b, Ic, Ic_inv, grasp, delivered)
    k3 = state_derivative(x + 0.5 * dt * k2, m, r_b, Ic, Ic_inv, grasp, delivered)
    k4 = state_derivative(x + dt * k3, m, r_b, Ic, Ic_inv, grasp, delivered)
    xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    xn[3:7] /= np.sqrt(np.sum(xn[3:7] * xn[3:7]))
    return xn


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
    h = duration / n_sub
    for _ in range(n_sub):
        x = rk4_step(x, h, m, r_b, Ic, Ic_inv, grasp, delivered)
    return x
