"""Tests of controllers.adaptation against first principles (docs/mathematics.md, sections 5.5-5.6 and 6.6).

The references here are built independently of the code under test: J(theta) straight from the
formula of docs/mathematics.md section 2.3, E_a = dJ/dtheta_a from that formula, the metric as a finite-difference Hessian of
-log det J and by the trace formula, B(c) by solving tr(B E_a) = c_a as a linear system, the
geodesic with scipy's sqrtm/expm, the projection with an explicit 10x10 gain Gamma = gamma g^-1.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.linalg as sla

from controllers.adaptation import (
    MAX_LOG_STEP,
    B_matrix,
    ParameterBox,
    box_step_diag,
    bregman_divergence,
    metric,
    natural_velocity,
    project_box_diag,
    project_theta,
    spd_geodesic_step,
    theta_step,
)
from coopmanip_env.compiled.dynamics import is_physically_consistent, pseudo_inertia, theta_from_physical


# ----------------------------------------------------------------------------------------
# Independent references
# ----------------------------------------------------------------------------------------
def J_reference(theta: np.ndarray) -> np.ndarray:
    """J = [[0.5 tr(I) I3 - I, h], [h^T, m]] (docs/mathematics.md section 2.3), I laid out as in section 1.1."""
    m, hx, hy, hz, ixx, iyy, izz, ixy, iyz, izx = theta
    I = np.array([[ixx, ixy, izx], [ixy, iyy, iyz], [izx, iyz, izz]])
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
    J[:3, 3] = J[3, :3] = (hx, hy, hz)
    J[3, 3] = m
    return J


E_REFERENCE = np.array([J_reference(np.eye(10)[a]) for a in range(10)])  # J is linear: E_a = J(e_a)


def psi(theta: np.ndarray) -> float:
    sign, logdet = np.linalg.slogdet(J_reference(theta))
    assert sign > 0
    return -logdet


def fd_gradient(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    g = np.empty_like(x)
    for a in range(x.size):
        e = np.zeros_like(x)
        e[a] = h
        g[a] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def fd_hessian_psi(theta: np.ndarray, h: float = 5e-4) -> np.ndarray:
    n = theta.size
    H = np.empty((n, n))
    I = np.eye(n) * h
    for a in range(n):
        for b in range(n):
            H[a, b] = (
                psi(theta + I[a] + I[b]) - psi(theta + I[a] - I[b])
                - psi(theta - I[a] + I[b]) + psi(theta - I[a] - I[b])
            ) / (4 * h * h)
    return 0.5 * (H + H.T)


def metric_trace(theta: np.ndarray) -> np.ndarray:
    Ji = np.linalg.inv(J_reference(theta))
    A = np.einsum("ij,ajk->aik", Ji, E_REFERENCE)
    return np.einsum("aij,bji->ab", A, A)


def B_by_solve(c: np.ndarray) -> np.ndarray:
    """The symmetric B with tr(B E_a) = c_a, by solving for its 10 upper-triangular entries."""
    iu = np.triu_indices(4)
    A = np.empty((10, 10))
    for col, (i, j) in enumerate(zip(*iu, strict=True)):
        Bu = np.zeros((4, 4))
        Bu[i, j] = Bu[j, i] = 1.0
        A[:, col] = [np.trace(Bu @ E) for E in E_REFERENCE]
    x = np.linalg.solve(A, c)
    B = np.zeros((4, 4))
    B[iu] = x
    return B + np.triu(B, 1).T


def theta_of_J(J: np.ndarray) -> np.ndarray:
    """Invert J_reference by least squares on the basis (independent of theta_from_pseudo_inertia)."""
    A = E_REFERENCE.reshape(10, 16).T
    return np.linalg.lstsq(A, J.reshape(16), rcond=None)[0]


def random_theta(rng: np.random.Generator, cond: float = 20.0) -> np.ndarray:
    """theta whose J is SPD with eigenvalues in [1, cond] (well conditioned for finite differences)."""
    Q, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    w = np.exp(rng.uniform(0.0, np.log(cond), size=4))
    return theta_of_J(Q @ np.diag(w) @ Q.T)


def geodesic_ref(theta, theta_dot, dt):
    J = J_reference(theta)
    Jh = np.real(sla.sqrtm(J))
    Jih = np.linalg.inv(Jh)
    return theta_of_J(Jh @ sla.expm(dt * Jih @ J_reference(theta_dot) @ Jih) @ Jh)


def cube_theta() -> np.ndarray:
    """1 kg, 1 m cube, P at the centre of the top face (CoM 0.5 m below P)."""
    return theta_from_physical(1.0, np.array([0.0, 0.0, -0.5]), np.eye(3) / 6.0)


def cube_box() -> ParameterBox:
    t0 = cube_theta()
    half = 0.5 * np.abs(t0) + 0.05
    return ParameterBox(t0 - half, t0 + half, 0.2 * half)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240521)


# ----------------------------------------------------------------------------------------
# B(c), metric, natural velocity
# ----------------------------------------------------------------------------------------
@pytest.mark.kernel
def test_B_matrix_trace_identity(rng):
    for _ in range(20):
        c, d = rng.normal(size=10), rng.normal(size=10)
        B = B_matrix(c)
        assert np.array_equal(B, B.T)
        assert np.trace(B @ J_reference(d)) == pytest.approx(c @ d, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose([np.trace(B @ E) for E in E_REFERENCE], c, atol=1e-14)
        np.testing.assert_allclose(B, B_by_solve(c), atol=1e-12)


@pytest.mark.kernel
def test_metric_trace_formula_is_hessian_of_minus_logdet(rng):
    for _ in range(3):
        theta = random_theta(rng)
        H = fd_hessian_psi(theta)
        g = metric(theta)
        np.testing.assert_allclose(g, g.T, atol=1e-14)
        assert np.linalg.norm(g - H) <= 1e-5 * np.linalg.norm(H)
        np.testing.assert_allclose(g, metric_trace(theta), rtol=1e-11, atol=1e-13)


@pytest.mark.kernel
def test_natural_velocity_equals_metric_solve(rng):
    for _ in range(5):
        theta = random_theta(rng)
        c = rng.normal(size=10)
        gamma = rng.uniform(0.1, 10.0)
        v = natural_velocity(theta, c, gamma)
        np.testing.assert_allclose(v, np.linalg.solve(metric_trace(theta), gamma * c), rtol=1e-9, atol=1e-11)
        H = fd_hessian_psi(theta)  # independent metric: finite-difference Hessian of -log det J
        ref_fd = np.linalg.solve(H, gamma * c)
        assert np.linalg.norm(v - ref_fd) <= 1e-3 * np.linalg.norm(ref_fd)
        assert np.linalg.norm(H @ v - gamma * c) <= 1e-5 * np.linalg.norm(H, 2) * np.linalg.norm(v)
    # also at a physical parameter vector
    theta = cube_theta()
    c = rng.normal(size=10)
    np.testing.assert_allclose(
        natural_velocity(theta, c, 3.0), np.linalg.solve(metric_trace(theta), 3.0 * c), rtol=1e-9, atol=1e-12
    )


@pytest.mark.kernel
def test_natural_flow_is_linear_flow_of_inverse_J(rng):
    """docs/mathematics.md section 5.5: along theta_dot = gamma g^-1 b, d/dt J^-1 = -gamma B(b)."""
    for _ in range(5):
        theta = random_theta(rng)
        b = rng.normal(size=10)
        gamma = 2.5
        b /= np.linalg.norm(natural_velocity(theta, b, gamma))  # |theta_dot| = 1
        v = natural_velocity(theta, b, gamma)
        h = 1e-6
        dJi = (np.linalg.inv(J_reference(theta + h * v)) - np.linalg.inv(J_reference(theta - h * v))) / (2 * h)
        np.testing.assert_allclose(dJi, -gamma * B_by_solve(b), rtol=1e-6, atol=1e-7)


# ----------------------------------------------------------------------------------------
# SPD geodesic step
# ----------------------------------------------------------------------------------------
@pytest.mark.kernel
def test_geodesic_matches_scipy_expm(rng):
    for _ in range(5):
        theta = random_theta(rng)
        v = natural_velocity(theta, rng.normal(size=10), 1.0)
        v *= 2.0 / np.linalg.norm(v)  # J >= I here, so dt * |eig(J^-1/2 S J^-1/2)| < MAX_LOG_STEP
        for dt in (1e-3, 0.1, 0.5, 2.0):
            np.testing.assert_allclose(spd_geodesic_step(theta, v, dt), geodesic_ref(theta, v, dt),
                                       rtol=1e-9, atol=1e-10)


@pytest.mark.kernel
def test_geodesic_first_order_is_euler(rng):
    theta = random_theta(rng)
    v = natural_velocity(theta, rng.normal(size=10), 1.0)
    v /= np.linalg.norm(v)
    errs = [np.linalg.norm(spd_geodesic_step(theta, v, dt) - (theta + dt * v)) for dt in (1e-2, 5e-3, 2.5e-3)]
    assert errs[0] < 1e-2 * 1e-2
    for e1, e2 in itertools.pairwise(errs):
        assert 3.8 < e1 / e2 < 4.2


@pytest.mark.kernel
def test_geodesic_derivative_is_natural_flow(rng):
    """d/ds J(theta(s))^-1 at s = 0 equals -gamma B(b) for the natural velocity (docs/mathematics.md section 5.5)."""
    theta = random_theta(rng)
    b = rng.normal(size=10)
    b /= np.linalg.norm(natural_velocity(theta, b, 4.0))  # |theta_dot| = 1: FD error scale-free
    v = natural_velocity(theta, b, 4.0)
    h = 1e-5
    dJi = (np.linalg.inv(J_reference(spd_geodesic_step(theta, v, h)))
           - np.linalg.inv(J_reference(spd_geodesic_step(theta, v, -h)))) / (2 * h)
    np.testing.assert_allclose(dJi, -4.0 * B_by_solve(b), rtol=1e-6, atol=1e-7)


@pytest.mark.kernel
def test_geodesic_stays_spd_for_huge_steps(rng):
    for _ in range(50):
        theta = random_theta(rng) if rng.random() < 0.5 else cube_theta()
        v = rng.normal(size=10) * 10.0 ** rng.uniform(0, 8)
        for dt in (1.0, 1e3, 1e6):
            nxt = spd_geodesic_step(theta, v, dt)
            assert np.all(np.isfinite(nxt))
            assert np.linalg.eigvalsh(J_reference(nxt)).min() > 0.0
            assert is_physically_consistent(nxt)


@pytest.mark.kernel
def test_geodesic_cap_is_the_same_geodesic_shortened(rng):
    theta = random_theta(rng)
    v = 1e3 * rng.normal(size=10)
    Jih = np.linalg.inv(np.real(sla.sqrtm(J_reference(theta))))
    s = MAX_LOG_STEP / np.abs(np.linalg.eigvalsh(Jih @ J_reference(v) @ Jih)).max()
    assert s < 1e6
    np.testing.assert_allclose(spd_geodesic_step(theta, v, 1e6), geodesic_ref(theta, v, s), rtol=1e-6, atol=1e-9)


@pytest.mark.kernel
def test_geodesic_rejects_inconsistent_theta():
    theta = cube_theta()
    theta[0] = -1.0
    with pytest.raises(ValueError, match="not positive definite"):
        spd_geodesic_step(theta, np.zeros(10), 0.1)


# ----------------------------------------------------------------------------------------
# Bregman divergence
# ----------------------------------------------------------------------------------------
@pytest.mark.kernel
def test_bregman_matches_definition_and_is_nonnegative(rng):
    printed_negative = False
    for _ in range(50):
        th_hat, th = random_theta(rng, 50.0), random_theta(rng, 50.0)
        Jh, J = J_reference(th_hat), J_reference(th)
        ref = np.linalg.slogdet(Jh)[1] - np.linalg.slogdet(J)[1] + np.trace(np.linalg.solve(Jh, J)) - 4
        D = bregman_divergence(th_hat, th)
        assert D == pytest.approx(ref, rel=1e-9, abs=1e-12)
        assert D > 0.0
        # it is the Bregman divergence of psi = -log det J with base point theta_hat
        breg = psi(th) - psi(th_hat) - fd_gradient(psi, th_hat) @ (th - th_hat)
        assert D == pytest.approx(breg, rel=1e-6, abs=1e-8)
        # the paper's printed version (log ratio inverted) is not a divergence
        printed = np.linalg.slogdet(J)[1] - np.linalg.slogdet(Jh)[1] + np.trace(np.linalg.solve(Jh, J)) - 4
        printed_negative |= printed < 0
    assert printed_negative
    theta = cube_theta()
    assert 0.0 <= bregman_divergence(theta, theta) < 1e-20
    assert bregman_divergence(theta, 1.001 * theta) > 0.0


@pytest.mark.kernel
def test_bregman_infinite_outside_consistent_set():
    theta, bad = cube_theta(), cube_theta()
    bad[0] = -0.1
    assert bregman_divergence(bad, theta) == np.inf
    assert bregman_divergence(theta, bad) == np.inf


@pytest.mark.kernel
def test_bregman_derivative_along_natural_law(rng):
    """d/dt D(theta_hat || theta) = theta_hat_dot^T g(theta_hat)(theta_hat - theta) = gamma b.(theta_hat - theta)."""
    for _ in range(5):
        th_hat, th = random_theta(rng), random_theta(rng)
        b, gamma = rng.normal(size=10), 1.7
        v = natural_velocity(th_hat, b, gamma)
        h = 1e-6
        dD = (bregman_divergence(th_hat + h * v, th) - bregman_divergence(th_hat - h * v, th)) / (2 * h)
        assert dD == pytest.approx(v @ metric_trace(th_hat) @ (th_hat - th), rel=1e-6, abs=1e-8)
        assert dD == pytest.approx(gamma * b @ (th_hat - th), rel=1e-6, abs=1e-8)


# ----------------------------------------------------------------------------------------
# Smooth projection, diagonal gain
# ----------------------------------------------------------------------------------------
LO6, HI6, EPS6 = np.full(6, 0.2), np.ones(6), np.full(6, 0.05)


@pytest.mark.kernel
def test_project_box_diag_identity_inside_and_inward(rng):
    for _ in range(20):
        tau = rng.normal(size=6)
        q = rng.uniform(LO6, HI6)
        np.testing.assert_array_equal(project_box_diag(q, tau, LO6, HI6, EPS6), tau)
        # in the layer but moving inward
        q_out = np.where(rng.random(6) < 0.5, HI6 + rng.uniform(0, 2) * EPS6, LO6 - rng.uniform(0, 2) * EPS6)
        inward = np.where(q_out > HI6, -np.abs(tau), np.abs(tau))
        np.testing.assert_array_equal(project_box_diag(q_out, inward, LO6, HI6, EPS6), inward)


@pytest.mark.kernel
def test_project_box_diag_layer_and_outer_edge():
    q = np.array([1.025, 1.05, 1.2, 0.175, 0.15, 0.5])
    tau = np.array([2.0, 2.0, 2.0, -2.0, -2.0, 3.0])
    out = project_box_diag(q, tau, LO6, HI6, EPS6)
    np.testing.assert_allclose(out, [1.0, 0.0, 0.0, -1.0, 0.0, 3.0], atol=1e-12)
    # continuous across the box boundary: nothing removed just outside it
    tau1 = np.ones(6)
    np.testing.assert_allclose(project_box_diag(HI6 + 1e-12, tau1, LO6, HI6, EPS6), tau1, rtol=1e-9)


@pytest.mark.kernel
def test_project_box_diag_lyapunov_property(rng):
    """For q_true in the box and any diagonal Gamma: q~^T Gamma^-1 Proj(tau) <= q~^T Gamma^-1 tau."""
    for _ in range(500):
        q_true = rng.uniform(LO6, HI6)
        q = rng.uniform(LO6 - 2 * EPS6, HI6 + 2 * EPS6)
        tau = rng.normal(size=6) * 10
        Gi = 1.0 / rng.uniform(0.01, 100.0, size=6)
        qt = q - q_true
        assert qt @ (Gi * project_box_diag(q, tau, LO6, HI6, EPS6)) <= qt @ (Gi * tau) + 1e-12


@pytest.mark.kernel
def test_box_step_diag_clips_to_enlarged_box():
    q = np.array([0.5, 1.0, 0.2, 0.5, 0.5, 0.5])
    qdot = np.array([0.0, 1.0, -1.0, 1e9, -1e9, 0.1])
    out = box_step_diag(q, qdot, 0.1, LO6, HI6, EPS6)
    np.testing.assert_allclose(out, [0.5, 1.05, 0.15, 1.05, 0.15, 0.51])


# ----------------------------------------------------------------------------------------
# Smooth projection, inertial parameters (Gamma = gamma g^-1)
# ----------------------------------------------------------------------------------------
def project_theta_ref(theta, v, lo, hi, eps, gamma=1.0):
    """The formula of docs/mathematics.md section 5.6 with an explicit 10x10 Gamma = gamma g^-1, constraints k = 0..9 in order."""
    Gamma = gamma * np.linalg.inv(metric_trace(theta))
    v = v.copy()
    for k in range(10):
        if theta[k] > hi[k]:
            P, grad = theta[k] - hi[k], np.eye(10)[k]
        elif theta[k] < lo[k]:
            P, grad = lo[k] - theta[k], -np.eye(10)[k]
        else:
            continue
        if grad @ v <= 0:
            continue
        v = v - min(1.0, P / eps[k]) * Gamma @ grad * (grad @ v) / (grad @ Gamma @ grad)
    return v


def layered_case(rng, n_viol):
    """A consistent theta_hat and a box it violates in n_viol coordinates (0..2 eps deep)."""
    th_hat = random_theta(rng)
    eps = rng.uniform(0.05, 0.3, size=10)
    lo = th_hat - rng.uniform(0.1, 1.0, size=10)
    hi = th_hat + rng.uniform(0.1, 1.0, size=10)
    for k in rng.choice(10, size=n_viol, replace=False):
        depth = rng.uniform(0.0, 2.0) * eps[k]
        if rng.random() < 0.5:
            hi[k] = th_hat[k] - depth
            lo[k] = hi[k] - 1.0
        else:
            lo[k] = th_hat[k] + depth
            hi[k] = lo[k] + 1.0
    return th_hat, lo, hi, eps


@pytest.mark.kernel
def test_project_theta_matches_explicit_gain_formula(rng):
    for n_viol in (1, 1, 2, 3, 5, 10):
        th_hat, lo, hi, eps = layered_case(rng, n_viol)
        gamma = rng.uniform(0.1, 10.0)
        v = natural_velocity(th_hat, rng.normal(size=10), gamma)
        np.testing.assert_allclose(project_theta(th_hat, v, lo, hi, eps),
                                   project_theta_ref(th_hat, v, lo, hi, eps, gamma), rtol=1e-9, atol=1e-11)


@pytest.mark.kernel
def test_project_theta_identity_inside_and_inward(rng):
    box = cube_box()
    theta = cube_theta()
    for _ in range(10):
        v = natural_velocity(theta, rng.normal(size=10), 5.0)
        np.testing.assert_array_equal(project_theta(theta, v, box.lo, box.hi, box.eps), v)
    th_hat, lo, hi, eps = layered_case(rng, 3)
    for _ in range(20):
        v = rng.normal(size=10)
        outward = (th_hat > hi) & (v > 0) | (th_hat < lo) & (v < 0)
        v[outward] *= -1
        np.testing.assert_array_equal(project_theta(th_hat, v, lo, hi, eps), v)


@pytest.mark.kernel
def test_project_theta_removes_outward_component_on_outer_edge(rng):
    th_hat = random_theta(rng)
    eps = np.full(10, 0.1)
    for k in range(10):
        lo, hi = th_hat - 1.0, th_hat + 1.0
        hi[k] = th_hat[k] - eps[k]  # theta_hat_k on the outer edge of the upper layer
        v = rng.normal(size=10)
        v[k] = abs(v[k]) + 0.1
        out = project_theta(th_hat, v, lo, hi, eps)
        assert abs(out[k]) < 1e-12 * abs(v[k])
        hi[k] = th_hat[k] - 1.5 * eps[k]  # beyond the edge: c = 1 exactly
        assert project_theta(th_hat, v, lo, hi, eps)[k] == 0.0
        # the removed part is along g^-1 e_k (metric-orthogonal to moves that keep theta_k)
        np.testing.assert_allclose(out - v, -v[k] * np.linalg.solve(metric_trace(th_hat), np.eye(10)[k])
                                   / np.linalg.inv(metric_trace(th_hat))[k, k], rtol=1e-9, atol=1e-11)
        # half way into the layer: half removed
        hi[k] = th_hat[k] - 0.5 * eps[k]
        assert project_theta(th_hat, v, lo, hi, eps)[k] == pytest.approx(0.5 * v[k], rel=1e-12)


@pytest.mark.kernel
def test_project_theta_lyapunov_property(rng):
    """theta_true in the box: theta~^T Gamma^-1 Proj(v) <= theta~^T Gamma^-1 v, Gamma^-1 = g(theta_hat)/gamma."""
    worst = -np.inf
    for _ in range(300):
        th_hat, lo, hi, eps = layered_case(rng, int(rng.integers(1, 6)))
        th_true = rng.uniform(lo, hi)
        gamma = 10.0 ** rng.uniform(-2, 3)
        v = natural_velocity(th_hat, rng.normal(size=10) * 10, gamma)
        Gi = metric_trace(th_hat) / gamma
        tt = th_hat - th_true
        lhs, rhs = tt @ Gi @ project_theta(th_hat, v, lo, hi, eps), tt @ Gi @ v
        assert lhs <= rhs + 1e-9 * (1 + abs(rhs))
        worst = max(worst, lhs - rhs)
    assert worst <= 1e-9


# ----------------------------------------------------------------------------------------
# Discrete safeguard and stress test
# ----------------------------------------------------------------------------------------
@pytest.mark.kernel
def test_theta_step_full_step_when_inside(rng):
    box = cube_box()
    theta = cube_theta()
    v = natural_velocity(theta, rng.normal(size=10), 1e-2)
    np.testing.assert_array_equal(theta_step(theta, v, 1e-3, box.lo, box.hi, box.eps),
                                  spd_geodesic_step(theta, v, 1e-3))


@pytest.mark.kernel
def test_theta_step_corrects_small_overshoot_along_metric_direction(rng):
    for k in range(10):
        theta = random_theta(rng)
        v = natural_velocity(theta, rng.normal(size=10), 1.0)
        dt = 0.05
        full = spd_geodesic_step(theta, v, dt)
        d = full[k] - theta[k]
        lo, hi, eps = theta - 1e3, theta + 1e3, np.full(10, abs(d))
        edge = theta[k] + 0.5 * d  # the full step overshoots the outer edge by |d|/2 = eps/2
        if d > 0:
            hi[k] = edge - eps[k]
        else:
            lo[k] = edge + eps[k]
        out = theta_step(theta, v, dt, lo, hi, eps)
        edge = hi[k] + eps[k] if d > 0 else lo[k] - eps[k]  # the face as the code computes it
        assert out[k] == edge
        # moved back along g(full)^-1 e_k, nothing clipped elsewhere
        w = np.linalg.solve(metric_trace(full), np.eye(10)[k])
        np.testing.assert_allclose(out - full, (edge - full[k]) / w[k] * w, rtol=1e-8, atol=1e-12)
        assert is_physically_consistent(out)


@pytest.mark.kernel
def test_theta_step_large_overshoot_shortens_the_step(rng):
    box = cube_box()
    theta = cube_theta()
    for _ in range(20):
        v = natural_velocity(theta, rng.normal(size=10), 1e4)
        full = spd_geodesic_step(theta, v, 1.0)
        assert not box.contains(full)
        out = theta_step(theta, v, 1.0, box.lo, box.hi, box.eps)
        assert box.contains(out) and is_physically_consistent(out)
        assert 0.0 < np.linalg.norm(out - theta) < np.linalg.norm(full - theta)


@pytest.mark.kernel
def test_theta_step_holds_a_constraint_without_freezing_adaptation(rng):
    """Persistent outward push on m and h_z at dt = 1e-3: the plain 'project + geodesic step'
    creeps out of the enlarged box (second-order curvature), theta_step stays on the faces and
    the step length is essentially unchanged (no freezing of the other coordinates)."""
    box = cube_box()
    theta = plain = cube_theta()
    push = np.array([20.0, 0, 0, -10.0, 0, 0, 0, 0, 0, 0])
    plain_left, ratios = False, []
    for _ in range(3000):
        b = push + 5.0 * rng.normal(size=10)
        v = project_theta(theta, natural_velocity(theta, b, 1.0), box.lo, box.hi, box.eps)
        full = spd_geodesic_step(theta, v, 1e-3)
        new = theta_step(theta, v, 1e-3, box.lo, box.hi, box.eps)
        assert box.contains(new)
        ratios.append(np.linalg.norm(new - theta) / np.linalg.norm(full - theta))
        theta = new
        vp = project_theta(plain, natural_velocity(plain, b, 1.0), box.lo, box.hi, box.eps)
        plain = spd_geodesic_step(plain, vp, 1e-3)
        plain_left |= not box.contains(plain)
    assert plain_left
    assert theta[3] == box.lo[3] - box.eps[3]  # h_z held on the outer face
    assert min(ratios) > 0.95


@pytest.mark.kernel
def test_theta_step_from_outside_does_not_go_further_out(rng):
    box = cube_box()
    theta = cube_theta()
    theta[0] = box.hi[0] + 3 * box.eps[0]  # mass estimate beyond the enlarged box, J still PD
    assert is_physically_consistent(theta)

    def viol(t: np.ndarray) -> float:
        return np.max(np.maximum((t - box.hi - box.eps) / box.eps, (box.lo - box.eps - t) / box.eps))

    for _ in range(20):
        v = rng.normal(size=10) * 100
        out = theta_step(theta, v, 0.1, box.lo, box.hi, box.eps)
        assert viol(out) <= viol(theta) + 1e-12
        assert is_physically_consistent(out)


@pytest.mark.slow
def test_random_walk_stays_in_enlarged_box_and_consistent(rng):
    """10^4 steps of natural velocity -> projection -> guarded geodesic step with large random
    gains, gradients and time steps; plus the diagonal law for efficiencies."""
    box = cube_box()
    lam_box = ParameterBox(np.full(6, 0.1), np.ones(6), 0.05)
    theta = cube_theta()
    lam = np.ones(6)
    in_layer = 0
    for i in range(10_000):
        gamma = 10.0 ** rng.uniform(-1, 4)
        dt = 10.0 ** rng.uniform(-4, 0)
        b = rng.standard_t(2, size=10) * 10.0 ** rng.uniform(-2, 3)
        v = natural_velocity(theta, b, gamma)
        if i % 3:  # mostly projected, sometimes raw (only the safeguard acts)
            v = project_theta(theta, v, box.lo, box.hi, box.eps)
        theta = theta_step(theta, v, dt, box.lo, box.hi, box.eps)
        assert box.contains(theta), i
        assert np.linalg.eigvalsh(pseudo_inertia(theta))[0] > 0.0, i
        in_layer += not box.contains(theta, enlarged=False)

        tau = rng.normal(size=6) * 10.0 ** rng.uniform(-1, 4)
        if i % 3:
            tau = project_box_diag(lam, tau, lam_box.lo, lam_box.hi, lam_box.eps)
        lam = box_step_diag(lam, tau, dt, lam_box.lo, lam_box.hi, lam_box.eps)
        assert lam_box.contains(lam) and lam.min() > 0.0, i
    assert is_physically_consistent(theta)
    assert in_layer > 100  # the walk really pressed against the box


# ----------------------------------------------------------------------------------------
# ParameterBox
# ----------------------------------------------------------------------------------------
@pytest.mark.kernel
def test_parameter_box_validation():
    ok = dict(lo=np.zeros(3), hi=np.ones(3), eps=0.1)
    box = ParameterBox(**ok)
    assert box.eps.shape == (3,) and box.dim == 3
    with pytest.raises(ValueError, match="read-only"):
        box.lo[0] = 5.0  # read-only
    bad = [
        (dict(ok, lo=np.zeros((3, 1))), "lo"),
        (dict(ok, lo=[]), "lo"),
        (dict(ok, hi=np.ones(4)), "hi"),
        (dict(ok, hi=np.array([1.0, 0.0, 1.0])), "hi"),
        (dict(ok, eps=np.ones(2)), "eps"),
        (dict(ok, eps=0.0), "eps"),
        (dict(ok, eps=[0.1, -0.1, 0.1]), "eps"),
        (dict(ok, lo=[0.0, np.nan, 0.0]), "lo"),
        (dict(ok, hi=[1.0, np.inf, 1.0]), "hi"),
        (dict(ok, eps="abc"), "eps"),
    ]
    for kwargs, field in bad:
        with pytest.raises(ValueError, match=rf"ParameterBox\.{field}\b"):
            ParameterBox(**kwargs)


@pytest.mark.kernel
def test_parameter_box_contains():
    box = ParameterBox(np.zeros(2), np.ones(2), np.array([0.1, 0.2]))
    assert box.contains([0.5, 0.5]) and box.contains([0.5, 0.5], enlarged=False)
    assert box.contains([1.05, -0.15]) and not box.contains([1.05, -0.15], enlarged=False)
    assert not box.contains([1.11, 0.5]) and not box.contains([0.5, -0.21])
    assert not box.contains([0.5, 0.5, 0.5])


# ----------------------------------------------------------------------------------------
# The allocation-free kernels and their declared scratch
# ----------------------------------------------------------------------------------------
#: Entries past a kernel's declared scratch, filled with a sentinel the kernel must not touch.
GUARD = 16
SENTINEL = -7.25e77


def run_in_scratch(kernel, args: tuple, size: int, fill: float) -> np.ndarray:
    """``kernel(*args, work)`` with ``work`` exactly ``size`` entries of ``fill``, a view of a
    buffer whose tail beyond ``size`` holds the sentinel; returns that buffer (to check the tail)."""
    buf = np.full(size + GUARD, fill)
    buf[size:] = SENTINEL
    kernel(*args, buf[:size])
    return buf


def assert_scratch_only(kernel, make_args, size: int, outputs) -> None:
    """The kernel reads only what it wrote in its declared scratch and writes nothing past it:
    its outputs (``outputs(args)``, arrays) are bit for bit the same whatever the scratch held
    before (NaN or huge numbers), and the guard beyond the declared size is untouched."""
    results = []
    for fill in (np.nan, 1e300, -3.0):
        args = make_args()
        buf = run_in_scratch(kernel, args, size, fill)
        assert np.all(buf[size:] == SENTINEL), f"{kernel}: wrote past its declared scratch of {size}"
        results.append([np.array(o, copy=True) for o in outputs(args)])
    for other in results[1:]:
        for a, b in zip(results[0], other, strict=True):
            assert np.array_equal(a, b, equal_nan=True), f"{kernel}: depends on the scratch's previous content"


def _checked_views() -> bool:
    import numba

    from coopmanip_env.compiled.views import CHECKED

    return bool(CHECKED or numba.config.DISABLE_JIT)


def edge_box(theta: np.ndarray, rng: np.random.Generator) -> tuple:
    """A box around theta (10,) whose faces differ per coordinate; theta sits in the boundary
    layer of a few of them (the projection and the face correction act)."""
    half = 0.3 * np.abs(theta) + 0.05 + 0.01 * np.arange(10)
    lo, hi = theta - half, theta + half
    eps = 0.1 * half
    hi[0] = theta[0] - 0.5 * eps[0]   # m in the upper layer
    lo[3] = theta[3] + 0.5 * eps[3]   # h_z in the lower layer
    return lo, hi, eps


@pytest.mark.kernel
def test_natural_velocity_kernel_uses_only_its_scratch(rng):
    from coopmanip_env.compiled.control.natural_gradient import NATURAL_VELOCITY_WORK, _natural_velocity_ws

    theta, c = random_theta(rng), rng.normal(size=10)
    out = np.empty(10)
    assert_scratch_only(_natural_velocity_ws, lambda: (theta, c, 2.5, out), NATURAL_VELOCITY_WORK, lambda a: [a[3]])
    # and it is the natural velocity gamma g^-1 c (metric from the trace formula)
    np.testing.assert_allclose(out, 2.5 * np.linalg.solve(metric_trace(theta), c), rtol=1e-9, atol=1e-12)


@pytest.mark.kernel
def test_project_theta_kernel_uses_only_its_scratch(rng):
    from coopmanip_env.compiled.control.projection import PROJECT_THETA_WORK, _project_theta_ws

    theta = random_theta(rng)
    lo, hi, eps = edge_box(theta, rng)
    tau = 0.1 * rng.normal(size=10)
    tau[0], tau[3] = 1.0, -1.0  # outward on both held faces
    v = np.empty(10)
    assert_scratch_only(_project_theta_ws, lambda: (theta, tau, lo, hi, eps, v), PROJECT_THETA_WORK, lambda a: [a[5]])
    # the explicit-gain formula, constraint by constraint in index order (Gamma = g^-1)
    Gam = np.linalg.inv(metric_trace(theta))
    ref, corrections = tau.copy(), 0
    for k in range(10):
        if theta[k] > hi[k] and ref[k] > 0:
            c = min(1.0, (theta[k] - hi[k]) / eps[k])
        elif theta[k] < lo[k] and ref[k] < 0:
            c = min(1.0, (lo[k] - theta[k]) / eps[k])
        else:
            continue
        ref = ref - c * ref[k] * Gam[:, k] / Gam[k, k]
        corrections += 1
    assert corrections >= 1
    np.testing.assert_allclose(v, ref, rtol=1e-8, atol=1e-12)


@pytest.mark.kernel
@pytest.mark.parametrize("dt", [1e-3, 5.0])  # the series path and the eigen-factor path
def test_spd_geodesic_step_kernel_uses_only_its_scratch(rng, dt):
    from coopmanip_env.compiled.control.geodesic import SPD_GEODESIC_STEP_WORK, _spd_geodesic_step_ws

    theta, theta_dot = random_theta(rng), rng.normal(size=10) * 0.2
    out = np.empty(10)
    assert_scratch_only(_spd_geodesic_step_ws, lambda: (theta, theta_dot, dt, out), SPD_GEODESIC_STEP_WORK,
                        lambda a: [a[3]])
    np.testing.assert_allclose(out, geodesic_ref(theta, theta_dot, dt), rtol=1e-9, atol=1e-11)


@pytest.mark.kernel
def test_geodesic_factor_kernels_use_only_their_scratch(rng):
    from coopmanip_env.compiled.control.geodesic import (
        GEODESIC_EVAL_WORK,
        GEODESIC_FACTORS_WORK,
        _geodesic_eval_ws,
        _geodesic_factors_ws,
    )

    theta, theta_dot = random_theta(rng), rng.normal(size=10)
    F, mu, out = np.empty((4, 4)), np.empty(4), np.empty(10)
    assert_scratch_only(_geodesic_factors_ws, lambda: (theta, theta_dot, F, mu), GEODESIC_FACTORS_WORK, lambda a: [a[2], a[3]])
    np.testing.assert_allclose(F @ F.T, J_reference(theta), rtol=1e-10, atol=1e-12)  # J(0) = F F^T
    assert_scratch_only(_geodesic_eval_ws, lambda: (F, mu, 0.7, MAX_LOG_STEP, out), GEODESIC_EVAL_WORK, lambda a: [a[4]])
    np.testing.assert_allclose(out, geodesic_ref(theta, theta_dot, 0.7), rtol=1e-9, atol=1e-11)


@pytest.mark.kernel
@pytest.mark.parametrize("case", ["full step", "face correction", "bisection"])
def test_theta_step_kernel_uses_only_its_scratch(rng, case):
    from coopmanip_env.compiled.control.geodesic import THETA_STEP_WORK, _theta_step_ws

    theta = random_theta(rng)
    lo, hi, eps = theta - 1e3, theta + 1e3, np.full(10, 1e3)
    v = natural_velocity(theta, rng.normal(size=10), 1.0)
    dt = 0.05
    full = spd_geodesic_step(theta, v, dt)
    if case == "face correction":  # the full step overshoots the outer edge of m's layer by half a layer
        d = full[0] - theta[0]
        eps[0] = abs(d)
        if d > 0:
            hi[0] = theta[0] + 0.5 * d - eps[0]
        else:
            lo[0] = theta[0] + 0.5 * d + eps[0]
    elif case == "bisection":  # a step far beyond the box
        lo, hi, eps = theta - 0.01, theta + 0.01, np.full(10, 0.001)
        v = v * 1e3
    out = np.empty(10)
    assert_scratch_only(_theta_step_ws, lambda: (theta, v, dt, lo, hi, eps, out), THETA_STEP_WORK, lambda a: [a[6]])
    np.testing.assert_array_equal(out, theta_step(theta, v, dt, lo, hi, eps))
    assert np.all(out >= lo - eps) and np.all(out <= hi + eps) and is_physically_consistent(out)
    if case == "full step":
        np.testing.assert_array_equal(out, full)
    elif case == "face correction":
        assert out[0] in (hi[0] + eps[0], lo[0] - eps[0])
    else:
        assert 0.0 < np.linalg.norm(out - theta) < np.linalg.norm(spd_geodesic_step(theta, v, dt) - theta)


@pytest.mark.kernel
def test_well_conditioned_test_reads_J_of_theta(rng):
    """lambda_min(J) > r tr(J) decided by the factorisation, at both sides of the threshold."""
    from coopmanip_env.compiled.control.geodesic import WELL_CONDITIONED_WORK, _well_conditioned

    for _ in range(5):
        theta = random_theta(rng)
        w = np.linalg.eigvalsh(J_reference(theta))
        ratio = w[0] / w.sum()
        for r, expected in ((0.9 * ratio, True), (1.1 * ratio, False)):
            buf = np.full(WELL_CONDITIONED_WORK + GUARD, np.nan)
            buf[WELL_CONDITIONED_WORK:] = SENTINEL
            assert bool(_well_conditioned(theta, r, buf[:WELL_CONDITIONED_WORK])) == expected
            assert np.all(buf[WELL_CONDITIONED_WORK:] == SENTINEL)
    assert not _well_conditioned(np.full(10, np.nan), 1e-10, np.empty(WELL_CONDITIONED_WORK))


@pytest.mark.kernel
def test_scratch_layouts_nest_the_callees_scratch():
    """A kernel's trailing ``nested`` block holds any of its callees' declared scratch."""
    from coopmanip_env.compiled.control import geodesic as geo
    from coopmanip_env.compiled.control import natural_gradient as ng
    from coopmanip_env.compiled.control import projection as pr

    assert ng.NATURAL_VELOCITY_SCRATCH["inverse_metric"].size == ng.INVERSE_METRIC_WORK
    assert pr.PROJECT_THETA_SCRATCH["inverse_metric"].size == ng.INVERSE_METRIC_WORK
    callees = [geo.GEODESIC_PREP_SCRATCH, geo.GEODESIC_SERIES_SCRATCH, geo.GEODESIC_EIG_SCRATCH, geo.GEODESIC_EVAL_SCRATCH]
    for layout in (geo.SPD_GEODESIC_STEP_SCRATCH, geo.THETA_STEP_SCRATCH):
        nested = layout["nested"]
        assert nested.stop == layout.size() and all(c.size() <= nested.size for c in callees)
    assert geo.THETA_STEP_SCRATCH["nested"].size >= geo.WELL_CONDITIONED_WORK


@pytest.mark.kernel
def test_too_short_scratch_raises_index_error_when_checked(rng):
    """With checked views (plain Python, or COOPMANIP_CHECKED_VIEWS=1) a scratch one entry
    shorter than the declared layout is refused with IndexError instead of being overrun."""
    if not _checked_views():
        pytest.skip("scratch views are unchecked in this mode (the checked runs of tests/test_checked_kernels.py cover it)")
    from coopmanip_env.compiled.control import geodesic as geo
    from coopmanip_env.compiled.control import natural_gradient as ng
    from coopmanip_env.compiled.control import projection as pr

    theta, v = random_theta(rng), rng.normal(size=10)
    lo, hi, eps = theta - 1.0, theta + 1.0, np.full(10, 0.1)
    F, mu, out = np.linalg.cholesky(J_reference(theta)), np.ones(4), np.empty(10)
    cases = [
        (ng._natural_velocity_ws, (theta, v, 1.0, out), ng.NATURAL_VELOCITY_WORK),
        (pr._project_theta_ws, (theta, v, lo, hi, eps, out), pr.PROJECT_THETA_WORK),
        (geo._spd_geodesic_step_ws, (theta, v, 0.01, out), geo.SPD_GEODESIC_STEP_WORK),
        (geo._theta_step_ws, (theta, v, 0.01, lo, hi, eps, out), geo.THETA_STEP_WORK),
        (geo._geodesic_factors_ws, (theta, v, F.copy(), mu.copy()), geo.GEODESIC_FACTORS_WORK),
        (geo._geodesic_eval_ws, (F, mu, 0.1, MAX_LOG_STEP, out), geo.GEODESIC_EVAL_WORK),
        (geo._well_conditioned, (theta, 1e-10), geo.WELL_CONDITIONED_WORK),
    ]
    for kernel, args, size in cases:
        kernel(*args, np.zeros(size))  # the declared size is enough
        with pytest.raises(IndexError):
            kernel(*args, np.zeros(size - 1))
