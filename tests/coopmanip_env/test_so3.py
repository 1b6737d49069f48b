"""SO(3) utilities (coopmanip_env.so3) against independent references.

References: numpy's cross/matmul/inv, scipy's Rotation (scalar-first quaternions) and
scipy.linalg.expm of the skew matrix, finite differences of the rotation path for the MRP
kinematics, and the closed form sigma = e tan(phi/4) of the modified Rodrigues parameters.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.spatial.transform import Rotation

from coopmanip_env.compiled.linalg import cross, inv3, mm, mtv, mv, skew
from coopmanip_env.compiled.rotations import (
    expm_so3,
    mrp_G,
    mrp_to_rot,
    quat_exp,
    quat_mul,
    quat_to_rot,
    rot_to_mrp,
    rot_to_quat,
    rot_z,
)

pytestmark = pytest.mark.kernel  # also run as plain Python and with checked views: tests/test_checked_kernels.py


def _skew_ref(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _random_quats(n, seed):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _angle_axis_rotations():
    """Rotations whose trace is negative or close to -1: each branch of Shepperd's method."""
    out = []
    for axis in np.eye(3):
        for ang in (np.pi, np.pi - 1e-9, 0.9 * np.pi, 3.0):
            out.append(Rotation.from_rotvec(ang * axis).as_matrix())
    tilted = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    out.append(Rotation.from_rotvec(np.pi * tilted).as_matrix())
    out.append(np.eye(3))
    return out


# ----------------------------------------------------------------------------------------
# small linear algebra
# ----------------------------------------------------------------------------------------
def test_skew_and_cross_match_numpy():
    rng = np.random.default_rng(1)
    for _ in range(50):
        a, b = rng.normal(size=(2, 3))
        np.testing.assert_array_equal(skew(a), _skew_ref(a))
        np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), rtol=0, atol=1e-14)
        np.testing.assert_allclose(cross(a, b), np.cross(a, b), rtol=0, atol=1e-14)


def test_small_products_and_inverse_match_numpy():
    rng = np.random.default_rng(2)
    for shape in ((3, 3, 3), (6, 6, 6), (3, 6, 2)):
        A = rng.normal(size=shape[:2])
        B = rng.normal(size=shape[1:])
        np.testing.assert_allclose(mm(A, B), A @ B, atol=1e-13)
        x = rng.normal(size=shape[1])
        np.testing.assert_allclose(mv(A, x), A @ x, atol=1e-13)
        y = rng.normal(size=shape[0])
        np.testing.assert_allclose(mtv(A, y), A.T @ y, atol=1e-13)
    for _ in range(20):
        A = rng.normal(size=(3, 3)) + 3 * np.eye(3)
        np.testing.assert_allclose(inv3(A), np.linalg.inv(A), rtol=1e-12, atol=1e-13)


# ----------------------------------------------------------------------------------------
# quaternions and rotation matrices
# ----------------------------------------------------------------------------------------
def test_quat_to_rot_matches_scipy_and_is_a_rotation():
    for q in _random_quats(200, 3):
        R = quat_to_rot(q)
        np.testing.assert_allclose(R, Rotation.from_quat(q, scalar_first=True).as_matrix(), atol=1e-14)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    # a non-unit quaternion is normalised first
    q = _random_quats(1, 4)[0]
    np.testing.assert_allclose(quat_to_rot(3.7 * q), quat_to_rot(q), atol=1e-15)


def test_rot_to_quat_round_trip_with_nonnegative_scalar():
    rots = [quat_to_rot(q) for q in _random_quats(300, 5)] + _angle_axis_rotations()
    for R in rots:
        q = rot_to_quat(R)
        assert q[0] >= 0.0
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        np.testing.assert_allclose(quat_to_rot(q), R, atol=1e-13)
    for q in _random_quats(100, 6):
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(rot_to_quat(quat_to_rot(q)), q, atol=1e-13)


def test_quat_mul_composes_rotations_b_first():
    qs = _random_quats(100, 7)
    for a, b in zip(qs[::2], qs[1::2], strict=True):
        np.testing.assert_allclose(quat_to_rot(quat_mul(a, b)), quat_to_rot(a) @ quat_to_rot(b), atol=1e-14)
    # not commutative: the order matters
    a, b = qs[0], qs[1]
    assert not np.allclose(quat_to_rot(quat_mul(a, b)), quat_to_rot(quat_mul(b, a)), atol=1e-6)


@pytest.mark.parametrize("scale", [0.0, 1e-12, 1e-9, 1e-5, 0.3, 1.0, 3.0, np.pi, 7.5, 40.0])
def test_expm_so3_matches_scipy_expm(scale):
    rng = np.random.default_rng(int(scale * 1000) % 2**32)
    for _ in range(10):
        e = rng.normal(size=3)
        phi = scale * e / np.linalg.norm(e)
        ref = sla.expm(_skew_ref(phi))
        np.testing.assert_allclose(expm_so3(phi), ref, rtol=0, atol=2e-14 * max(1.0, scale))
        q = quat_exp(phi)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        np.testing.assert_allclose(quat_to_rot(q), ref, atol=2e-14 * max(1.0, scale))


def test_expm_so3_is_exact_for_a_rotation_about_z():
    for ang in (-2.0, 0.1, 1.0, 4.0):
        np.testing.assert_allclose(expm_so3(np.array([0.0, 0.0, ang])), rot_z(ang), atol=1e-15)
    c, s = np.cos(0.7), np.sin(0.7)
    np.testing.assert_allclose(rot_z(0.7), [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=0)


# ----------------------------------------------------------------------------------------
# modified Rodrigues parameters
# ----------------------------------------------------------------------------------------
def test_mrp_closed_form_and_shadow_set():
    e = np.array([2.0, -1.0, 0.5])
    e /= np.linalg.norm(e)
    for phi in (0.0, 0.3, 1.0, 2.5, np.pi - 1e-6):
        R = Rotation.from_rotvec(phi * e).as_matrix()
        np.testing.assert_allclose(rot_to_mrp(R), e * np.tan(phi / 4), atol=1e-13)
        np.testing.assert_allclose(rot_to_mrp(R.T), -e * np.tan(phi / 4), atol=1e-13)
    # a rotation by 1.5 pi about e is the rotation by -0.5 pi about e: the shadow set is chosen
    R = Rotation.from_rotvec(1.5 * np.pi * e).as_matrix()
    s = rot_to_mrp(R)
    np.testing.assert_allclose(s, -e * np.tan(np.pi / 8), atol=1e-13)
    assert np.linalg.norm(e * np.tan(1.5 * np.pi / 4)) > 1.0  # the other set would exceed 1


def test_mrp_norm_at_most_one_and_round_trip():
    rots = [quat_to_rot(q) for q in _random_quats(500, 8)] + _angle_axis_rotations()
    for R in rots:
        s = rot_to_mrp(R)
        assert np.linalg.norm(s) <= 1.0 + 1e-12
        np.testing.assert_allclose(mrp_to_rot(s), R, atol=1e-12)
    # angle pi: |sigma| = 1 exactly (boundary of the set)
    R = Rotation.from_rotvec(np.pi * np.array([0.0, 1.0, 0.0])).as_matrix()
    assert np.linalg.norm(rot_to_mrp(R)) == pytest.approx(1.0, abs=1e-12)


def test_mrp_G_equivalent_forms():
    rng = np.random.default_rng(9)
    for _ in range(50):
        s = rng.uniform(-0.6, 0.6, 3)
        S = _skew_ref(s)
        s2 = s @ s
        G1 = 0.5 * (1 + s2) * np.eye(3) - S + S @ S
        G2 = 0.5 * (1 - s2) * np.eye(3) - S + np.outer(s, s)
        np.testing.assert_allclose(mrp_G(s), G1, atol=1e-14)
        np.testing.assert_allclose(mrp_G(s), G2, atol=1e-14)


def test_mrp_kinematics_for_spatial_angular_velocity_finite_difference():
    """sigma_dot = 0.5 G(sigma) w, where d/dt R = [w]x R (w spatial, docs/mathematics.md section 4.2)."""
    rng = np.random.default_rng(10)
    h = 1e-6
    for q in _random_quats(60, 11):
        R = quat_to_rot(q)
        s0 = rot_to_mrp(R)
        if np.linalg.norm(s0) > 0.9:  # stay away from the shadow switch at |sigma| = 1
            continue
        w = rng.normal(size=3)
        sp = rot_to_mrp(expm_so3(w * h) @ R)
        sm = rot_to_mrp(expm_so3(-w * h) @ R)
        fd = (sp - sm) / (2 * h)
        np.testing.assert_allclose(0.5 * mrp_G(s0) @ w, fd, rtol=0, atol=2e-8 * np.linalg.norm(w))
        # the body-frame reading (R exp(w h)) gives a different rate: the test can tell them apart
        sb = (rot_to_mrp(R @ expm_so3(w * h)) - rot_to_mrp(R @ expm_so3(-w * h))) / (2 * h)
        if np.linalg.norm(s0) > 0.2:
            assert not np.allclose(sb, fd, atol=1e-5)
