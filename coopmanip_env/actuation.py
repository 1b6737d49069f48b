"""Actuators and the grasp map: the readable face.

Grasp map ``H(R, r)``, saturation and loss of effectiveness (``Lambda sat(u)`` or
``sat(Lambda u)``), ``Hbar(R, lambda, rho)`` and the regressors ``Y_rho``, ``Y_r``. The functions are
the compiled kernels of :mod:`coopmanip_env.compiled.actuation`.
"""

from coopmanip_env.compiled.actuation import (
    SATURATION_MODES,
    Hbar,
    Hbar_mv_into,
    Hbar_solve,
    Hbar_solve_into,
    Y_r,
    Y_r_T_into,
    Y_rho,
    Y_rho_T_into,
    actuate,
    actuate1,
    actuate_rows,
    grasp_map,
    rho_from,
)

__all__ = [
    "SATURATION_MODES",
    "grasp_map",
    "actuate1",
    "actuate_rows",
    "actuate",
    "rho_from",
    "Y_rho",
    "Y_rho_T_into",
    "Hbar",
    "Hbar_mv_into",
    "Hbar_solve_into",
    "Hbar_solve",
    "Y_r",
    "Y_r_T_into",
]
