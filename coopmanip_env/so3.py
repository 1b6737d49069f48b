"""Rotations: skew matrices, unit quaternions, the exponential map and MRPs.

Conventions
-----------
- Quaternions are scalar first, ``q = [w, x, y, z]``, unit norm, and ``quat_to_rot(q)`` is
  the rotation P -> I (it maps body coordinates to inertial coordinates).
- ``skew(a) @ b == np.cross(a, b)``.
- Modified Rodrigues parameters ``sigma = e tan(phi / 4)``; the shadow set is chosen so that
  ``|sigma| <= 1`` (SPEC 4).
"""

from __future__ import annotations

import numpy as np

from coopmanip_env._jit import njit


@njit
def skew(a: np.ndarray) -> np.ndarray:
    """(3,) -> (3, 3) matrix with ``skew(a) @ b = a x b``."""
    S = np.zeros((3, 3))
    S[0, 1] = -a[2]
    S[0, 2] = a[1]
    S[1, 0] = a[2]
    S[1, 2] = -a[0]
    S[2, 0] = -a[1]
    S[2, 1] = a[0]
    return S


@njit
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two (3,) vectors (allocation-light, numba friendly)."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Small dense product A @ B by loops (numba's ``@`` calls BLAS, slow for 3x3 and 6x6)."""
    n, k = A.shape
    m = B.shape[1]
    C = np.zeros((n, m))
    for i in range(n):
        for l in range(k):
            a = A[i, l]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[l, j]
    return C


@njit
def mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Small dense product A @ x by loops."""
    n, k = A.shape
    y = np.zeros(n)
    for i in range(n):
        s = 0.0
        for l in range(k):
            s += A[i, l] * x[l]
        y[i] = s
    return y


@njit
def mtv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Small dense product A.T @ x by loops."""
    n, k = A.shape
    y = np.zeros(k)
    for l in range(n):
        xl = x[l]
        for i in range(k):
            y[i] += A[l, i] * xl
    return y


@njit
def inv3(A: np.ndarray) -> np.ndarray:
    """Inverse of a 3x3 matrix by cofactors."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, i = A[2, 0], A[2, 1], A[2, 2]
    co0 = e * i - f * h
    co1 = f * g - d * i
    co2 = d * h - e * g
    det = a * co0 + b * co1 + c * co2
    out = np.empty((3, 3))
    out[0, 0] = co0 / det
    out[1, 0] = co1 / det
    out[2, 0] = co2 / det
    out[0, 1] = (c * h - b * i) / det
    out[1, 1] = (a * i - c * g) / det
    out[2, 1] = (b * g - a * h) / det
    out[0, 2] = (b * f - c * e) / det
    out[1, 2] = (c * d - a * f) / det
    out[2, 2] = (a * e - b * d) / det
    return out


@njit
def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] -> rotation matrix (3, 3). The input is normalised first."""
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


@njit
def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> unit quaternion [w, x, y, z] with w >= 0 (Shepperd's method)."""
    q = np.empty(4)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q[0] = 0.25 * s
        q[1] = (R[2, 1] - R[1, 2]) / s
        q[2] = (R[0, 2] - R[2, 0]) / s
        q[3] = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q[0] = (R[2, 1] - R[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (R[0, 1] + R[1, 0]) / s
        q[3] = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q[0] = (R[0, 2] - R[2, 0]) / s
        q[1] = (R[0, 1] + R[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q[0] = (R[1, 0] - R[0, 1]) / s
        q[1] = (R[0, 2] + R[2, 0]) / s
        q[2] = (R[1, 2] + R[2, 1]) / s
        q[3] = 0.25 * s
    if q[0] < 0.0:
        q *= -1.0
    return q / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


@njit
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of two [w, x, y, z] quaternions (rotation b first, then a)."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@njit
def quat_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation vector phi (3,) [rad] -> unit quaternion of the rotation exp([phi]x)."""
    angle = np.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    q = np.empty(4)
    half = 0.5 * angle
    q[0] = np.cos(half)
    # sin(half)/angle, with its Taylor series near zero to avoid 0/0
    if angle < 1e-8:
        k = 0.5 - angle * angle / 48.0
    else:
        k = np.sin(half) / angle
    q[1] = k * phi[0]
    q[2] = k * phi[1]
    q[3] = k * phi[2]
    return q


@njit
def expm_so3(phi: np.ndarray) -> np.ndarray:
    """Rotation vector phi (3,) [rad] -> rotation matrix exp([phi]x) (Rodrigues' formula)."""
    return quat_to_rot(quat_exp(phi))


@njit
def rot_to_mrp(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> modified Rodrigues parameters with |sigma| <= 1 (shadow set chosen).

    ``sigma = q_vec / (1 + q_w)`` with the quaternion sign chosen so that ``q_w >= 0``, which is
    exactly the choice of the set with ``|sigma| <= 1``.
    """
    q = rot_to_quat(R)  # w >= 0
    return q[1:4] / (1.0 + q[0])


@njit
def mrp_to_rot(s: np.ndarray) -> np.ndarray:
    """Modified Rodrigues parameters (3,) -> rotation matrix."""
    s2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    q = np.empty(4)
    q[0] = (1.0 - s2) / (1.0 + s2)
    q[1:4] = 2.0 * s / (1.0 + s2)
    return quat_to_rot(q)


@njit
def mrp_G(s: np.ndarray) -> np.ndarray:
    """SPEC 4 kinematic matrix: ``sigma_dot = 0.5 * mrp_G(sigma) @ w`` for a *spatial* w.

    ``G(s) = (1 + s^T s)/2 I3 - [s]x + [s]x^2`` (erratum 2: the paper's printed form is wrong).
    """
    S = skew(s)
    s2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    return 0.5 * (1.0 + s2) * np.eye(3) - S + mm(S, S)


@njit
def rot_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about the z axis."""
    c = np.cos(angle)
    s = np.sin(angle)
    R = np.eye(3)
    R[0, 0] = c
    R[0, 1] = -s
    R[1, 0] = s
    R[1, 1] = c
    return R
