"""Smooth projection of adaptation velocities onto boxes, box steps and the face correction.

Smooth projection (Krstic-Kanellakopoulos-Kokotovic; docs/mathematics.md#56-smooth-projection)
-----------------------------------------------------------------------------------------------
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
  with ``w_k = g^-1 e_k`` from the closed form ``J(w_k) = J B(e_k) J``
  (:mod:`coopmanip_env.compiled.control.natural_gradient`); gamma cancels (:func:`project_theta`,
  input is the natural velocity ``gamma g^-1 b``).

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
* :func:`box_step_diag`: Euler step + clip to ``[lo - eps, hi + eps]`` (for a diagonal gain,
  clipping *is* the metric projection onto the face).
* :func:`_face_correction`: the theta step's (:mod:`coopmanip_env.compiled.control.geodesic`)
  return onto violated faces of the enlarged box along the metric directions ``g^-1 e_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopmanip_env.compiled.control.natural_gradient import (
    INVERSE_METRIC_WORK,
    THETA_DIM,
    _inverse_metric_ws,
)
from coopmanip_env.compiled.dynamics import pseudo_inertia, pseudo_inertia_into
from coopmanip_env.compiled.jit import njit, njit_inline
from coopmanip_env.compiled.layout import Layout
from coopmanip_env.compiled.views import block_matrix, block_vector

__all__ = [
    "PROJECT_THETA_SCRATCH",
    "PROJECT_THETA_WORK",
    "ParameterBox",
    "box_step1",
    "box_step_diag",
    "project_box_diag",
    "project_diag1",
    "project_theta",
]

#: Scratch of :func:`_project_theta_ws`: J(theta), the metric direction w = g^-1 e_k, the unit
#: vector e_k, then the inverse metric's scratch.
PROJECT_THETA_SCRATCH = Layout("theta projection scratch", [
    ("J", (4, 4)), ("w", THETA_DIM), ("e", THETA_DIM), ("inverse_metric", INVERSE_METRIC_WORK),
])
PROJECT_THETA_WORK = PROJECT_THETA_SCRATCH.size()
_PT_J = PROJECT_THETA_SCRATCH["J"]
_PT_W = PROJECT_THETA_SCRATCH["w"]
_PT_E = PROJECT_THETA_SCRATCH["e"]
_PT_NESTED = PROJECT_THETA_SCRATCH["inverse_metric"]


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
    for k in range(THETA_DIM):
        v[k] = tau_nat[k]
    J = block_matrix(work, _PT_J)
    w = block_vector(work, _PT_W)
    e = block_vector(work, _PT_E)
    nested = block_vector(work, _PT_NESTED)
    have_J = False
    for k in range(THETA_DIM):
        if theta[k] > hi[k] and v[k] > 0.0:
            ck = min(1.0, (theta[k] - hi[k]) / eps[k])
        elif theta[k] < lo[k] and v[k] < 0.0:
            ck = min(1.0, (lo[k] - theta[k]) / eps[k])
        else:
            continue
        if not have_J:
            pseudo_inertia_into(theta, J)
            for j in range(THETA_DIM):
                e[j] = 0.0
            have_J = True
        e[k] = 1.0
        _inverse_metric_ws(J, e, 1.0, w, nested)  # w = g^-1 e_k
        e[k] = 0.0
        vk = v[k]
        f = ck * vk / w[k]
        for j in range(THETA_DIM):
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
    ``w_k = g(theta)^-1 e_k`` from ``J(w_k) = J B(e_k) J``. This is the formula of
    docs/mathematics.md section 5.6, ``v - c Gamma grad_P grad_P^T v / (grad_P^T Gamma grad_P)`` (gamma cancels); it sets
    ``v_k <- (1 - c) v_k``. See the module docstring for the sequential treatment.
    """
    if theta.shape[0] != THETA_DIM or tau_nat.shape[0] != THETA_DIM:
        raise ValueError("project_theta: theta and tau_nat must have shape (10,)")
    _check_box(THETA_DIM, lo, hi, eps)
    v = np.empty(THETA_DIM)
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
    the result (box and positive definiteness). Allocates (it runs only when a constraint is
    held at the outer edge of the layer).
    """
    J = pseudo_inertia(theta)
    W = np.empty((THETA_DIM, THETA_DIM))  # row k: g^-1 e_k
    e = np.zeros(THETA_DIM)
    scratch = np.empty(INVERSE_METRIC_WORK)
    for k in range(THETA_DIM):
        e[k] = 1.0
        _inverse_metric_ws(J, e, 1.0, W[k], scratch)
        e[k] = 0.0
    active = np.zeros(THETA_DIM, dtype=np.bool_)
    target = np.zeros(THETA_DIM)
    out = theta.copy()
    for _ in range(THETA_DIM):
        grew = False
        for k in range(THETA_DIM):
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
