"""Rotations (compiled): unit quaternions, the exponential map and MRPs.

Conventions
-----------
- Quaternions are scalar first, ``q = [w, x, y, z]``, unit norm, and ``quat_to_rot(q)`` is
  the rotation P -> I (it maps body coordinates to inertial coordinates).
- ``skew(a) @ b == np.cross(a, b)``.
- Modified Rodrigues parameters ``sigma = e tan(phi / 4)``; the shadow set is chosen so that
  ``|sigma| <= 1`` (docs/mathematics.md#42-modified-rodrigues-parameters).
"""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.jit import njit, njit_inline
from coopmanip_env.compiled.linalg import mat3_mul, mat3_transpose, mat3_tuple


@njit_inline
def quat_to_rot9(q0: float, q1: float, q2: float, q3: float) -> tuple:
    """:func:`quat_to_rot` of [q0, q1, q2, q3] as a row-major 9-tuple (the quaternion is normalised first)."""
    n = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    w, x, y, z = q0 / n, q1 / n, q2 / n, q3 / n
    return (
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
        2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y),
    )


@njit
def quat_to_rot_into(q0: float, q1: float, q2: float, q3: float, R: np.ndarray) -> None:
    """``R <- quat_to_rot([q0, q1, q2, q3])`` (3, 3), preallocated; the quaternion is normalised first."""
    R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2] = quat_to_rot9(q0, q1, q2, q3)


@njit
def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] -> rotation matrix (3, 3). The input is normalised first."""
    R = np.empty((3, 3))
    quat_to_rot_into(q[0], q[1], q[2], q[3], R)
    return R


@njit_inline
def rot9_to_quat4(R: tuple) -> tuple:
    """Rotation matrix as a row-major 9-tuple -> unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method)."""
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = R
    tr = R00 + R11 + R22
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q0 = 0.25 * s
        q1 = (R21 - R12) / s
        q2 = (R02 - R20) / s
        q3 = (R10 - R01) / s
    elif R00 > R11 and R00 > R22:
        s = 2.0 * np.sqrt(1.0 + R00 - R11 - R22)
        q0 = (R21 - R12) / s
        q1 = 0.25 * s
        q2 = (R01 + R10) / s
        q3 = (R02 + R20) / s
    elif R11 > R22:
        s = 2.0 * np.sqrt(1.0 + R11 - R00 - R22)
        q0 = (R02 - R20) / s
        q1 = (R01 + R10) / s
        q2 = 0.25 * s
        q3 = (R12 + R21) / s
    else:
        s = 2.0 * np.sqrt(1.0 + R22 - R00 - R11)
        q0 = (R10 - R01) / s
        q1 = (R02 + R20) / s
        q2 = (R12 + R21) / s
        q3 = 0.25 * s
    if q0 < 0.0:
        q0 *= -1.0
        q1 *= -1.0
        q2 *= -1.0
        q3 *= -1.0
    n = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 / n, q1 / n, q2 / n, q3 / n


@njit_inline
def skew9(a0: float, a1: float, a2: float) -> tuple:
    """:func:`skew` of (a0, a1, a2) as a row-major 9-tuple."""
    return 0.0, -a2, a1, a2, 0.0, -a0, -a1, a0, 0.0


@njit_inline
def mrp9(R: tuple) -> tuple:
    """:func:`rot_to_mrp` of a rotation given as a row-major 9-tuple, as (s0, s1, s2)."""
    q0, q1, q2, q3 = rot9_to_quat4(R)  # w >= 0
    d = 1.0 + q0
    return q1 / d, q2 / d, q3 / d


@njit
def rot_to_quat4(R: np.ndarray) -> tuple:
    """Rotation matrix (3, 3) -> unit quaternion as a tuple (w, x, y, z) with w >= 0 (Shepperd's method)."""
    return rot9_to_quat4(mat3_tuple(R))


@njit
def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> unit quaternion [w, x, y, z] with w >= 0 (Shepperd's method)."""
    q = np.empty(4)
    q[0], q[1], q[2], q[3] = rot_to_quat4(R)
    return q


@njit
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of two [w, x, y, z] quaternions (rotation b first, then a)."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@njit_inline
def quat_exp4(phi0: float, phi1: float, phi2: float) -> tuple:
    """Rotation vector (phi0, phi1, phi2) [rad] -> unit quaternion (w, x, y, z) of exp([phi]x)."""
    angle = np.sqrt(phi0 * phi0 + phi1 * phi1 + phi2 * phi2)
    half = 0.5 * angle
    # sin(half)/angle, with its Taylor series near zero to avoid 0/0
    if angle < 1e-8:
        k = 0.5 - angle * angle / 48.0
    else:
        k = np.sin(half) / angle
    return np.cos(half), k * phi0, k * phi1, k * phi2


@njit
def quat_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation vector phi (3,) [rad] -> unit quaternion of the rotation exp([phi]x)."""
    q = np.empty(4)
    q[0], q[1], q[2], q[3] = quat_exp4(phi[0], phi[1], phi[2])
    return q


@njit
def expm_so3_into(phi0: float, phi1: float, phi2: float, R: np.ndarray) -> None:
    """``R <- expm_so3([phi0, phi1, phi2])`` (3, 3), preallocated."""
    q0, q1, q2, q3 = quat_exp4(phi0, phi1, phi2)
    quat_to_rot_into(q0, q1, q2, q3, R)


@njit
def expm_so3(phi: np.ndarray) -> np.ndarray:
    """Rotation vector phi (3,) [rad] -> rotation matrix exp([phi]x) (Rodrigues' formula)."""
    R = np.empty((3, 3))
    expm_so3_into(phi[0], phi[1], phi[2], R)
    return R


@njit
def rot_to_mrp3(R: np.ndarray) -> tuple:
    """:func:`rot_to_mrp` as a tuple (s0, s1, s2)."""
    return mrp9(mat3_tuple(R))


@njit
def rot_to_mrp(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> modified Rodrigues parameters with |sigma| <= 1 (shadow set chosen).

    ``sigma = q_vec / (1 + q_w)`` with the quaternion sign chosen so that ``q_w >= 0``, which is
    exactly the choice of the set with ``|sigma| <= 1``.
    """
    s = np.empty(3)
    s[0], s[1], s[2] = rot_to_mrp3(R)
    return s


@njit
def mrp_to_rot(s: np.ndarray) -> np.ndarray:
    """Modified Rodrigues parameters (3,) -> rotation matrix."""
    s2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    q = np.empty(4)
    q[0] = (1.0 - s2) / (1.0 + s2)
    q[1:4] = 2.0 * s / (1.0 + s2)
    return quat_to_rot(q)


@njit_inline
def rotation_error9(R: tuple, R_ref: tuple) -> tuple:
    """The attitude error ``R~ = R R_ref^T`` of docs/mathematics.md section 4.1 (row-major 9-tuples)."""
    return mat3_mul(R, mat3_transpose(R_ref))


@njit_inline
def mrp_G9(s0: float, s1: float, s2: float) -> tuple:
    """:func:`mrp_G` of (s0, s1, s2) as a row-major 9-tuple (no allocation; the one definition of G)."""
    S = skew9(s0, s1, s2)
    SS = mat3_mul(S, S)
    k = 0.5 * (1.0 + (s0 * s0 + s1 * s1 + s2 * s2))
    z = k * 0.0  # the off-diagonal entries of k I3 (0, or NaN with k)
    return (
        (k - S[0]) + SS[0], (z - S[1]) + SS[1], (z - S[2]) + SS[2],
        (z - S[3]) + SS[3], (k - S[4]) + SS[4], (z - S[5]) + SS[5],
        (z - S[6]) + SS[6], (z - S[7]) + SS[7], (k - S[8]) + SS[8],
    )


@njit
def mrp_G(s: np.ndarray) -> np.ndarray:
    """MRP kinematic matrix (docs/mathematics.md section 4.2): ``sigma_dot = 0.5 * mrp_G(sigma) @ w`` for a *spatial* w.

    ``G(s) = (1 + s^T s)/2 I3 - [s]x + [s]x^2`` (docs/errata.md, erratum 2: the paper's printed form is wrong).
    """
    g = mrp_G9(s[0], s[1], s[2])
    G = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            G[i, j] = g[3 * i + j]
    return G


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
