"""Adaptation machinery shared by the indirect (SPEC 5) and direct (SPEC 6) adaptive controllers.

Everything on the hot path is compiled with :data:`coopmanip_env._jit.njit`; the compiled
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
  enlarged box and J positive definite (``lambda_min > MIN_REL_EIG * lambda_max``). theta is
  never clipped coordinate-wise (that can break positive definiteness).

These safeguards act only at the discrete level; their effect on the Lyapunov function is
O(overshoot), not exactly sign-definite when several faces are corrected at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopmanip_env._jit import njit
from coopmanip_env.dynamics import PSEUDO_INERTIA_BASIS, pseudo_inertia, theta_from_pseudo_inertia
from coopmanip_env.so3 import eigh4_into, eigvalsh4, mm

# The three constants below are compile-time constants of the kernels. They are deliberately not
# default arguments: numba dispatches calls that omit default arguments through a slow Python
# path (~0.1-0.2 ms per call instead of ~10 us; numba issue #6173).

#: Largest |log| of an eigenvalue of ``J^-1/2 J_next J^-1/2`` one geodesic step may produce
#: (a factor e^10 ~ 2.2e4 per step). Only a floating-point safeguard against exp overflow and
#: underflow for absurd ``dt * velocity``; inactive for any sensible step.
MAX_LOG_STEP = 10.0
#: Number of bisection iterations of :func:`theta_step` (smallest nonzero step dt / 2^24).
N_BISECT = 24
#: Smallest accepted ``lambda_min(J) / lambda_max(J)`` after :func:`theta_step`
#: (keeps J numerically positive definite, far below any physical object's ratio).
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
@njit
def B_matrix(c: np.ndarray) -> np.ndarray:
    """B(c) (4, 4), symmetric, with ``tr(B(c) J(d)) = c . d`` for every d (SPEC 6 closed form).

    ``c`` (10,) in theta order ``[c_m, c_hx, c_hy, c_hz, c_xx, c_yy, c_zz, c_xy, c_yz, c_zx]``.
    """
    if c.shape[0] != 10:
        raise ValueError("B_matrix: c must have shape (10,)")
    B = np.empty((4, 4))
    B[0, 0] = c[5] + c[6]
    B[1, 1] = c[4] + c[6]
    B[2, 2] = c[4] + c[5]
    B[3, 3] = c[0]
    B[0, 1] = B[1, 0] = -0.5 * c[7]
    B[1, 2] = B[2, 1] = -0.5 * c[8]
    B[0, 2] = B[2, 0] = -0.5 * c[9]
    for k in range(3):
        B[k, 3] = B[3, k] = 0.5 * c[1 + k]
    return B


@njit
def _jbj(J: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``J B J`` (4, 4) by loops (numba's ``@`` calls BLAS, whose overhead dwarfs a 4x4 product)."""
    return mm(mm(J, B), J)


@njit
def natural_velocity(theta: np.ndarray, c: np.ndarray, gamma: float) -> np.ndarray:
    """``gamma * g(theta)^-1 c`` (10,) through ``J(g^-1 c) = J B(c) J`` (no 10x10 matrix).

    ``theta`` (10,) with J(theta) positive definite (not checked here), ``c`` (10,).
    """
    if theta.shape[0] != 10:
        raise ValueError("natural_velocity: theta must have shape (10,)")
    J = pseudo_inertia(theta)
    return theta_from_pseudo_inertia(gamma * _jbj(J, B_matrix(c)))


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
def _geodesic_factors(
    theta: np.ndarray, theta_dot: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Factors of the geodesic ``J(s) = J^1/2 expm(s J^-1/2 S J^-1/2) J^1/2``, S = J(theta_dot).

    Any factor ``J = L L^T`` gives the same J(s): with ``L^-1 S L^-T = U diag(mu) U^T``,
    ``J(s) = F diag(exp(s mu)) F^T``, ``F = L U``, and mu are the eigenvalues of
    ``J^-1/2 S J^-1/2`` (a similar matrix). L is the Cholesky factor (no eigendecomposition of
    J); the symmetric 4x4 eigenproblem is solved by :func:`coopmanip_env.so3.eigh4_into`.
    Returns (F (4, 4), mu (4,)). Raises ValueError if J(theta) is not PD.
    """
    J = pseudo_inertia(theta)
    L = np.zeros((4, 4))
    for j in range(4):
        d = J[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            raise ValueError("spd_geodesic_step: J(theta) is not positive definite")
        ljj = np.sqrt(d)
        L[j, j] = ljj
        for i in range(j + 1, 4):
            acc = J[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / ljj
    S = pseudo_inertia(theta_dot)
    Y = np.empty((4, 4))  # Y = L^-1 S (forward substitution, column by column)
    for c in range(4):
        for i in range(4):
            acc = S[i, c]
            for k in range(i):
                acc -= L[i, k] * Y[k, c]
            Y[i, c] = acc / L[i, i]
    M = np.empty((4, 4))  # M = L^-1 S L^-T = L^-1 Y^T (S symmetric): column c from row c of Y
    for c in range(4):
        for i in range(4):
            acc = Y[c, i]
            for k in range(i):
                acc -= L[i, k] * M[k, c]
            M[i, c] = acc / L[i, i]
    for i in range(4):
        for j in range(i + 1, 4):
            a = 0.5 * (M[i, j] + M[j, i])
            M[i, j] = a
            M[j, i] = a
    mu = np.empty(4)
    U = np.empty((4, 4))
    eigh4_into(M, mu, U, True)
    F = np.empty((4, 4))  # L U (L lower triangular)
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(i + 1):
                acc += L[i, k] * U[k, j]
            F[i, j] = acc
    return F, mu


@njit
def _geodesic_eval(F: np.ndarray, mu: np.ndarray, s: float, max_log_step: float) -> np.ndarray:
    """theta of ``F diag(exp(s' mu)) F^T``, s' = s shortened so that ``s' max|mu| <= max_log_step``."""
    mmax = np.max(np.abs(mu))
    if abs(s) * mmax > max_log_step:
        s = np.copysign(max_log_step / mmax, s)
    e = np.exp(0.5 * s * mu)  # G = F diag(e): column j scaled by exp(s mu_j / 2)
    J = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(4):
                acc += (F[i, k] * e[k]) * (F[j, k] * e[k])
            J[i, j] = acc
    return theta_from_pseudo_inertia(J)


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
    """
    if theta.shape[0] != 10 or theta_dot.shape[0] != 10:
        raise ValueError("spd_geodesic_step: theta and theta_dot must have shape (10,)")
    F, mu = _geodesic_factors(theta, theta_dot)
    return _geodesic_eval(F, mu, dt, MAX_LOG_STEP)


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
    out = tau.copy()
    for k in range(n):
        if q[k] > hi[k] and tau[k] > 0.0:
            out[k] = tau[k] * (1.0 - min(1.0, (q[k] - hi[k]) / eps[k]))
        elif q[k] < lo[k] and tau[k] < 0.0:
            out[k] = tau[k] * (1.0 - min(1.0, (lo[k] - q[k]) / eps[k]))
    return out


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
    v = tau_nat.copy()
    J = np.empty((0, 0))
    have_J = False
    e = np.zeros(10)
    for k in range(10):
        if theta[k] > hi[k] and v[k] > 0.0:
            ck = min(1.0, (theta[k] - hi[k]) / eps[k])
        elif theta[k] < lo[k] and v[k] < 0.0:
            ck = min(1.0, (lo[k] - theta[k]) / eps[k])
        else:
            continue
        if not have_J:
            J = pseudo_inertia(theta)
            have_J = True
        e[k] = 1.0
        w = theta_from_pseudo_inertia(_jbj(J, B_matrix(e)))
        e[k] = 0.0
        vk = v[k]
        v -= (ck * vk / w[k]) * w
        # the formula gives exactly (1 - ck) v_k; set it so round-off cannot leave outward motion
        v[k] = (1.0 - ck) * vk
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
        x = q[k] + dt * qdot[k]
        out[k] = min(max(x, lo[k] - eps[k]), hi[k] + eps[k])
    return out


@njit
def _box_violation(theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray) -> float:
    """max_k of the distance outside ``[lo_k - eps_k, hi_k + eps_k]`` in units of eps_k (0 inside)."""
    v = 0.0
    for k in range(theta.shape[0]):
        v = max(v, (theta[k] - hi[k] - eps[k]) / eps[k], (lo[k] - eps[k] - theta[k]) / eps[k])
    return v


@njit
def _well_conditioned(theta: np.ndarray, min_rel_eig: float) -> bool:
    """True iff ``lambda_min(J(theta)) > min_rel_eig * lambda_max(J(theta))``."""
    w = eigvalsh4(pseudo_inertia(theta))
    return w[0] > min_rel_eig * w[3]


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
def _guarded_candidate(
    F: np.ndarray, mu: np.ndarray, s: float, lo: np.ndarray, hi: np.ndarray, eps: np.ndarray,
    viol0: float,
) -> tuple[np.ndarray, bool]:
    """Geodesic point at step length s, face-corrected if it overshoots by at most one layer
    width (only when the start is inside the enlarged box); (theta (10,), accepted)."""
    cand = _geodesic_eval(F, mu, s, MAX_LOG_STEP)
    viol = _box_violation(cand, lo, hi, eps)
    if viol > viol0 and viol0 == 0.0 and viol <= 1.0 and _well_conditioned(cand, MIN_REL_EIG):
        cand, ok = _face_correction(cand, lo, hi, eps)
        if not ok:
            return cand, False
        viol = _box_violation(cand, lo, hi, eps)
    ok = viol <= viol0 and _well_conditioned(cand, MIN_REL_EIG)
    return cand, ok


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

    A candidate is accepted only if it lies in the enlarged box and
    ``lambda_min(J) > MIN_REL_EIG * lambda_max(J)`` there, so the result is always inside the
    enlarged box with J positive definite, for any dt. No clipping is ever applied to theta.
    If ``theta`` itself is outside the enlarged box (e.g. an initial estimate), "inside" is
    replaced by "no further outside than theta" (in units of eps) and step 2 is skipped.
    """
    if theta.shape[0] != 10 or theta_dot.shape[0] != 10:
        raise ValueError("theta_step: theta and theta_dot must have shape (10,)")
    _check_box(10, lo, hi, eps)
    F, mu = _geodesic_factors(theta, theta_dot)
    viol0 = _box_violation(theta, lo, hi, eps)
    cand, ok = _guarded_candidate(F, mu, dt, lo, hi, eps, viol0)
    if ok:
        return cand
    best = theta.copy()
    s_lo = 0.0
    s_hi = dt
    for _ in range(N_BISECT):
        s = 0.5 * (s_lo + s_hi)
        cand, ok = _guarded_candidate(F, mu, s, lo, hi, eps, viol0)
        if ok:
            s_lo = s
            best = cand
        else:
            s_hi = s
    return best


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
