"""Object dynamics (coopmanip_env.dynamics) against first principles.

The references are independent of the code under test: M and C typed in from docs/mathematics.md section 2.1; the
Newton-Euler equations about the centre of mass; the pseudo-inertia as the second moment
``sum_k m_k [r_k; 1][r_k; 1]^T`` of a cloud of point masses; invariants (kinetic energy, linear
momentum, angular momentum about the centre of mass) of a free rigid body; the analytic parabola
of a body pushed through its centre of mass.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.spatial.transform import Rotation

from coopmanip_env.compiled.dynamics import (
    PSEUDO_INERTIA_BASIS,
    STATE_DIM,
    com_form,
    coriolis_matrix,
    forward_dynamics,
    inertia_matrix,
    integrate,
    is_physically_consistent,
    mass_matrix,
    physical_from_theta,
    pseudo_inertia,
    regressor,
    rk4_step,
    state_derivative,
    theta_from_physical,
    theta_from_pseudo_inertia,
    total_wrench,
)

pytestmark = pytest.mark.kernel  # also run as plain Python and with checked views: tests/test_checked_kernels.py


# ----------------------------------------------------------------------------------------
# Independent references
# ----------------------------------------------------------------------------------------
def sk(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def I_spec(theta):
    """The layout of docs/mathematics.md section 1.1: I = [[Ixx, Ixy, Izx], [Ixy, Iyy, Iyz], [Izx, Iyz, Izz]]."""
    _, _, _, _, ixx, iyy, izz, ixy, iyz, izx = theta
    return np.array([[ixx, ixy, izx], [ixy, iyy, iyz], [izx, iyz, izz]])


def M_spec(R, theta):
    c = R @ theta[1:4]
    M = np.zeros((6, 6))
    M[:3, :3] = theta[0] * np.eye(3)
    M[:3, 3:] = -sk(c)
    M[3:, :3] = sk(c)
    M[3:, 3:] = R @ I_spec(theta) @ R.T
    return M


def C_spec(R, v, w, theta):
    c = R @ theta[1:4]
    IP = R @ I_spec(theta) @ R.T
    C = np.zeros((6, 6))
    C[:3, 3:] = -sk(w) @ sk(c)
    C[3:, :3] = sk(w) @ sk(c)
    C[3:, 3:] = sk(w) @ IP + sk(sk(c) @ v)
    return C


def J_spec(theta):
    I = I_spec(theta)
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
    J[:3, 3] = J[3, :3] = theta[1:4]
    J[3, 3] = theta[0]
    return J


def cloud(seed, n=12, spread=0.5, offset=(0.1, -0.2, -0.5)):
    """Point masses (n,) and positions (n, 3) seen from P (P coordinates)."""
    rng = np.random.default_rng(seed)
    m = rng.uniform(0.5, 3.0, n)
    r = np.asarray(offset) + rng.uniform(-spread, spread, (n, 3)) * np.array([1.0, 0.6, 0.3])
    return m, r


def theta_of_cloud(m, r):
    """theta by first principles: mass, first moment, inertia about P."""
    I = sum(mk * (rk @ rk * np.eye(3) - np.outer(rk, rk)) for mk, rk in zip(m, r, strict=True))
    h = (m[:, None] * r).sum(axis=0)
    return np.array([m.sum(), *h, I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[1, 2], I[0, 2]])


def newton_euler_wrench(R, v, w, vdot, wdot, theta):
    """Wrench at P (force, torque about P; inertial) that produces the accelerations (vdot, wdot)
    of P, from Newton's law at the centre of mass and Euler's about it."""
    m = theta[0]
    cb = theta[1:4] / m
    c = R @ cb  # CoM seen from P, inertial
    Ic_body = I_spec(theta) - m * (cb @ cb * np.eye(3) - np.outer(cb, cb))
    Ic = R @ Ic_body @ R.T
    a_c = vdot + np.cross(wdot, c) + np.cross(w, np.cross(w, c))
    f = m * a_c
    t_c = Ic @ wdot + np.cross(w, Ic @ w)
    return np.concatenate([f, t_c + np.cross(c, f)])


def random_rotation(rng):
    return Rotation.random(random_state=rng.integers(2**31)).as_matrix()


THETA = theta_of_cloud(*cloud(0))  # a generic consistent body: all ten entries non-zero


def state_of(p, R, v, w):
    x = np.empty(STATE_DIM)
    x[0:3] = p
    q = Rotation.from_matrix(R).as_quat(scalar_first=True)
    x[3:7] = q
    x[7:10] = v
    x[10:13] = w
    return x


def rot_of(x):
    return Rotation.from_quat(x[3:7], scalar_first=True).as_matrix()


# ----------------------------------------------------------------------------------------
# M, C, regressor
# ----------------------------------------------------------------------------------------
def test_theta_is_generic():
    assert np.all(np.abs(THETA) > 1e-3), THETA


def test_inertia_matrix_layout():
    np.testing.assert_array_equal(inertia_matrix(THETA), I_spec(THETA))


def test_mass_and_coriolis_match_spec():
    rng = np.random.default_rng(1)
    for _ in range(20):
        R = random_rotation(rng)
        v, w = rng.normal(size=(2, 3))
        np.testing.assert_allclose(mass_matrix(R, THETA), M_spec(R, THETA), atol=1e-12)
        np.testing.assert_allclose(coriolis_matrix(R, v, w, THETA), C_spec(R, v, w, THETA), atol=1e-12)


def test_M_xddot_plus_C_xdot_is_the_newton_euler_wrench():
    """The whole model, not only the bias: M a + C xdot equals Newton-Euler for any a."""
    rng = np.random.default_rng(2)
    for _ in range(30):
        R = random_rotation(rng)
        v, w, vdot, wdot = rng.normal(size=(4, 3))
        lhs = mass_matrix(R, THETA) @ np.r_[vdot, wdot] + coriolis_matrix(R, v, w, THETA) @ np.r_[v, w]
        np.testing.assert_allclose(lhs, newton_euler_wrench(R, v, w, vdot, wdot, THETA), rtol=1e-12, atol=1e-11)


def test_C_xdot_is_the_newton_euler_bias():
    """C xdot = [w x (w x c); w x I_P w] with c = R h (docs/mathematics.md 2.1, docs/errata.md erratum 1), independent of v."""
    rng = np.random.default_rng(3)
    for _ in range(30):
        R = random_rotation(rng)
        v, w = rng.normal(size=(2, 3))
        c = R @ THETA[1:4]
        IP = R @ I_spec(THETA) @ R.T
        bias = np.concatenate([np.cross(w, np.cross(w, c)), np.cross(w, IP @ w)])
        got = coriolis_matrix(R, v, w, THETA) @ np.r_[v, w]
        np.testing.assert_allclose(got, bias, rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(got, newton_euler_wrench(R, v, w, np.zeros(3), np.zeros(3), THETA), rtol=1e-12, atol=1e-11)
        # the paper's printed sign of the last term of C_22 is off by 2 m w x (c x v): detectable
        wrong = C_spec(R, v, w, THETA)
        wrong[3:, 3:] -= 2 * sk(sk(c) @ v)
        assert np.linalg.norm(wrong @ np.r_[v, w] - bias) > 1e-3


def test_regressor_reproduces_M_a_plus_C_b():
    rng = np.random.default_rng(4)
    for _ in range(30):
        R = random_rotation(rng)
        v, w = rng.normal(size=(2, 3))
        a, b = rng.normal(size=(2, 6))
        Y = regressor(R, v, w, a, b)
        assert Y.shape == (6, 10)
        for theta in (THETA, theta_of_cloud(*cloud(int(rng.integers(1000))))):
            ref = M_spec(R, theta) @ a + C_spec(R, v, w, theta) @ b
            np.testing.assert_allclose(Y @ theta, ref, rtol=1e-12, atol=1e-11)


def test_regressor_columns_by_unit_perturbation():
    """Column k of Y is M(e_k) a + C(e_k) b: the model is linear in theta (hand-built regressor)."""
    rng = np.random.default_rng(5)
    for _ in range(10):
        R = random_rotation(rng)
        v, w = rng.normal(size=(2, 3))
        a, b = rng.normal(size=(2, 6))
        Y = regressor(R, v, w, a, b)
        for k in range(10):
            e = np.zeros(10)
            e[k] = 1.0
            col = M_spec(R, e) @ a + C_spec(R, v, w, e) @ b
            np.testing.assert_allclose(Y[:, k], col, atol=1e-12, err_msg=f"column {k}")
        # and the perturbation of the full model by a unit vector moves it by that column
        k = int(rng.integers(10))
        e = np.zeros(10)
        e[k] = 1.0
        d = (M_spec(R, THETA + e) - M_spec(R, THETA)) @ a + (C_spec(R, v, w, THETA + e) - C_spec(R, v, w, THETA)) @ b
        np.testing.assert_allclose(d, Y[:, k], atol=1e-11)


def test_regressor_paper_forms():
    """Y_theta(x, xdot, xddot) = Y(x, xdot, xddot, xdot) is the Newton-Euler wrench."""
    rng = np.random.default_rng(6)
    R = random_rotation(rng)
    v, w, vdot, wdot = rng.normal(size=(4, 3))
    Y = regressor(R, v, w, np.r_[vdot, wdot], np.r_[v, w])
    np.testing.assert_allclose(Y @ THETA, newton_euler_wrench(R, v, w, vdot, wdot, THETA), rtol=1e-12, atol=1e-11)


def test_Mdot_minus_2C_is_skew():
    """Mdot by central differences of M along R(t) = expm([w]x t) R (docs/mathematics.md section 1: d/dt R = [w]x R)."""
    rng = np.random.default_rng(7)
    h = 1e-5
    for _ in range(20):
        R = random_rotation(rng)
        v, w = rng.normal(size=(2, 3))
        Rp = sla.expm(sk(w) * h) @ R
        Rm = sla.expm(-sk(w) * h) @ R
        Mdot = (mass_matrix(Rp, THETA) - mass_matrix(Rm, THETA)) / (2 * h)
        Nm = Mdot - 2 * coriolis_matrix(R, v, w, THETA)
        scale = np.abs(Nm).max()
        np.testing.assert_allclose(Nm + Nm.T, 0.0, atol=1e-8 * scale)
        assert scale > 0.1  # not trivially zero


def test_M_symmetric_positive_definite_for_consistent_theta():
    rng = np.random.default_rng(8)
    for seed in range(30):
        theta = theta_of_cloud(*cloud(seed, n=int(rng.integers(4, 20)), spread=rng.uniform(0.05, 1.0)))
        assert is_physically_consistent(theta)
        R = random_rotation(rng)
        M = mass_matrix(R, theta)
        np.testing.assert_allclose(M, M.T, atol=1e-13)
        assert np.linalg.eigvalsh(M).min() > 0
    # a body whose inertia about the CoM has a negative eigenvalue gives an indefinite M
    bad = theta_from_physical(2.0, np.array([0.1, 0.0, -0.3]), np.diag([1.0, 1.0, -0.2]))
    assert np.linalg.eigvalsh(mass_matrix(np.eye(3), bad)).min() < 0
    assert not is_physically_consistent(bad)


# ----------------------------------------------------------------------------------------
# pseudo-inertia and parameter conversions
# ----------------------------------------------------------------------------------------
def test_pseudo_inertia_is_the_second_moment_of_the_mass():
    for seed in range(10):
        m, r = cloud(seed)
        theta = theta_of_cloud(m, r)
        J2 = sum(mk * np.outer(np.r_[rk, 1.0], np.r_[rk, 1.0]) for mk, rk in zip(m, r, strict=True))
        J = pseudo_inertia(theta)
        np.testing.assert_allclose(J, J2, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(J, J_spec(theta), atol=1e-12)
        assert np.linalg.eigvalsh(J).min() > 0
        np.testing.assert_allclose(theta_from_pseudo_inertia(J), theta, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.tensordot(theta, PSEUDO_INERTIA_BASIS, axes=1), J, atol=1e-12)


def test_pseudo_inertia_basis_is_the_derivative():
    for a in range(10):
        e = np.zeros(10)
        e[a] = 1.0
        np.testing.assert_array_equal(PSEUDO_INERTIA_BASIS[a], J_spec(e))


def test_physical_consistency_rejects_impossible_bodies():
    r = np.array([0.05, -0.02, -0.4])
    assert is_physically_consistent(theta_from_physical(5.0, r, np.diag([1.0, 2.0, 2.5])))
    # triangle inequality violated: Izz > Ixx + Iyy although every eigenvalue is positive
    t_tri = theta_from_physical(5.0, r, np.diag([1.0, 1.0, 2.5]))
    assert not is_physically_consistent(t_tri)
    assert np.linalg.eigvalsh(pseudo_inertia(t_tri)).min() < 0
    assert np.linalg.eigvalsh(inertia_matrix(t_tri)).min() > 0  # the plain inertia test would pass
    # a flat plate is on the boundary (semi-definite): not strictly consistent
    t_flat = theta_from_physical(5.0, r, np.diag([1.0, 1.0, 2.0]))
    assert abs(np.linalg.eigvalsh(pseudo_inertia(t_flat)).min()) < 1e-12
    assert not is_physically_consistent(t_flat, tol=1e-9)
    # negative mass, NaN, wrong shape
    t_neg = THETA.copy()
    t_neg[0] = -1.0
    assert not is_physically_consistent(t_neg)
    assert not is_physically_consistent(np.full(10, np.nan))
    assert not is_physically_consistent(THETA[:9])


def test_theta_from_physical_first_principles_and_round_trip():
    for seed in range(10):
        m, r = cloud(seed)
        mass = m.sum()
        com = (m[:, None] * r).sum(axis=0) / mass
        Ic = sum(mk * ((rk - com) @ (rk - com) * np.eye(3) - np.outer(rk - com, rk - com)) for mk, rk in zip(m, r, strict=True))
        theta = theta_from_physical(mass, com, Ic)
        np.testing.assert_allclose(theta, theta_of_cloud(m, r), rtol=1e-12, atol=1e-12)
        mass2, com2, Ic2 = physical_from_theta(theta)
        assert mass2 == pytest.approx(mass, rel=1e-15)
        np.testing.assert_allclose(com2, com, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(Ic2, Ic, rtol=1e-12, atol=1e-12)
        m3, r3, Ic3, Ic3inv = com_form(theta)
        assert m3 == pytest.approx(mass, rel=1e-15)
        np.testing.assert_allclose(r3, com, atol=1e-14)
        np.testing.assert_allclose(Ic3, Ic, atol=1e-12)
        np.testing.assert_allclose(Ic3inv @ Ic, np.eye(3), atol=1e-10)


# ----------------------------------------------------------------------------------------
# forward dynamics and the integrator
# ----------------------------------------------------------------------------------------
def test_forward_dynamics_solves_the_model():
    rng = np.random.default_rng(9)
    body = com_form(THETA)
    for _ in range(30):
        R = random_rotation(rng)
        v, w = rng.normal(size=(2, 3))
        tau = rng.normal(size=6) * 3
        vdot, wdot = forward_dynamics(R, w, tau, *body)
        ref = np.linalg.solve(M_spec(R, THETA), tau - C_spec(R, v, w, THETA) @ np.r_[v, w])
        np.testing.assert_allclose(np.r_[vdot, wdot], ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(newton_euler_wrench(R, v, w, vdot, wdot, THETA), tau, rtol=1e-10, atol=1e-11)


def test_total_wrench_is_the_sum_of_grasp_maps():
    rng = np.random.default_rng(10)
    R = random_rotation(rng)
    grasp = rng.normal(size=(5, 3))
    delivered = rng.normal(size=(5, 6))
    ref = np.zeros(6)
    for r, d in zip(grasp, delivered, strict=True):
        H = np.eye(6)
        H[3:, :3] = sk(R @ r)
        ref += H @ d
    np.testing.assert_allclose(total_wrench(R, grasp, delivered), ref, atol=1e-13)


def test_state_derivative_kinematics():
    """pdot = v and the quaternion rate corresponds to d/dt R = [w]x R (spatial w)."""
    rng = np.random.default_rng(11)
    body = com_form(THETA)
    R = random_rotation(rng)
    p, v, w = rng.normal(size=(3, 3))
    x = state_of(p, R, v, w)
    grasp = rng.normal(size=(3, 3))
    delivered = rng.normal(size=(3, 6))
    dx = state_derivative(x, *body, grasp, delivered)
    np.testing.assert_array_equal(dx[0:3], v)
    h = 1e-6
    Rdot = (quat_rot(x[3:7] + h * dx[3:7]) - quat_rot(x[3:7] - h * dx[3:7])) / (2 * h)
    np.testing.assert_allclose(Rdot, sk(w) @ R, atol=1e-8)
    vdot, wdot = forward_dynamics(R, w, total_wrench(R, grasp, delivered), *body)
    np.testing.assert_allclose(dx[7:10], vdot, atol=1e-13)
    np.testing.assert_allclose(dx[10:13], wdot, atol=1e-13)


def quat_rot(q):
    q = q / np.linalg.norm(q)
    return Rotation.from_quat(q, scalar_first=True).as_matrix()


# an asymmetric body with a CoM offset, spun about a non-principal axis
TUMBLE_THETA = theta_from_physical(
    7.0,
    np.array([0.12, -0.08, -0.35]),
    np.array([[1.3, 0.15, -0.1], [0.15, 2.1, 0.2], [-0.1, 0.2, 2.9]]),
)


def _invariants(x, theta):
    """Kinetic energy, linear momentum and angular momentum about the CoM (inertial frame)."""
    m, cb, Ic_body = physical_from_theta(theta)
    R = rot_of(x)
    v, w = x[7:10], x[10:13]
    c = R @ cb
    v_c = v + np.cross(w, c)
    Ic = R @ Ic_body @ R.T
    return 0.5 * m * v_c @ v_c + 0.5 * w @ Ic @ w, m * v_c, Ic @ w


def _tumble_start():
    R0 = Rotation.from_rotvec([0.3, -0.7, 0.2]).as_matrix()
    w0 = np.array([0.4, -0.25, 0.3])  # not along a principal axis of the body
    return state_of(np.array([0.5, -1.0, 2.0]), R0, np.array([0.05, 0.02, -0.03]), w0)


def test_tumble_axis_is_not_principal():
    _, _, Ic_body = physical_from_theta(TUMBLE_THETA)
    x = _tumble_start()
    wb = rot_of(x).T @ x[10:13]
    assert np.linalg.norm(np.cross(wb, Ic_body @ wb)) > 0.05 * np.linalg.norm(wb) ** 2  # real tumbling


def test_free_tumble_conserves_energy_and_momenta():
    """Zero input for 2000 s at dt = 0.01 (2e5 RK4 steps): tolerances 1e-9 relative.

    Measured when written: energy 4e-12, linear momentum 5e-11, angular momentum 2e-12.

    The test measures the drift at ten checkpoints; the attitude must also really tumble (the
    angular velocity in the inertial frame changes direction), otherwise the check is empty.
    """
    body = com_form(TUMBLE_THETA)
    grasp = np.zeros((1, 3))
    zero = np.zeros((1, 6))
    x = _tumble_start()
    E0, P0, L0 = _invariants(x, TUMBLE_THETA)
    w_first = x[10:13].copy()
    max_dev = np.zeros(3)
    for _ in range(10):
        x = integrate(x, 200.0, 20000, *body, grasp, zero)
        E, P, L = _invariants(x, TUMBLE_THETA)
        max_dev = np.maximum(max_dev, [abs(E - E0) / E0, np.linalg.norm(P - P0) / np.linalg.norm(P0),
                                       np.linalg.norm(L - L0) / np.linalg.norm(L0)])
    assert max_dev[0] < 1e-9, f"kinetic energy drift {max_dev[0]:.2e}"
    assert max_dev[1] < 1e-9, f"linear momentum drift {max_dev[1]:.2e}"
    assert max_dev[2] < 1e-9, f"angular momentum drift {max_dev[2]:.2e}"
    assert np.linalg.norm(x[10:13] - w_first) > 0.05  # the inertial angular velocity moved: tumbling
    # and the CoM moves on a straight line at constant speed: p_c(T) = p_c(0) + v_c T
    m, cb, _ = physical_from_theta(TUMBLE_THETA)
    x0 = _tumble_start()
    pc0 = x0[0:3] + rot_of(x0) @ cb
    pcT = x[0:3] + rot_of(x) @ cb
    np.testing.assert_allclose(pcT, pc0 + P0 / m * 2000.0, rtol=0, atol=1e-7)


def test_attitude_stays_on_SO3_over_a_million_steps():
    body = com_form(TUMBLE_THETA)
    grasp = np.array([[0.3, -0.2, -0.5]])
    delivered = np.array([[0.0, 0.0, 0.0, 1e-3, -2e-3, 5e-4]])  # a small constant torque: keeps it spinning
    x = integrate(_tumble_start(), 1e4, 1_000_000, *body, grasp, delivered)
    R = rot_of(x)
    from coopmanip_env.compiled.rotations import quat_to_rot

    Rc = quat_to_rot(x[3:7])
    assert np.abs(Rc @ Rc.T - np.eye(3)).max() < 1e-12
    assert abs(np.linalg.det(Rc) - 1.0) < 1e-12
    assert abs(np.linalg.norm(x[3:7]) - 1.0) < 1e-12
    np.testing.assert_allclose(Rc, R, atol=1e-12)
    assert np.all(np.isfinite(x))


def test_rk4_is_fourth_order():
    """Error against a fine reference for dt and dt/2: ratio ~ 2^4 = 16."""
    body = com_form(TUMBLE_THETA)
    rng = np.random.default_rng(13)
    grasp = rng.normal(size=(3, 3)) * 0.5
    delivered = rng.normal(size=(3, 6))
    x0 = _tumble_start()
    x0[10:13] *= 3.0  # fast enough that the truncation error dominates rounding
    T = 4.0
    ref = integrate(x0, T, 8192, *body, grasp, delivered)

    def err(n):
        return np.linalg.norm(integrate(x0, T, n, *body, grasp, delivered) - ref)

    e1, e2, e3 = err(64), err(128), err(256)
    assert e1 > 1e-9  # well above the reference's own error
    assert 13.0 < e1 / e2 < 19.0, (e1, e2)
    assert 13.0 < e2 / e3 < 19.0, (e2, e3)
    # a single step agrees with integrate(n_sub=1)
    np.testing.assert_array_equal(rk4_step(x0, 0.01, *body, grasp, delivered), integrate(x0, 0.01, 1, *body, grasp, delivered))


@pytest.mark.parametrize("at_com", [True, False])
def test_force_through_the_centre_of_mass_gives_a_parabola(at_com):
    """From rest, a constant force whose torque about the CoM is zero: p(t) = p0 + F t^2 / (2m),
    no rotation. Grasp at the CoM with zero torque, or off the CoM with the compensating torque
    t = (R (r_b - r_i)) x F."""
    body = com_form(TUMBLE_THETA)
    m, r_b, _, _ = body
    R0 = Rotation.from_rotvec([0.2, 0.5, -0.4]).as_matrix()
    p0 = np.array([1.0, -2.0, 0.5])
    F = np.array([0.7, -1.1, 0.4])
    if at_com:
        grasp = r_b[None, :].copy()
        torque = np.zeros(3)
    else:
        grasp = np.array([[0.5, 0.0, -0.5]])
        torque = np.cross(R0 @ (r_b - grasp[0]), F)
    delivered = np.r_[F, torque][None, :]
    x0 = state_of(p0, R0, np.zeros(3), np.zeros(3))
    x = x0
    for k in range(1, 11):
        x = integrate(x, 1.0, 100, *body, grasp, delivered)
        t = float(k)
        np.testing.assert_allclose(x[0:3], p0 + 0.5 * F / m * t * t, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x[7:10], F / m * t, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(x[10:13], 0.0, atol=1e-13)
        np.testing.assert_allclose(x[3:7], x0[3:7], atol=1e-14)
