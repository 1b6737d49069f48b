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

from coopmanip_env._jit import njit, njit_inline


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
def cross_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out <- a x b`` for (3,) vectors (out must not alias a or b)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two (3,) vectors (allocation-light, numba friendly)."""
    out = np.empty(3)
    cross_into(a, b, out)
    return out


@njit
def mm_into(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
    """``C <- A @ B`` by loops, into a preallocated C (must not alias A or B)."""
    n, k = A.shape
    m = B.shape[1]
    for i in range(n):
        for j in range(m):
            C[i, j] = 0.0
        for l in range(k):
            a = A[i, l]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[l, j]


@njit
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Small dense product A @ B by loops (numba's ``@`` calls BLAS, slow for 3x3 and 6x6)."""
    C = np.empty((A.shape[0], B.shape[1]))
    mm_into(A, B, C)
    return C


@njit
def mv_into(A: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """``y <- A @ x`` by loops, into a preallocated y (must not alias x)."""
    n, k = A.shape
    for i in range(n):
        s = 0.0
        for l in range(k):
            s += A[i, l] * x[l]
        y[i] = s


@njit
def mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Small dense product A @ x by loops."""
    y = np.empty(A.shape[0])
    mv_into(A, x, y)
    return y


@njit
def mtv_into(A: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """``y <- A.T @ x`` by loops, into a preallocated y (must not alias x)."""
    n, k = A.shape
    for i in range(k):
        y[i] = 0.0
    for l in range(n):
        xl = x[l]
        for i in range(k):
            y[i] += A[l, i] * xl


@njit
def mtv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Small dense product A.T @ x by loops."""
    y = np.empty(A.shape[1])
    mtv_into(A, x, y)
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


#: Jacobi sweeps of :func:`eigh4_into` before it gives up (a 4x4 converges in ~4-6).
_JACOBI_SWEEPS = 50


@njit
def eigh4_inplace(M: np.ndarray, w: np.ndarray, V: np.ndarray, d: np.ndarray, want_vectors: bool) -> None:
    """:func:`eigh4_into` on a matrix that may be destroyed, with caller-provided scratch.

    ``M`` (4, 4): its upper triangle (diagonal included) is read and overwritten (the lower
    triangle is neither read nor written); ``d`` (8,): scratch; ``w``, ``V`` as in
    :func:`eigh4_into`. No allocation (the hot-path form).
    """
    for i in range(4):
        for j in range(4):
            V[i, j] = 1.0 if i == j else 0.0
    d0, d1, d2, d3 = M[0, 0], M[1, 1], M[2, 2], M[3, 3]
    # d[0:4]: the current diagonal, d[4:8]: the updates z accumulated over a sweep
    d[0], d[1], d[2], d[3] = d0, d1, d2, d3
    bsum0, bsum1, bsum2, bsum3 = d0, d1, d2, d3
    for sweep in range(_JACOBI_SWEEPS):
        off = abs(M[0, 1]) + abs(M[0, 2]) + abs(M[0, 3]) + abs(M[1, 2]) + abs(M[1, 3]) + abs(M[2, 3])
        if off == 0.0:
            break
        tresh = 0.2 * off / 16.0 if sweep < 3 else 0.0
        for k in range(4):
            d[4 + k] = 0.0
        for p in range(3):
            for q in range(p + 1, 4):
                apq = M[p, q]
                g = 100.0 * abs(apq)
                if sweep > 3 and abs(d[p]) + g == abs(d[p]) and abs(d[q]) + g == abs(d[q]):
                    M[p, q] = 0.0
                elif abs(apq) > tresh:
                    h = d[q] - d[p]
                    if abs(h) + g == abs(h):
                        t = apq / h
                    else:
                        theta = 0.5 * h / apq
                        t = 1.0 / (abs(theta) + np.sqrt(1.0 + theta * theta))
                        if theta < 0.0:
                            t = -t
                    c = 1.0 / np.sqrt(1.0 + t * t)
                    s = t * c
                    tau = s / (1.0 + c)
                    h = t * apq
                    d[4 + p] -= h
                    d[4 + q] += h
                    d[p] -= h
                    d[q] += h
                    M[p, q] = 0.0
                    for j in range(p):
                        g1 = M[j, p]
                        h1 = M[j, q]
                        M[j, p] = g1 - s * (h1 + g1 * tau)
                        M[j, q] = h1 + s * (g1 - h1 * tau)
                    for j in range(p + 1, q):
                        g1 = M[p, j]
                        h1 = M[j, q]
                        M[p, j] = g1 - s * (h1 + g1 * tau)
                        M[j, q] = h1 + s * (g1 - h1 * tau)
                    for j in range(q + 1, 4):
                        g1 = M[p, j]
                        h1 = M[q, j]
                        M[p, j] = g1 - s * (h1 + g1 * tau)
                        M[q, j] = h1 + s * (g1 - h1 * tau)
                    if want_vectors:
                        for j in range(4):
                            g1 = V[j, p]
                            h1 = V[j, q]
                            V[j, p] = g1 - s * (h1 + g1 * tau)
                            V[j, q] = h1 + s * (g1 - h1 * tau)
        bsum0 += d[4]
        bsum1 += d[5]
        bsum2 += d[6]
        bsum3 += d[7]
        d[0], d[1], d[2], d[3] = bsum0, bsum1, bsum2, bsum3
    # ascending order (insertion sort of 4, columns of V along)
    for i in range(4):
        w[i] = d[i]
    for i in range(1, 4):
        j = i
        while j > 0 and w[j - 1] > w[j]:
            w[j - 1], w[j] = w[j], w[j - 1]
            if want_vectors:
                for r in range(4):
                    V[r, j - 1], V[r, j] = V[r, j], V[r, j - 1]
            j -= 1


@njit
def eigh4_into(A: np.ndarray, w: np.ndarray, V: np.ndarray, want_vectors: bool) -> None:
    """Eigendecomposition of a symmetric 4x4 matrix (cyclic Jacobi).

    Reads the upper triangle of ``A`` (4, 4) (not modified); writes the eigenvalues in ascending
    order into ``w`` (4,) and, if ``want_vectors``, the orthonormal eigenvectors as the columns
    of ``V`` (4, 4), as ``np.linalg.eigh`` (``A V = V diag(w)``); V is scratch otherwise. Each
    rotation annihilates one off-diagonal entry (the stable form of Numerical Recipes
    ``jacobi``); the sweeps stop when the off-diagonal part is zero to working precision, where
    the eigenvalues are accurate to a few ulps of ``||A||`` (like LAPACK's). The work is done by
    :func:`eigh4_inplace` on a copy of the upper triangle.
    """
    M = np.empty((4, 4))
    for i in range(4):
        for j in range(i, 4):
            M[i, j] = A[i, j]
    eigh4_inplace(M, w, V, np.empty(8), want_vectors)


@njit
def eigh4(A: np.ndarray) -> tuple:
    """(w (4,), V (4, 4)) of a symmetric 4x4 matrix: :func:`eigh4_into`, as ``np.linalg.eigh``."""
    w = np.empty(4)
    V = np.empty((4, 4))
    eigh4_into(A, w, V, True)
    return w, V


@njit
def eigvalsh4(A: np.ndarray) -> np.ndarray:
    """Eigenvalues (4,) ascending of a symmetric 4x4 matrix (:func:`eigh4_into` without vectors)."""
    w = np.empty(4)
    eigh4_into(A, w, np.empty((4, 4)), False)
    return w


@njit
def gauss_solve_into(A: np.ndarray, B: np.ndarray) -> bool:
    """Solve ``A X = B`` in place for a small square A (n, n) and several right-hand sides B
    (n, m): partial pivoting, A is overwritten by its LU factors and B by X. No allocation.

    The elimination applied to B row by row is the forward substitution of an LU solve, so each
    column gets exactly the arithmetic of "factor, then solve" (the one LU of this module; one
    pass serves all m columns). Returns False (A, B partly overwritten) if A is singular (a
    zero pivot).
    """
    n = A.shape[0]
    m = B.shape[1]
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            for j in range(m):
                B[k, j], B[p, j] = B[p, j], B[k, j]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            f = A[i, k] * inv
            A[i, k] = f
            if f != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= f * A[k, j]
                for j in range(m):
                    B[i, j] -= f * B[k, j]
    # back substitution, row by row across all columns (the columns' dependency chains are
    # independent, so their divisions overlap; each column's arithmetic is unchanged)
    for i in range(n - 1, -1, -1):
        for c in range(m):
            s = B[i, c]
            for j in range(i + 1, n):
                s -= A[i, j] * B[j, c]
            B[i, c] = s / A[i, i]
    return True


@njit
def solve_small(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(A, b)`` for a small square A (n, n) and b (n,) by LU with partial
    pivoting (no LAPACK call); raises ``np.linalg.LinAlgError`` if A is singular."""
    n = A.shape[0]
    LU = A.copy()
    x = np.empty((n, 1))
    for i in range(n):
        x[i, 0] = b[i]
    if not gauss_solve_into(LU, x):
        raise np.linalg.LinAlgError("Matrix is singular.")
    return x[:, 0].copy()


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
def rot9(R: np.ndarray) -> tuple:
    """A (3, 3) matrix as a row-major 9-tuple."""
    return R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2]


@njit_inline
def mm9(A: tuple, B: tuple) -> tuple:
    """Product of two 3x3 matrices given as row-major 9-tuples (the order of :func:`mm`)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = A
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = B
    return (
        a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22,
        a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22,
        a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22,
    )


@njit_inline
def t9(A: tuple) -> tuple:
    """Transpose of a 3x3 matrix given as a row-major 9-tuple."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = A
    return a00, a10, a20, a01, a11, a21, a02, a12, a22


@njit_inline
def mrp9(R: tuple) -> tuple:
    """:func:`rot_to_mrp` of a rotation given as a row-major 9-tuple, as (s0, s1, s2)."""
    q0, q1, q2, q3 = rot9_to_quat4(R)  # w >= 0
    d = 1.0 + q0
    return q1 / d, q2 / d, q3 / d


@njit
def rot_to_quat4(R: np.ndarray) -> tuple:
    """Rotation matrix (3, 3) -> unit quaternion as a tuple (w, x, y, z) with w >= 0 (Shepperd's method)."""
    return rot9_to_quat4(rot9(R))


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
    return mrp9(rot9(R))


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


@njit
def mrp_G(s: np.ndarray) -> np.ndarray:
    """SPEC 4 kinematic matrix: ``sigma_dot = 0.5 * mrp_G(sigma) @ w`` for a *spatial* w.

    ``G(s) = (1 + s^T s)/2 I3 - [s]x + [s]x^2`` (erratum 2: the paper's printed form is wrong).
    """
    S = skew9(s[0], s[1], s[2])
    SS = mm9(S, S)
    s2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    k = 0.5 * (1.0 + s2)
    G = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            G[i, j] = ((k if i == j else k * 0.0) - S[3 * i + j]) + SS[3 * i + j]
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


# ----------------------------------------------------------------------------------------
# Scratch views for the allocation-free kernels
# ----------------------------------------------------------------------------------------
# In compiled code, for C-contiguous arrays, these build the view directly (data pointer,
# shape, strides) and give it no reference of its own (no meminfo). Why: numba's ``reshape``
# normalises the shape through a helper at run time, and every slice or row view is reference
# counted (an out-of-line NRT_incref / NRT_decref pair); a control step makes ~50 such views per
# agent, and these two costs were a third of the controller's time. The price is the contract:
# the range is **not checked** (the caller guarantees it; the kernels' scratch sizes are
# constants checked once by their entry points), and the view must not outlive its array (a
# scratch view inside one kernel call; never returned to Python nor stored). Other layouts, and
# plain Python (``NUMBA_DISABLE_JIT=1``), use ordinary slicing, with the same result.
def matrix_view(a: np.ndarray, offset: int, rows: int, cols: int) -> np.ndarray:
    """The (rows, cols) row-major view of ``a[offset : offset + rows * cols]`` (a 1-D array):
    ``a[offset : offset + rows * cols].reshape((rows, cols))`` (see the note above)."""
    return a[offset : offset + rows * cols].reshape((rows, cols))


def vector_view(a: np.ndarray, offset: int, n: int) -> np.ndarray:
    """``a[offset : offset + n]`` of a 1-D array (see the note above)."""
    return a[offset : offset + n]


def row_view(A: np.ndarray, i: int) -> np.ndarray:
    """Row ``A[i]`` (1-D) of a 2-D array, ``0 <= i < A.shape[0]`` (see the note above)."""
    return A[i]


def _register_views() -> None:
    from numba.core import cgutils, types
    from numba.extending import intrinsic, overload

    try:
        from numba.np.arrayobj import make_array, populate_array
    except ImportError:  # a numba that moved these internals: ordinary slicing (same results, slower)
        make_array = populate_array = None

    def _c_array(a, ndim):  # noqa: ANN001, ANN202
        return make_array is not None and isinstance(a, types.Array) and a.ndim == ndim and a.layout == "C"

    def _build(context, builder, aryty, ary_val, retty, off, shape, inner):  # noqa: ANN001, ANN202
        ary = make_array(aryty)(context, builder, ary_val)
        view = make_array(retty)(context, builder)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(aryty.dtype)))
        strides = [itemsize] if len(shape) == 1 else [builder.mul(inner, itemsize), itemsize]
        populate_array(view, data=builder.gep(ary.data, [off], inbounds=True), shape=cgutils.pack_array(builder, shape),
                       strides=cgutils.pack_array(builder, strides), itemsize=itemsize, meminfo=None, parent=None)
        return view._getvalue()

    @intrinsic
    def _matrix(typingctx, a, offset, rows, cols):  # noqa: ANN001, ARG001
        if not _c_array(a, 1):
            return None
        retty = types.Array(a.dtype, 2, "C")

        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            off, nr, nc = (context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], sig.args[1:]))
            return _build(context, builder, sig.args[0], args[0], retty, off, [nr, nc], nc)

        return retty(a, offset, rows, cols), codegen

    @intrinsic
    def _vector(typingctx, a, offset, n):  # noqa: ANN001, ARG001
        if not _c_array(a, 1):
            return None
        retty = types.Array(a.dtype, 1, "C")

        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            off, nn = (context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], sig.args[1:]))
            return _build(context, builder, sig.args[0], args[0], retty, off, [nn], None)

        return retty(a, offset, n), codegen

    @intrinsic
    def _row(typingctx, A, i):  # noqa: ANN001, ARG001
        if not _c_array(A, 2):
            return None
        retty = types.Array(A.dtype, 1, "C")

        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            ary = make_array(sig.args[0])(context, builder, args[0])
            ncols = cgutils.unpack_tuple(builder, ary.shape, 2)[1]
            ii = context.cast(builder, args[1], sig.args[1], types.intp)
            return _build(context, builder, sig.args[0], args[0], retty, builder.mul(ii, ncols), [ncols], None)

        return retty(A, i), codegen

    @overload(matrix_view, inline="always")
    def _matrix_view_ol(a, offset, rows, cols):  # noqa: ANN001, ANN202, ARG001
        if _c_array(a, 1):
            return lambda a, offset, rows, cols: _matrix(a, offset, rows, cols)
        return lambda a, offset, rows, cols: a[offset : offset + rows * cols].reshape((rows, cols))

    @overload(vector_view, inline="always")
    def _vector_view_ol(a, offset, n):  # noqa: ANN001, ANN202, ARG001
        if _c_array(a, 1):
            return lambda a, offset, n: _vector(a, offset, n)
        return lambda a, offset, n: a[offset : offset + n]

    @overload(row_view, inline="always")
    def _row_view_ol(A, i):  # noqa: ANN001, ANN202, ARG001
        if _c_array(A, 2):
            return lambda A, i: _row(A, i)
        return lambda A, i: A[i]


_register_views()
