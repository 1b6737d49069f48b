"""Grasp map, saturation, loss of effectiveness and the linear forms used for estimation (SPEC 3).

Each agent i holds the object at ``r_i`` (P coordinates, m) and commands a wrench
``u_i_cmd = [f; t]`` at its grasp point, in inertial coordinates (N, N m). The actuator delivers

- ``"command"`` saturation (paper eq. (4), default): ``tau_i = Lambda_i sat_i(u_i_cmd)``;
- ``"delivered"`` saturation: ``tau_i = sat_i(Lambda_i u_i_cmd)``.

In both cases the *produced* wrench before efficiency (what the agent's own actuator reports) is
``u_i`` with ``tau_i = Lambda_i u_i``; in the delivered reading this is
``u_i = clip(u_i_cmd, -limit / lambda_i, +limit / lambda_i)``. The dead zone is
``dz_i = u_i_cmd - u_i``.
"""

from __future__ import annotations

import numpy as np

from coopmanip_env._jit import njit
from coopmanip_env.so3 import cross, mm, mv, skew

#: Saturation readings, as integers for the compiled kernels.
SATURATION_MODES = {"command": 0, "delivered": 1}


@njit
def grasp_map(R: np.ndarray, r: np.ndarray) -> np.ndarray:
    """H(R, r) (6, 6) = [[I3, 0], [[R r]x, I3]]: wrench at a grasp point r -> wrench at P."""
    H = np.eye(6)
    H[3:6, 0:3] = skew(mv(R, r))
    return H


@njit
def actuate(u_cmd: np.ndarray, lam: np.ndarray, limit: np.ndarray, mode: int) -> tuple[np.ndarray, np.ndarray]:
    """Apply saturation and efficiency to the commands of all agents.

    Parameters
    ----------
    u_cmd : (N, 6) commanded wrenches [N, N m].
    lam : (N, 6) efficiencies in (0, 1].
    limit : (N, 6) per-axis limits (``inf`` = no saturation).
    mode : 0 for ``Lambda sat(u)`` (paper eq. 4), 1 for ``sat(Lambda u)``.

    Returns
    -------
    produced : (N, 6) the actuator's output before efficiency, ``u_i``.
    delivered : (N, 6) the wrench applied at the grasp point, ``Lambda_i u_i``.
    """
    n = u_cmd.shape[0]
    produced = np.empty((n, 6))
    delivered = np.empty((n, 6))
    for i in range(n):
        for j in range(6):
            lim = limit[i, j]
            u = u_cmd[i, j]
            if mode == 1:
                # clip the delivered wrench itself, so |delivered| <= limit holds exactly (clipping
                # u at limit / lambda instead can overshoot the limit by one rounding error)
                d = lam[i, j] * u
                if d > lim:
                    d = lim
                    u = lim / lam[i, j]
                elif d < -lim:
                    d = -lim
                    u = -lim / lam[i, j]
                produced[i, j] = u
                delivered[i, j] = d
                continue
            if u > lim:
                u = lim
            elif u < -lim:
                u = -lim
            produced[i, j] = u
            delivered[i, j] = lam[i, j] * u
    return produced, delivered


@njit
def rho_from(lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """rho (9,) = [lambda_1 r; lambda_2 r; lambda_3 r] for one agent (force efficiencies x offset)."""
    rho = np.empty(9)
    for j in range(3):
        rho[3 * j : 3 * j + 3] = lam[j] * r
    return rho


@njit
def Y_rho(R: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Y_rho(R, u) (6, 9) = [[0], [-u_1 [e1]x R, -u_2 [e2]x R, -u_3 [e3]x R]]."""
    Y = np.zeros((6, 9))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        Y[3:6, 3 * j : 3 * j + 3] = -u[j] * mm(skew(e), R)
    return Y


@njit
def Hbar(R: np.ndarray, lam: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Hbar(R, lambda, rho) (6, 6) with ``Hbar u = H(R, r) Lambda u`` when rho = rho_from(lam, r).

    Block lower-triangular ``[[diag(lambda_f), 0], [Q, diag(lambda_t)]]`` with column j of Q
    equal to ``(R rho_j) x e_j``; invertible whenever lambda > 0.
    """
    H = np.zeros((6, 6))
    for j in range(6):
        H[j, j] = lam[j]
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1.0
        H[3:6, j] = cross(mv(R, rho[3 * j : 3 * j + 3]), e)
    return H


@njit
def Hbar_solve(R: np.ndarray, lam: np.ndarray, rho: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``Hbar(R, lam, rho)^-1 y`` by block forward substitution (no 6x6 inverse)."""
    u = np.empty(6)
    for j in range(3):
        u[j] = y[j] / lam[j]
    t = y[3:6].copy()
    for j in range(3):
        # column j of Q is (R rho_j) x e_j
        e = np.zeros(3)
        e[j] = 1.0
        t -= cross(mv(R, rho[3 * j : 3 * j + 3]), e) * u[j]
    for j in range(3):
        u[3 + j] = t[j] / lam[3 + j]
    return u


@njit
def Y_r(R: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Y_r(R, tau) (6, 3) = [[0], [-[f]x R]] so that ``H(R, r) tau = tau + Y_r(R, tau) r``."""
    Y = np.zeros((6, 3))
    Y[3:6, :] = -mm(skew(tau[0:3]), R)
    return Y
