"""Grasp map, linear forms and saturation (coopmanip_env.actuation) against docs/mathematics.md#3-actuation by hand."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coopmanip_env.compiled.actuation import SATURATION_MODES, Hbar, Hbar_solve, Y_r, Y_rho, actuate, grasp_map, rho_from

pytestmark = pytest.mark.kernel  # also run as plain Python and with checked views: tests/test_checked_kernels.py


def sk(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def H_spec(R, r):
    H = np.eye(6)
    H[3:, :3] = sk(R @ r)
    return H


def _cases(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        R = Rotation.random(random_state=rng.integers(2**31)).as_matrix()
        yield rng, R


def test_grasp_map_moves_a_wrench_to_P():
    """H(R, r) [f; t] = [f; t + (R r) x f]: the torque about P of a force applied at R r."""
    for rng, R in _cases(20, 0):
        r = rng.normal(size=3)
        f, t = rng.normal(size=(2, 3))
        np.testing.assert_allclose(grasp_map(R, r) @ np.r_[f, t], np.r_[f, t + np.cross(R @ r, f)], atol=1e-13)
        np.testing.assert_allclose(grasp_map(R, r), H_spec(R, r), atol=1e-15)


def test_grasp_map_property_1_and_inverse():
    for rng, R in _cases(20, 1):
        a, b = rng.normal(size=(2, 3))
        np.testing.assert_allclose(grasp_map(R, a) @ grasp_map(R, b), grasp_map(R, a + b), atol=1e-13)
        np.testing.assert_allclose(grasp_map(R, a) @ grasp_map(R, -a), np.eye(6), atol=1e-13)
        np.testing.assert_allclose(np.linalg.inv(grasp_map(R, a)), grasp_map(R, -a), atol=1e-12)


def test_rho_from():
    lam = np.array([0.3, 0.5, 0.9, 0.2, 0.4, 1.0])
    r = np.array([1.0, -2.0, 0.5])
    np.testing.assert_array_equal(rho_from(lam, r), np.r_[0.3 * r, 0.5 * r, 0.9 * r])


def test_Y_rho_matches_spec():
    for rng, R in _cases(10, 2):
        u = rng.normal(size=6)
        ref = np.zeros((6, 9))
        for j in range(3):
            e = np.zeros(3)
            e[j] = 1.0
            ref[3:, 3 * j : 3 * j + 3] = -u[j] * sk(e) @ R
        np.testing.assert_allclose(Y_rho(R, u), ref, atol=1e-15)


def test_linear_forms_reproduce_the_delivered_wrench():
    """H(R, r) Lambda u = Y_lambda(u) lambda + Y_rho(R, u) rho = Hbar(R, lambda, rho) u."""
    for rng, R in _cases(50, 3):
        r = rng.normal(size=3)
        lam = rng.uniform(0.05, 1.0, 6)
        u = rng.normal(size=6) * 3
        rho = np.concatenate([lam[j] * r for j in range(3)])  # docs/mathematics.md section 3.3, typed in
        ref = H_spec(R, r) @ np.diag(lam) @ u
        np.testing.assert_allclose(np.diag(u) @ lam + Y_rho(R, u) @ rho, ref, rtol=1e-12, atol=1e-12)
        Hb = Hbar(R, lam, rho)
        np.testing.assert_allclose(Hb @ u, ref, rtol=1e-12, atol=1e-12)
        # structure: block lower triangular, positive diagonal, column j of Q = (R rho_j) x e_j
        np.testing.assert_array_equal(Hb[:3, 3:], 0.0)
        np.testing.assert_allclose(np.diag(Hb), lam, atol=0)
        np.testing.assert_array_equal(Hb[:3, :3], np.diag(lam[:3]))
        for j in range(3):
            np.testing.assert_allclose(Hb[3:, j], np.cross(R @ rho[3 * j : 3 * j + 3], np.eye(3)[j]), atol=1e-14)


def test_Hbar_with_unequal_rho_blocks_is_still_linear():
    """The estimators treat rho as 9 free numbers: Hbar u = Y_lambda lambda + Y_rho rho for any rho."""
    for rng, R in _cases(20, 4):
        lam = rng.uniform(0.05, 1.0, 6)
        rho = rng.normal(size=9)
        u = rng.normal(size=6)
        np.testing.assert_allclose(Hbar(R, lam, rho) @ u, np.diag(u) @ lam + Y_rho(R, u) @ rho, atol=1e-12)


def test_Hbar_solve_inverts_Hbar():
    for rng, R in _cases(50, 5):
        lam = rng.uniform(0.02, 1.0, 6)
        rho = rng.normal(size=9)
        y = rng.normal(size=6)
        u = Hbar_solve(R, lam, rho, y)
        Hb = Hbar(R, lam, rho)
        np.testing.assert_allclose(Hb @ u, y, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(u, np.linalg.solve(Hb, y), rtol=1e-10, atol=1e-11)


def test_Y_r():
    """H(R, r) tau = tau + Y_r(R, tau) r, and Y_r = [[0], [-[f]x R]] (docs/mathematics.md section 3.1)."""
    for rng, R in _cases(20, 6):
        r = rng.normal(size=3)
        tau = rng.normal(size=6)
        Y = Y_r(R, tau)
        np.testing.assert_allclose(H_spec(R, r) @ tau, tau + Y @ r, atol=1e-13)
        ref = np.zeros((6, 3))
        ref[3:] = -sk(tau[:3]) @ R
        np.testing.assert_allclose(Y, ref, atol=1e-15)


# ----------------------------------------------------------------------------------------
# saturation and efficiency
# ----------------------------------------------------------------------------------------
LIM = np.array([0.5, 0.5, 0.5, 0.25, 0.25, 0.25])


def _edge_commands(lim):
    """Per-axis commands just below, at and just above +-limit (one agent per row)."""
    rows = []
    for scale_up in (False, True):
        for sign in (1.0, -1.0):
            for kind in ("below", "at", "above"):
                x = lim.copy()
                if kind == "below":
                    x = np.nextafter(lim, 0.0)
                elif kind == "above":
                    x = np.nextafter(lim, np.inf)
                if scale_up:
                    x = x * (1.5 if kind == "above" else 1.0)
                rows.append(sign * x)
    rows.append(np.zeros(6))
    rows.append(np.array([0.1, -0.2, 0.3, -0.05, 0.1, 0.2]))
    rows.append(np.array([1e6, -1e6, 7.0, -1e30, 1e300, -3.0]))
    return np.array(rows)


def test_command_saturation_clips_exactly_at_the_limits():
    """"command": produced = clip(u, -lim, lim) per axis, delivered = lambda * produced."""
    u = _edge_commands(LIM)
    n = u.shape[0]
    lam = np.tile([0.3, 0.5, 1.0, 0.3, 0.5, 1.0], (n, 1))
    produced, delivered = actuate(u, lam, np.tile(LIM, (n, 1)), SATURATION_MODES["command"])
    ref = np.clip(u, -LIM, LIM)
    np.testing.assert_array_equal(produced, ref)
    np.testing.assert_array_equal(delivered, lam * ref)
    assert np.all(np.abs(produced) <= LIM)
    # below the limit the command passes through untouched, above it is exactly the limit
    below = np.abs(u) < LIM
    np.testing.assert_array_equal(produced[below], u[below])
    above = np.abs(u) > LIM
    np.testing.assert_array_equal(np.abs(produced[above]), np.broadcast_to(LIM, u.shape)[above])
    assert above.sum() > 10 and below.sum() > 10


def test_delivered_saturation_clips_the_delivered_wrench():
    """"delivered": delivered = clip(lambda u, -lim, lim) per axis and produced = delivered / lambda."""
    rng = np.random.default_rng(7)
    n = 400
    lam = rng.uniform(0.05, 1.0, (n, 6))
    lim = rng.uniform(0.1, 2.0, (n, 6))
    # commands whose delivered value lands just below, at and just above the limit, and far out
    target = lim * rng.choice([np.nextafter(1.0, 0.0), 1.0, np.nextafter(1.0, 2.0), 0.3, 1.7, -0.3, -1.0, -1.7], (n, 6))
    u = target / lam
    produced, delivered = actuate(u, lam, lim, SATURATION_MODES["delivered"])
    np.testing.assert_array_equal(delivered, np.clip(lam * u, -lim, lim))
    assert np.all(np.abs(delivered) <= lim)  # exactly, no rounding overshoot
    np.testing.assert_allclose(produced, delivered / lam, rtol=2e-16 * 4, atol=0)
    unsat = np.abs(lam * u) <= lim
    np.testing.assert_array_equal(produced[unsat], u[unsat])  # no dead zone when unsaturated
    assert unsat.sum() > 100 and (~unsat).sum() > 100


def test_saturation_modes_differ_under_a_fault():
    """With lambda = 0.3 and limit 0.5: u = 1 saturates the command (0.5 -> 0.15 delivered) but not
    the delivered wrench (0.3); u = 2 gives 0.5 delivered in the delivered reading."""
    lam = np.full((1, 6), 0.3)
    lim = np.full((1, 6), 0.5)
    u = np.array([[1.0, 2.0, -1.0, -2.0, 0.1, 10.0]])
    p_c, d_c = actuate(u, lam, lim, 0)
    np.testing.assert_array_equal(p_c, [[0.5, 0.5, -0.5, -0.5, 0.1, 0.5]])
    np.testing.assert_array_equal(d_c, 0.3 * p_c)
    p_d, d_d = actuate(u, lam, lim, 1)
    np.testing.assert_allclose(d_d, [[0.3, 0.5, -0.3, -0.5, 0.03, 0.5]], rtol=1e-15)
    np.testing.assert_allclose(p_d, [[1.0, 0.5 / 0.3, -1.0, -0.5 / 0.3, 0.1, 0.5 / 0.3]], rtol=1e-15)


def test_no_limit_is_identity_times_efficiency():
    rng = np.random.default_rng(8)
    u = rng.normal(size=(5, 6)) * 1e3
    lam = rng.uniform(0.1, 1.0, (5, 6))
    inf = np.full((5, 6), np.inf)
    for mode in (0, 1):
        produced, delivered = actuate(u, lam, inf, mode)
        np.testing.assert_array_equal(produced, u)
        np.testing.assert_array_equal(delivered, lam * u)
