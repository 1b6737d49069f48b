"""Adaptation machinery shared by the indirect (SPEC 5) and direct (SPEC 6) adaptive controllers.

Everything on the hot path is compiled with :data:`coopmanip_env.compiled.jit.njit`; the compiled
function is the implementation (tests check it against first principles). Arrays are float64.

Inertial parameters (SPEC 1): ``theta = [m, h_x, h_y, h_z, I_xx, I_yy, I_zz, I_xy, I_yz, I_zx]``
with the pseudo-inertia ``J(theta)`` (4, 4), linear in theta, ``E_a = dJ/dtheta_a``.

Natural adaptation (SPEC 5, "Natural adaptation, kept physically consistent")
----------------------------------------------------------------------------
* ``B(c)`` (:func:`B_matrix`) is the symmetric 4x4 matrix with ``tr(B(c) J(d)) = c . d``.
* The metric ``g(theta)`` is the Hessian of ``psi = -log det J``,
  ``g_ab = tr(J^-1 E_a J^-1 E_b)``. Since ``(g d)_a = tr(E_a J^-1 J(d) J^-1)`` and the E_a span
  the symmetric 4x4 matrices, ``g d = c  <=>  J^-1 J(d) J^-1 = B(c)``, i.e.
  ``J(g^-1 c) = J B(c) J``: :func:`natural_velocity` needs no 10x10 matrix.
* Along ``theta_dot = gamma g^-1 b``: ``d/dt J^-1 = -J^-1 J(theta_dot) J^-1 = -gamma B(b)``.
* :func:`spd_geodesic_step` moves along the SPD geodesic with tangent ``S = J(theta_dot)``; its
  first-order term is the Euler step and ``J_next`` is positive definite for any ``dt``.
* :func:`bregman_divergence` is ``D(theta_hat || theta) = log(det J(theta_hat)/det J(theta)) +
  tr(J(theta_hat)^-1 J(theta)) - 4`` (SPEC's corrected sign). The estimate ``theta_hat`` is the
  *base point* (the matrix that is inverted): ``D = psi(theta) - psi(theta_hat) -
  grad psi(theta_hat) . (theta - theta_hat)``, so ``dD/dtheta_hat = g(theta_hat)(theta_hat - theta)``
  and along the natural law ``d/dt D = gamma b . (theta_hat - theta)``.

Smooth projection (SPEC 5, "Smooth projection", Krstic-Kanellakopoulos-Kokotovic)
--------------------------------------------------------------------------------
Box ``lo <= q <= hi`` with a boundary layer ``eps`` given as an **absolute, per-coordinate**
vector (same units as q, ``eps > 0``). Constraint k is ``P_k(q) = q_k - hi_k <= 0`` (upper) or
``P_k(q) = lo_k - q_k <= 0`` (lower), ``grad P_k = +-e_k``, and ``c_k = min(1, P_k / eps_k)``.
The operator acts on the adaptation *velocity* ``v = Gamma * (raw gradient)`` (as in KKK,
Appendix E): if ``P_k > 0`` and ``grad P_k . v > 0`` (outward)

    v <- v - c_k Gamma grad P_k grad P_k^T v / (grad P_k^T Gamma grad P_k)
       = v - c_k v_k (Gamma e_k) / (Gamma e_k)_k           (the sign of grad P_k cancels)

* Diagonal gain (lambda, rho, r estimates): ``Gamma e_k / Gamma_kk = e_k``, so
  ``v_k <- (1 - c_k) v_k``, per coordinate and independent of the gain (:func:`project_box_diag`).
* Inertial parameters, ``Gamma = gamma g(theta)^-1``: ``Gamma e_k / (Gamma e_k)_k = w_k / (w_k)_k``
  with ``w_k = g^-1 e_k`` from the closed form ``J(w_k) = J B(e_k) J``; gamma cancels
  (:func:`project_theta`, input is the natural velocity ``gamma g^-1 b``).

Properties (continuous time, true parameters inside the box): with ``theta_tilde = q - q_true``,
each correction changes ``theta_tilde^T Gamma^-1 v`` by ``-c_k v_k theta_tilde_k / (Gamma e_k)_k
<= 0`` (``v_k`` and ``theta_tilde_k`` have the same sign on a violated constraint), so the
Lyapunov derivative is never made worse (for theta, ``Gamma^-1 = g(theta_hat)/gamma`` and
``d/dt [D(theta_hat || theta)/gamma] = theta_hat_dot^T Gamma^-1 theta_tilde``, so this is exactly
the term the projection adds to the derivative of the V_p term); the projection is the
identity inside the box and for inward motion, and is locally Lipschitz in (q, v) (``c_k``
goes from 0 on the box to 1 on the outer edge of the layer, where the outward component
``v_k`` is removed entirely).

For the theta box the constraints are treated **sequentially in index order** (m, h, I); each
correction is evaluated on the current, partially projected velocity, so every one of them
satisfies the Lyapunov inequality and therefore so does the composition. Because the
correction along ``g^-1 e_k`` also changes the other coordinates, when *several* constraints
are active a later correction can re-introduce a (small) outward component on an earlier one:
the sequential formula alone does not make the enlarged box exactly invariant. That, and the
finite time step, are what the discrete safeguards are for.

Discrete time
-------------
The continuous-time operator only guarantees invariance of the enlarged box as ``dt -> 0``.
Even with the outward component removed at the outer edge, a geodesic step still moves the
held coordinate outward at second order (the geodesic is curved in theta coordinates), so a
plain "project + geodesic step" creeps out of the enlarged box by O(dt^2) per step while a
constraint is held. The discrete steps make every estimate stay inside the enlarged box for
any ``dt``:

* :func:`box_step_diag`: Euler step + clip to ``[lo - eps, hi + eps]`` (for a diagonal gain,
  clipping *is* the metric projection onto the face).
* :func:`theta_step`: geodesic step; a small overshoot is moved back onto the violated faces
  along the metric directions ``g^-1 e_k`` (the same directions as the continuous projection;
  for a single face this does not increase the Lyapunov term, to first order); a large one
  (absurd dt or an unprojected velocity) makes it shorten the step by bisection on the step
  length (at worst the estimate is frozen for that step). Every result is checked: inside the
  enlarged box and J numerically positive definite. The exact criterion (``_well_conditioned``)
  is ``tr J > 0`` and ``J - MIN_REL_EIG tr(J) I4`` positive definite (all LDL^T pivots > 0),
  i.e. ``lambda_min(J) > MIN_REL_EIG * tr(J)``; since ``lambda_max <= tr J <= 4 lambda_max``
  it lies between ``lambda_min > MIN_REL_EIG * lambda_max`` (implied) and
  ``lambda_min > 4 MIN_REL_EIG * lambda_max`` (sufficient), and costs one 4x4 factorisation
  instead of an eigenvalue solve. theta is never clipped coordinate-wise (that can break
  positive definiteness).

Speed: every kernel has an allocation-free form ``_name_ws(..., out, work)`` writing into
caller-provided arrays (``*_WORK`` scratch sizes below); the public function allocates its
output and scratch and calls it, so both are the same code. The controllers' team steps pass
one scratch buffer for the whole team. Scratch matrices and vectors are
:func:`coopmanip_env.so3.matrix_view` / ``vector_view`` views (no reshape, no reference
counting; their ranges are the ``*_WORK`` sizes, not checked at run time).

These safeguards act only at the discrete level; their effect on the Lyapunov function is
O(overshoot), not exactly sign-definite when several faces are corrected at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopmanip_env.compiled.dynamics import (
    PSEUDO_INERTIA_BASIS,
    pseudo_inertia,
    pseudo_inertia_into,
    theta_from_pseudo_inertia,
    theta_from_pseudo_inertia_into,
)
from coopmanip_env.compiled.jit import njit, njit_inline
from coopmanip_env.compiled.linalg import eigh4_inplace, mm, mm_into
from coopmanip_env.compiled.views import matrix_view, vector_view

# The three constants below are compile-time constants of the kernels. They are deliberately not
# default arguments: numba dispatches calls that omit default arguments through a slow Python
# path (~0.1-0.2 ms per call instead of ~10 us; numba issue #6173).

#: Largest |log| of an eigenvalue of ``J^-1/2 J_next J^-1/2`` one geodesic step may produce
#: (a factor e^10 ~ 2.2e4 per step). Only a floating-point safeguard against exp overflow and
#: underflow for absurd ``dt * velocity``; inactive for any sensible step.
MAX_LOG_STEP = 10.0
#: Number of bisection iterations of :func:`theta_step` (smallest nonzero step dt / 2^24).
N_BISECT = 24
#: Relative eigenvalue floor of J after :func:`theta_step` (and of the direct controller's
#: checks): accepted iff ``lambda_min(J) > MIN_REL_EIG * tr(J)`` (tested by a factorisation, see
#: the module docstring; within a factor 4 of ``lambda_min / lambda_max > MIN_REL_EIG``). Keeps
#: J numerically positive definite, far below any physical object's ratio.
MIN_REL_EIG = 1e-10

__all__ = [
    "MAX_LOG_STEP",
    "MIN_REL_EIG",
    "N_BISECT",
    "B_matrix",
    "ParameterBox",
    "box_step_diag",
    "bregman_divergence",
    "metric",
    "natural_velocity",
    "project_box_diag",
    "project_theta",
    "spd_geodesic_step",
    "theta_step",
]


# ----------------------------------------------------------------------------------------
# Natural gradient
# ----------------------------------------------------------------------------------------
@njit_inline
def B_matrix_into(c: np.ndarray, B: np.ndarray) -> None:
    """``B (4, 4) <- B_matrix(c)``, preallocated (no allocation, no shape check)."""
    B[0, 0] = c[5] + c[6]
    B[1, 1] = c[4] + c[6]
    B[2, 2] = c[4] + c[5]
    B[3, 3] = c[0]
    B[0, 1] = B[1, 0] = -0.5 * c[7]
    B[1, 2] = B[2, 1] = -0.5 * c[8]
    B[0, 2] = B[2, 0] = -0.5 * c[9]
    for k in range(3):
        B[k, 3] = B[3, k] = 0.5 * c[1 + k]


@njit
def B_matrix(c: np.ndarray) -> np.ndarray:
    """B(c) (4, 4), symmetric, with ``tr(B(c) J(d)) = c . d`` for every d (SPEC 6 closed form).

    ``c`` (10,) in theta order ``[c_m, c_hx, c_hy, c_hz, c_xx, c_yy, c_zz, c_xy, c_yz, c_zx]``.
    """
    if c.shape[0] != 10:
        raise ValueError("B_matrix: c must have shape (10,)")
    B = np.empty((4, 4))
    B_matrix_into(c, B)
    return B


@njit
def _jbj(J: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``J B J`` (4, 4) by loops (numba's ``@`` calls BLAS, whose overhead dwarfs a 4x4 product)."""
    return mm(mm(J, B), J)


#: Scratch sizes (float64 entries) of the allocation-free forms ``*_ws(..., work)`` below: the
#: public functions allocate one such buffer per call, the controllers' team steps pass one
#: buffer for the whole team (``work`` needs at least this many entries; nothing is kept in it
#: between calls).
NATURAL_VELOCITY_WORK = 64
PROJECT_THETA_WORK = 84
GEODESIC_FACTORS_WORK = 32 + 36
GEODESIC_EVAL_WORK = 20
SPD_GEODESIC_STEP_WORK = 52 + 48
THETA_STEP_WORK = 62 + 48


@njit_inline
def _m4(work: np.ndarray, k: int) -> np.ndarray:
    """The (4, 4) view of work[k : k + 16] (:func:`coopmanip_env.so3.matrix_view`: not range
    checked, the ``*_WORK`` sizes guarantee it)."""
    return matrix_view(work, k, 4, 4)


@njit
def _natural_velocity_ws(theta: np.ndarray, c: np.ndarray, gamma: float, out: np.ndarray, work: np.ndarray) -> None:
    """``out (10,) <- natural_velocity(theta, c, gamma)``; work: :data:`NATURAL_VELOCITY_WORK`."""
    J, B, JB, JBJ = _m4(work, 0), _m4(work, 16), _m4(work, 32), _m4(work, 48)
    pseudo_inertia_into(theta, J)
    B_matrix_into(c, B)
    mm_into(J, B, JB)
    mm_into(JB, J, JBJ)
    for i in range(4):
        for j in range(4):
            JBJ[i, j] = gamma * JBJ[i, j]
    theta_from_pseudo_inertia_into(JBJ, out)


@njit
def natural_velocity(theta: np.ndarray, c: np.ndarray, gamma: float) -> np.ndarray:
    """``gamma * g(theta)^-1 c`` (10,) through ``J(g^-1 c) = J B(c) J`` (no 10x10 matrix).

    ``theta`` (10,) with J(theta) positive definite (not checked here), ``c`` (10,).
    """
    if theta.shape[0] != 10 or c.shape[0] != 10:
        raise ValueError("natural_velocity: theta and c must have shape (10,)")
    out = np.empty(10)
    _natural_velocity_ws(theta, c, gamma, out, np.empty(NATURAL_VELOCITY_WORK))
    return out


@njit
def metric(theta: np.ndarray) -> np.ndarray:
    """g(theta) (10, 10), ``g_ab = tr(J^-1 E_a J^-1 E_b)`` = Hessian of ``-log det J``.

    Reference for tests only (never needed on the hot path, see :func:`natural_velocity`).
    """
    Ji = np.linalg.inv(pseudo_inertia(theta))
    A = np.empty((10, 4, 4))
    for a in range(10):
        A[a] = Ji @ np.ascontiguousarray(PSEUDO_INERTIA_BASIS[a])
    g = np.empty((10, 10))
    for a in range(10):
        for b in range(10):
            g[a, b] = np.trace(A[a] @ A[b])
    return g


# ----------------------------------------------------------------------------------------
# SPD geodesic step
# ----------------------------------------------------------------------------------------
@njit
def _geodesic_prep_ws(theta: np.ndarray, theta_dot: np.ndarray, L: np.ndarray, M: np.ndarray, work: np.ndarray) -> float:
    """The geodesic ``J(s) = L expm(s M) L^T`` through J(theta) with tangent S = J(theta_dot):
    the Cholesky factor ``J = L L^T`` into L (4, 4) (lower triangular, upper part zero) and the
    symmetric ``M = L^-1 S L^-T`` into M (4, 4). Returns ``||M||_F``. work: 36 entries.
    Raises ValueError if J(theta) is not PD.

    Any factor ``J = L L^T`` gives the same curve as ``J^1/2 expm(s J^-1/2 S J^-1/2) J^1/2``
    (M is similar to ``J^-1/2 S J^-1/2``), so no eigendecomposition of J is needed.
    """
    J, S = _m4(work, 0), _m4(work, 16)
    inv = vector_view(work, 32, 4)  # 1 / L_jj
    pseudo_inertia_into(theta, J)
    for i in range(4):
        for j in range(4):
            L[i, j] = 0.0
    for j in range(4):
        dj = J[j, j]
        for k in range(j):
            dj -= L[j, k] * L[j, k]
        if not dj > 0.0:
            raise ValueError("spd_geodesic_step: J(theta) is not positive definite")
        ljj = np.sqrt(dj)
        L[j, j] = ljj
        inv[j] = 1.0 / ljj  # one division per pivot; the substitutions below multiply
        for i in range(j + 1, 4):
            acc = J[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc * inv[j]
    pseudo_inertia_into(theta_dot, S)
    Y = J  # J is no longer needed: Y = L^-1 S (forward substitution, column by column)
    for c in range(4):
        for i in range(4):
            acc = S[i, c]
            for k in range(i):
                acc -= L[i, k] * Y[k, c]
            Y[i, c] = acc * inv[i]
    for c in range(4):  # M = L^-1 S L^-T = L^-1 Y^T (S symmetric): column c from row c of Y
        for i in range(4):
            acc = Y[c, i]
            for k in range(i):
                acc -= L[i, k] * M[k, c]
            M[i, c] = acc * inv[i]
    fro = 0.0
    for i in range(4):
        fro += M[i, i] * M[i, i]
        for j in range(i + 1, 4):
            a = 0.5 * (M[i, j] + M[j, i])
            M[i, j] = a
            M[j, i] = a
            fro += 2.0 * a * a
    return np.sqrt(fro)


@njit
def _geodesic_eig_ws(L: np.ndarray, M: np.ndarray, F: np.ndarray, mu: np.ndarray, work: np.ndarray) -> None:
    """Eigen-factors of the geodesic of :func:`_geodesic_prep_ws`: with ``M = U diag(mu) U^T``
    (:func:`coopmanip_env.so3.eigh4_inplace`, M destroyed), ``J(s) = F diag(exp(s mu)) F^T``,
    ``F = L U``; mu are the eigenvalues of ``J^-1/2 S J^-1/2``. work: 24 entries."""
    U = _m4(work, 0)
    eigh4_inplace(M, mu, U, vector_view(work, 16, 8), True)
    for i in range(4):  # F = L U (L lower triangular)
        for j in range(4):
            acc = 0.0
            for k in range(i + 1):
                acc += L[i, k] * U[k, j]
            F[i, j] = acc


@njit
def _geodesic_factors_ws(theta: np.ndarray, theta_dot: np.ndarray, F: np.ndarray, mu: np.ndarray, work: np.ndarray) -> None:
    """(F (4, 4), mu (4,)) with ``J(s) = F diag(exp(s mu)) F^T`` along the geodesic through
    J(theta) with tangent J(theta_dot) (:func:`_geodesic_prep_ws` then
    :func:`_geodesic_eig_ws`). work: :data:`GEODESIC_FACTORS_WORK`."""
    L, M = _m4(work, 0), _m4(work, 16)
    _geodesic_prep_ws(theta, theta_dot, L, M, vector_view(work, 32, work.shape[0] - 32))
    _geodesic_eig_ws(L, M, F, mu, vector_view(work, 32, work.shape[0] - 32))


@njit
def _geodesic_factors(theta: np.ndarray, theta_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F (4, 4), mu (4,)) of :func:`_geodesic_factors_ws` (allocating form, for tests and profiling)."""
    F = np.empty((4, 4))
    mu = np.empty(4)
    _geodesic_factors_ws(theta, theta_dot, F, mu, np.empty(GEODESIC_FACTORS_WORK))
    return F, mu


@njit
def _geodesic_eval_ws(F: np.ndarray, mu: np.ndarray, s: float, max_log_step: float, out: np.ndarray, work: np.ndarray) -> None:
    """``out (10,) <-`` theta of ``F diag(exp(s' mu)) F^T``, s' = s shortened so that
    ``s' max|mu| <= max_log_step``; work: :data:`GEODESIC_EVAL_WORK`."""
    mmax = abs(mu[0])  # max |mu|, NaN if any is NaN (as np.max)
    for k in range(1, 4):
        a = abs(mu[k])
        if a > mmax or a != a:
            mmax = a
            if a != a:
                break
    if abs(s) * mmax > max_log_step:
        s = np.copysign(max_log_step / mmax, s)
    J = _m4(work, 0)
    e = vector_view(work, 16, 4)
    hs = 0.5 * s
    for k in range(4):  # G = F diag(e): column k scaled by exp(s mu_k / 2)
        e[k] = np.exp(hs * mu[k])
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(4):
                acc += (F[i, k] * e[k]) * (F[j, k] * e[k])
            J[i, j] = acc
    theta_from_pseudo_inertia_into(J, out)


@njit
def _geodesic_eval(F: np.ndarray, mu: np.ndarray, s: float, max_log_step: float) -> np.ndarray:
    """theta (10,) of :func:`_geodesic_eval_ws` (allocating form, for tests and profiling)."""
    out = np.empty(10)
    _geodesic_eval_ws(F, mu, s, max_log_step, out, np.empty(GEODESIC_EVAL_WORK))
    return out


#: Largest ``|s| ||M||_F`` for which :func:`_geodesic_series_ws` evaluates the geodesic point
#: (then ``|s| max|mu| <= 1/2``, far from :data:`MAX_LOG_STEP`); longer steps use the
#: eigendecomposition.
SERIES_MAX_NORM = 0.5
#: Truncation tolerance of the series (relative to ``||expm(s M)|| >= e^-1/2``, below the
#: float64 rounding unit 2^-53 including the tail's geometric factor).
_SERIES_TOL = 2.0**-58


@njit
def _geodesic_series_ws(theta: np.ndarray, L: np.ndarray, M: np.ndarray, s: float, norm_m: float, out: np.ndarray,
                        work: np.ndarray) -> None:
    """``out (10,) <-`` theta of ``J(s) = L expm(s M) L^T`` for ``|s| ||M||_F <= SERIES_MAX_NORM``
    (L, M, ``norm_m = ||M||_F`` from :func:`_geodesic_prep_ws`; out may alias theta).

    ``expm(A) - I = A (I + A/2 (I + A/3 (... (I + A/K))))`` (Horner form of the Taylor series),
    A = s M, with the smallest degree K whose remainder bound ``a^(K+1)/(K+1)!`` (a = |s| ||M||_F
    >= ||A||_2) is below 2^-58: the series is exact to rounding (K = 5 for a = 1e-3, at most 15).
    Then ``theta(s) = theta + theta_of(L (expm(A) - I) L^T)`` (``theta_of`` is linear), so a short
    step is accurate relative to its own size. Same curve and, to rounding, same point as the
    eigen-factor form :func:`_geodesic_eval_ws`, at a fraction of the cost (no iterative
    eigensolver). work: 48 entries.
    """
    a = abs(s) * norm_m
    K = 1
    term = a
    while K < 30:
        term = term * a / (K + 1)  # a^(K+1) / (K+1)!
        if term <= _SERIES_TOL:
            break
        K += 1
    P, Q, T = _m4(work, 0), _m4(work, 16), _m4(work, 32)
    # P <- I + A/K, then P <- I + (A P)/k for k = K-1 .. 2, then Q = A P = expm(A) - I. Every
    # iterate is a polynomial in the symmetric M, hence symmetric: only the upper triangle is
    # computed (and mirrored), which also keeps the result exactly symmetric.
    c = s / K
    for i in range(4):
        for j in range(i, 4):
            P[i, j] = P[j, i] = M[i, j] * c + (1.0 if i == j else 0.0)
    for k in range(K - 1, 0, -1):
        c = s / k
        for i in range(4):
            for j in range(i, 4):
                Q[i, j] = Q[j, i] = (M[i, 0] * P[0, j] + M[i, 1] * P[1, j] + M[i, 2] * P[2, j] + M[i, 3] * P[3, j]) * c
        if k == 1:
            break
        for i in range(4):
            for j in range(i, 4):
                P[i, j] = P[j, i] = Q[i, j] + (1.0 if i == j else 0.0)
    if K == 1:
        for i in range(4):
            for j in range(4):
                Q[i, j] = s * M[i, j]
    # T = L Q (L lower triangular), then P = T L^T = L (expm(A) - I) L^T (symmetric: upper
    # triangle, mirrored)
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(i + 1):
                acc += L[i, k] * Q[k, j]
            T[i, j] = acc
    for i in range(4):
        for j in range(i, 4):
            acc = 0.0
            for k in range(j + 1):
                acc += T[i, k] * L[j, k]
            P[i, j] = P[j, i] = acc
    d = vector_view(work, 32, 10)  # T is no longer needed
    theta_from_pseudo_inertia_into(P, d)
    for k in range(10):
        out[k] = theta[k] + d[k]


@njit
def _spd_geodesic_step_ws(theta: np.ndarray, theta_dot: np.ndarray, dt: float, out: np.ndarray, work: np.ndarray) -> None:
    """``out (10,) <- spd_geodesic_step(theta, theta_dot, dt)`` (out may alias theta);
    work: :data:`SPD_GEODESIC_STEP_WORK`."""
    L, M, F = _m4(work, 0), _m4(work, 16), _m4(work, 32)
    mu = vector_view(work, 48, 4)
    rest = vector_view(work, 52, work.shape[0] - 52)
    norm_m = _geodesic_prep_ws(theta, theta_dot, L, M, rest)
    if abs(dt) * norm_m <= SERIES_MAX_NORM:
        _geodesic_series_ws(theta, L, M, dt, norm_m, out, rest)
    else:
        _geodesic_eig_ws(L, M, F, mu, rest)
        _geodesic_eval_ws(F, mu, dt, MAX_LOG_STEP, out, rest)


@njit
def spd_geodesic_step(theta: np.ndarray, theta_dot: np.ndarray, dt: float) -> np.ndarray:
    """theta (10,) of ``J_next = J^1/2 expm(dt J^-1/2 S J^-1/2) J^1/2``, ``S = J(theta_dot)``.

    ``theta`` (10,) with J(theta) positive definite (ValueError otherwise), ``theta_dot`` (10,),
    ``dt`` any sign (a negative dt walks the geodesic backwards).
    ``J_next = J + dt S + O(dt^2)`` (first order = Euler step) and is positive definite for any dt.
    Floating-point safeguard: if ``dt * max|eig(J^-1/2 S J^-1/2)|`` exceeds
    :data:`MAX_LOG_STEP` the step is taken along the same geodesic but shortened to that length
    (keeps exp finite and the eigenvalues of ``J^-1/2 J_next J^-1/2`` within ``e^+-MAX_LOG_STEP``);
    for any sensible dt this is inactive and the step is exact.
    Evaluation: the Taylor series of ``expm`` (exact to rounding) when
    ``|dt| ||J^-1/2 S J^-1/2||_F <= SERIES_MAX_NORM``, else the eigendecomposition.
    """
    if theta.shape[0] != 10 or theta_dot.shape[0] != 10:
        raise ValueError("spd_geodesic_step: theta and theta_dot must have shape (10,)")
    out = np.empty(10)
    _spd_geodesic_step_ws(theta, theta_dot, dt, out, np.empty(SPD_GEODESIC_STEP_WORK))
    return out


# ----------------------------------------------------------------------------------------
# Bregman divergence (the V_p term of the Lyapunov function)
# ----------------------------------------------------------------------------------------
@njit
def bregman_divergence(theta_hat: np.ndarray, theta: np.ndarray) -> float:
    """``D(theta_hat || theta) = log(det J(theta_hat)/det J(theta)) + tr(J(theta_hat)^-1 J(theta)) - 4``.

    ``theta_hat`` (10,) is the base point (the estimate), ``theta`` (10,) the other argument.
    The direct controller's ``D(alpha_i theta || theta^_i)`` (SPEC 6) is, in this convention,
    ``bregman_divergence(theta_hat_i, alpha_i * theta)``: the estimate is always the base point,
    which is what makes the natural law's derivative cancel.
    Computed as ``sum_i (mu_i - 1 - log mu_i)`` over the eigenvalues mu of
    ``J(theta_hat)^-1/2 J(theta) J(theta_hat)^-1/2`` (each term >= 0, clamped at 0 against
    round-off), so the result is >= 0 and ~0 iff the arguments are equal. Returns +inf if either
    J is not positive definite.
    """
    w, V = np.linalg.eigh(pseudo_inertia(theta_hat))
    if not w[0] > 0.0:
        return np.inf
    sq = np.sqrt(w)
    M = V.T @ pseudo_inertia(theta) @ V
    for i in range(4):
        for j in range(4):
            M[i, j] /= sq[i] * sq[j]
    mu = np.linalg.eigvalsh(0.5 * (M + M.T))
    if not mu[0] > 0.0:
        return np.inf
    D = 0.0
    for i in range(4):
        x = mu[i] - 1.0
        D += max(0.0, x - np.log1p(x))
    return D


# ----------------------------------------------------------------------------------------
# Smooth projection
# ----------------------------------------------------------------------------------------
@njit
def _check_box(n: int, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray) -> None:
    if lo.shape[0] != n or hi.shape[0] != n or eps.shape[0] != n:
        raise ValueError("projection: lo, hi, eps must have the shape of q")


@njit_inline
def project_diag1(q: float, tau: float, lo: float, hi: float, eps: float) -> float:
    """:func:`project_box_diag` of one coordinate (scalars)."""
    if q > hi and tau > 0.0:
        return tau * (1.0 - min(1.0, (q - hi) / eps))
    if q < lo and tau < 0.0:
        return tau * (1.0 - min(1.0, (lo - q) / eps))
    return tau


@njit_inline
def box_step1(q: float, qdot: float, dt: float, lo: float, hi: float, eps: float) -> float:
    """:func:`box_step_diag` of one coordinate (scalars)."""
    return min(max(q + dt * qdot, lo - eps), hi + eps)


@njit
def project_box_diag(
    q: np.ndarray, tau: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray
) -> np.ndarray:
    """Smooth projection (n,) of the velocity ``tau`` (n,) of the estimate ``q`` (n,) for a
    diagonal gain (lambda, rho, r): per coordinate, if ``q_k > hi_k`` and ``tau_k > 0`` (or
    ``q_k < lo_k`` and ``tau_k < 0``), ``tau_k <- (1 - min(1, P_k/eps_k)) tau_k`` with
    ``P_k = q_k - hi_k`` (resp. ``lo_k - q_k``). ``lo, hi, eps`` (n,), eps absolute, > 0.
    Independent of the (diagonal) gain.
    """
    n = q.shape[0]
    _check_box(n, lo, hi, eps)
    out = np.empty(n)
    for k in range(n):
        out[k] = project_diag1(q[k], tau[k], lo[k], hi[k], eps[k])
    return out


@njit
def _project_theta_ws(
    theta: np.ndarray, tau_nat: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, v: np.ndarray,
    work: np.ndarray,
) -> None:
    """``v (10,) <- project_theta(theta, tau_nat, lo, hi, eps)`` (v may alias tau_nat, not theta);
    work: :data:`PROJECT_THETA_WORK`."""
    for k in range(10):
        v[k] = tau_nat[k]
    J, B, JB, JBJ = _m4(work, 0), _m4(work, 16), _m4(work, 32), _m4(work, 48)
    w = vector_view(work, 64, 10)
    e = vector_view(work, 74, 10)
    have_J = False
    for k in range(10):
        if theta[k] > hi[k] and v[k] > 0.0:
            ck = min(1.0, (theta[k] - hi[k]) / eps[k])
        elif theta[k] < lo[k] and v[k] < 0.0:
            ck = min(1.0, (lo[k] - theta[k]) / eps[k])
        else:
            continue
        if not have_J:
            pseudo_inertia_into(theta, J)
            for j in range(10):
                e[j] = 0.0
            have_J = True
        # w = g^-1 e_k from J(w) = J B(e_k) J
        e[k] = 1.0
        B_matrix_into(e, B)
        e[k] = 0.0
        mm_into(J, B, JB)
        mm_into(JB, J, JBJ)
        theta_from_pseudo_inertia_into(JBJ, w)
        vk = v[k]
        f = ck * vk / w[k]
        for j in range(10):
            v[j] -= f * w[j]
        # the formula gives exactly (1 - ck) v_k; set it so round-off cannot leave outward motion
        v[k] = (1.0 - ck) * vk


@njit
def project_theta(
    theta: np.ndarray, tau_nat: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray
) -> np.ndarray:
    """Smooth projection (10,) of the natural velocity ``tau_nat = gamma g(theta)^-1 b`` (10,)
    onto the box ``lo <= theta <= hi`` (boundary layer eps (10,), absolute), gain
    ``Gamma = gamma g(theta)^-1``.

    For k = 0..9 in order, on the current velocity v: if constraint k is violated
    (``P_k > 0``) and v moves outward, ``v <- v - min(1, P_k/eps_k) v_k w_k / (w_k)_k`` with
    ``w_k = g(theta)^-1 e_k`` from ``J(w_k) = J B(e_k) J``. This is SPEC's
    ``v - c Gamma grad_P grad_P^T v / (grad_P^T Gamma grad_P)`` (gamma cancels); it sets
    ``v_k <- (1 - c) v_k``. See the module docstring for the sequential treatment.
    """
    if theta.shape[0] != 10 or tau_nat.shape[0] != 10:
        raise ValueError("project_theta: theta and tau_nat must have shape (10,)")
    _check_box(10, lo, hi, eps)
    v = np.empty(10)
    _project_theta_ws(theta, tau_nat, lo, hi, eps, v, np.empty(PROJECT_THETA_WORK))
    return v


# ----------------------------------------------------------------------------------------
# Discrete-time steps that stay inside the eps-enlarged box
# ----------------------------------------------------------------------------------------
@njit
def box_step_diag(
    q: np.ndarray, qdot: np.ndarray, dt: float, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray
) -> np.ndarray:
    """Euler step ``q + dt qdot`` (n,) clipped to ``[lo - eps, hi + eps]`` (n,) (any dt)."""
    n = q.shape[0]
    _check_box(n, lo, hi, eps)
    out = np.empty(n)
    for k in range(n):
        out[k] = box_step1(q[k], qdot[k], dt, lo[k], hi[k], eps[k])
    return out


@njit
def _box_violation(theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray) -> float:
    """max_k of the distance outside ``[lo_k - eps_k, hi_k + eps_k]`` in units of eps_k (0 inside)."""
    inside = True  # the usual case, exactly 0 without the divisions
    for k in range(theta.shape[0]):
        if not (lo[k] - eps[k] <= theta[k] <= hi[k] + eps[k]):
            inside = False
            break
    if inside:
        return 0.0
    v = 0.0
    for k in range(theta.shape[0]):
        v = max(v, (theta[k] - hi[k] - eps[k]) / eps[k], (lo[k] - eps[k] - theta[k]) / eps[k])
    return v


@njit_inline
def _pd4(a00: float, a01: float, a02: float, a03: float, a11: float, a12: float, a13: float,
         a22: float, a23: float, a33: float) -> bool:
    """True iff the symmetric 4x4 matrix (upper triangle given) is positive definite: every
    pivot of its LDL^T factorisation (Cholesky without square roots) is > 0 (False for NaN)."""
    d0 = a00
    if not d0 > 0.0:
        return False
    l10, l20, l30 = a01 / d0, a02 / d0, a03 / d0
    d1 = a11 - l10 * a01
    if not d1 > 0.0:
        return False
    b12 = a12 - l10 * a02
    b13 = a13 - l10 * a03
    l21, l31 = b12 / d1, b13 / d1
    d2 = a22 - l20 * a02 - l21 * b12
    if not d2 > 0.0:
        return False
    b23 = a23 - l20 * a03 - l21 * b13
    l32 = b23 / d2
    d3 = a33 - l30 * a03 - l31 * b13 - l32 * b23
    return d3 > 0.0


@njit
def _well_conditioned(theta: np.ndarray, min_rel_eig: float) -> bool:
    """J(theta) numerically positive definite: True iff ``tr J > 0`` and
    ``J - min_rel_eig tr(J) I4`` is positive definite (LDL^T pivots > 0), i.e.
    ``lambda_min(J) > min_rel_eig * tr(J)``.

    Since ``lambda_max <= tr J <= 4 lambda_max`` for J positive semi-definite, this implies
    ``lambda_min > min_rel_eig * lambda_max`` and is implied by
    ``lambda_min > 4 min_rel_eig * lambda_max``: the eigenvalue-ratio test up to a factor <= 4 in
    the threshold, at the cost of one 4x4 factorisation instead of an eigenvalue solve.
    False for non-finite theta.
    """
    # J(theta) entries (pseudo_inertia): Sigma = 0.5 tr(I) I3 - I, h, m
    half = 0.5 * (theta[4] + theta[5] + theta[6])
    j00, j11, j22, j33 = -theta[4] + half, -theta[5] + half, -theta[6] + half, theta[0]
    tr = j00 + j11 + j22 + j33
    if not tr > 0.0:
        return False
    c = min_rel_eig * tr
    return _pd4(j00 - c, -theta[7], -theta[9], theta[1], j11 - c, -theta[8], theta[2], j22 - c, theta[3], j33 - c)


@njit
def _face_correction(
    theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray
) -> tuple[np.ndarray, bool]:
    """Move theta (10,) back onto the violated faces of the enlarged box along metric directions.

    For the set A of coordinates outside ``[lo - eps, hi + eps]`` (grown until no other
    coordinate is pushed out, at most 10 rounds) and the face values t_A:
    ``theta + sum_{k in A} alpha_k g^-1 e_k`` with ``(g^-1)_AA alpha = t_A - theta_A``, metric at
    theta, ``g^-1 e_k`` from ``J(g^-1 e_k) = J B(e_k) J``; then ``theta_A = t_A`` exactly. This is
    the g-orthogonal (first-order Bregman) projection onto the faces; for one face it changes
    the Lyapunov term by ``-|overshoot| |theta~_k| / (g^-1)_kk <= 0`` to first order. Returns
    (theta (10,), ok); ok is False if ``(g^-1)_AA`` is numerically singular. The caller checks
    the result (box and positive definiteness).
    """
    J = pseudo_inertia(theta)
    W = np.empty((10, 10))  # row k: g^-1 e_k
    e = np.zeros(10)
    for k in range(10):
        e[k] = 1.0
        W[k] = theta_from_pseudo_inertia(_jbj(J, B_matrix(e)))
        e[k] = 0.0
    active = np.zeros(10, dtype=np.bool_)
    target = np.zeros(10)
    out = theta.copy()
    for _ in range(10):
        grew = False
        for k in range(10):
            if not active[k]:
                if out[k] > hi[k] + eps[k]:
                    active[k] = True
                    target[k] = hi[k] + eps[k]
                    grew = True
                elif out[k] < lo[k] - eps[k]:
                    active[k] = True
                    target[k] = lo[k] - eps[k]
                    grew = True
        if not grew:
            break
        idx = np.flatnonzero(active)
        n = idx.shape[0]
        G = np.empty((n, n))
        r = np.empty(n)
        for i in range(n):
            r[i] = target[idx[i]] - theta[idx[i]]
            for j in range(n):
                G[i, j] = W[idx[j], idx[i]]
        # (g^-1)_AA is SPD: solve through its eigendecomposition, refuse if near singular
        wG, VG = np.linalg.eigh(G)
        if not wG[0] > 1e-13 * wG[n - 1]:
            return theta.copy(), False
        alpha = VG @ ((VG.T @ r) / wG)
        out = theta.copy()
        for j in range(n):
            out += alpha[j] * W[idx[j]]
        for i in range(n):
            out[idx[i]] = target[idx[i]]
    return out, True


@njit
def _accept_candidate(cand: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray, viol0: float) -> bool:
    """Checks of a geodesic point cand (10,) (corrected in place): face-corrected if it
    overshoots by at most one layer width (only when the start is inside the enlarged box,
    viol0 = 0); accepted iff no further outside than the start and J well conditioned."""
    viol = _box_violation(cand, lo, hi, eps)
    if viol > viol0 and viol0 == 0.0 and viol <= 1.0 and _well_conditioned(cand, MIN_REL_EIG):
        # rare (a constraint held at the outer edge of the layer): the allocating form is fine here
        corrected, ok = _face_correction(cand, lo, hi, eps)
        if not ok:
            return False
        for k in range(10):
            cand[k] = corrected[k]
        viol = _box_violation(cand, lo, hi, eps)
    return viol <= viol0 and _well_conditioned(cand, MIN_REL_EIG)


@njit
def _theta_step_ws(
    theta: np.ndarray, theta_dot: np.ndarray, dt: float, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray,
    out: np.ndarray, work: np.ndarray,
) -> None:
    """``out (10,) <- theta_step(theta, theta_dot, dt, lo, hi, eps)``; out may alias theta (theta
    is not read after out is first written). work: :data:`THETA_STEP_WORK`."""
    L, M, F = _m4(work, 0), _m4(work, 16), _m4(work, 32)
    mu = vector_view(work, 48, 4)
    cand = vector_view(work, 52, 10)
    rest = vector_view(work, 62, work.shape[0] - 62)
    norm_m = _geodesic_prep_ws(theta, theta_dot, L, M, rest)
    viol0 = _box_violation(theta, lo, hi, eps)
    # the full step: by the series when it is short (every ordinary step), else by eigen-factors
    have_eig = False
    if abs(dt) * norm_m <= SERIES_MAX_NORM:
        _geodesic_series_ws(theta, L, M, dt, norm_m, cand, rest)
    else:
        _geodesic_eig_ws(L, M, F, mu, rest)
        have_eig = True
        _geodesic_eval_ws(F, mu, dt, MAX_LOG_STEP, cand, rest)
    if _accept_candidate(cand, lo, hi, eps, viol0):
        for k in range(10):
            out[k] = cand[k]
        return
    # bisection on the step length along the same geodesic (eigen-factors, computed once)
    if not have_eig:
        _geodesic_eig_ws(L, M, F, mu, rest)
    for k in range(10):  # the best accepted point so far: theta itself (s = 0)
        out[k] = theta[k]
    s_lo = 0.0
    s_hi = dt
    for _ in range(N_BISECT):
        s = 0.5 * (s_lo + s_hi)
        _geodesic_eval_ws(F, mu, s, MAX_LOG_STEP, cand, rest)
        if _accept_candidate(cand, lo, hi, eps, viol0):
            s_lo = s
            for k in range(10):
                out[k] = cand[k]
        else:
            s_hi = s


@njit
def theta_step(
    theta: np.ndarray,
    theta_dot: np.ndarray,
    dt: float,
    lo: np.ndarray,
    hi: np.ndarray,
    eps: np.ndarray,
) -> np.ndarray:
    """Geodesic step (:func:`spd_geodesic_step`) that stays inside the enlarged box (10,).

    ``theta`` (10,) with J PD, ``theta_dot`` (10,) (normally :func:`project_theta`'s output),
    ``lo, hi, eps`` (10,), ``dt >= 0``.

    1. Full geodesic step; kept if it lies in ``[lo - eps, hi + eps]``.
    2. A small overshoot (at most one more layer width, e.g. the O(dt^2) curvature of the
       geodesic while a constraint is held at the outer edge, or the cross-coupling of the
       sequential projection) is removed by moving back onto the violated faces along the
       metric directions ``g^-1 e_k`` (see ``_face_correction``): the continuous-time
       projection's direction, so adaptation of the other coordinates is not slowed down.
    3. Otherwise (or if 2. fails) :data:`N_BISECT` bisections on the step length s in [0, dt]
       keep the longest accepted s (each candidate with step 2 applied); s = 0, i.e. theta
       unchanged, if none is accepted.

    A candidate is accepted only if it lies in the enlarged box and J is numerically positive
    definite there (``_well_conditioned``: ``lambda_min(J) > MIN_REL_EIG * tr(J)``), so the
    result is always inside the enlarged box with J positive definite, for any dt. No clipping
    is ever applied to theta.
    If ``theta`` itself is outside the enlarged box (e.g. an initial estimate), "inside" is
    replaced by "no further outside than theta" (in units of eps) and step 2 is skipped.
    The full step is evaluated as in :func:`spd_geodesic_step` (series when short); the
    bisection's points by the eigen-factors of the same geodesic.
    """
    if theta.shape[0] != 10 or theta_dot.shape[0] != 10:
        raise ValueError("theta_step: theta and theta_dot must have shape (10,)")
    _check_box(10, lo, hi, eps)
    out = np.empty(10)
    _theta_step_ws(theta, theta_dot, dt, lo, hi, eps, out, np.empty(THETA_STEP_WORK))
    return out


# ----------------------------------------------------------------------------------------
# Box description
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ParameterBox:
    """A box ``lo <= q <= hi`` with a boundary layer ``eps`` (absolute, per coordinate).

    ``lo``, ``hi``: (n,) finite, ``lo < hi``; ``eps``: scalar or (n,), finite, > 0 (stored as
    (n,)). Arrays are stored as read-only float64 copies. Raises ValueError naming the field.
    The estimate is kept in the *enlarged* box ``[lo - eps, hi + eps]``.
    """

    lo: np.ndarray
    hi: np.ndarray
    eps: np.ndarray

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("lo", "hi", "eps"):
            try:
                a = np.array(getattr(self, name), dtype=float)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"ParameterBox.{name}: not a numeric array ({exc})") from None
            if not np.all(np.isfinite(a)):
                raise ValueError(f"ParameterBox.{name}: must be finite, got {a}")
            arrays[name] = a
        lo, hi, eps = arrays["lo"], arrays["hi"], arrays["eps"]
        if lo.ndim != 1 or lo.size == 0:
            raise ValueError(f"ParameterBox.lo: must have shape (n,), n >= 1, got {lo.shape}")
        if hi.shape != lo.shape:
            raise ValueError(f"ParameterBox.hi: shape {hi.shape} differs from lo's {lo.shape}")
        if eps.ndim == 0:
            eps = np.full(lo.shape, float(eps))
        if eps.shape != lo.shape:
            raise ValueError(f"ParameterBox.eps: shape {eps.shape} differs from lo's {lo.shape}")
        if not np.all(lo < hi):
            raise ValueError(f"ParameterBox.hi: need lo < hi, violated at {np.flatnonzero(lo >= hi)}")
        if not np.all(eps > 0.0):
            raise ValueError(f"ParameterBox.eps: must be > 0, got {eps}")
        for name, a in (("lo", lo), ("hi", hi), ("eps", eps)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def dim(self) -> int:
        """Number of coordinates n."""
        return int(self.lo.shape[0])

    def contains(self, q: np.ndarray, enlarged: bool = True) -> bool:
        """True iff q (n,) lies in ``[lo - eps, hi + eps]`` (or ``[lo, hi]`` if not enlarged)."""
        q = np.asarray(q, dtype=float)
        if q.shape != self.lo.shape:
            return False
        pad = self.eps if enlarged else 0.0
        return bool(np.all(q >= self.lo - pad) and np.all(q <= self.hi + pad))
