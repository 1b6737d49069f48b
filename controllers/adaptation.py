"""Adaptation machinery shared by the adaptive controllers: the readable face.

Natural gradient on the pseudo-inertia (``natural_velocity``, ``metric``), the geodesic step
(``spd_geodesic_step``, ``theta_step``), the smooth projection onto a box (``project_theta``,
``project_box_diag``, ``box_step_diag``) and the Bregman divergence. The functions are the
compiled kernels of :mod:`coopmanip_env.compiled.control.natural_gradient` (natural gradient,
Bregman divergence), :mod:`~coopmanip_env.compiled.control.geodesic` (geodesic and theta steps)
and :mod:`~coopmanip_env.compiled.control.projection` (smooth projection, box steps).
"""

from coopmanip_env.compiled.control.geodesic import (
    GEODESIC_EVAL_WORK,
    GEODESIC_FACTORS_WORK,
    MAX_LOG_STEP,
    MIN_REL_EIG,
    N_BISECT,
    SERIES_MAX_NORM,
    SPD_GEODESIC_STEP_WORK,
    THETA_STEP_WORK,
    spd_geodesic_step,
    theta_step,
)
from coopmanip_env.compiled.control.natural_gradient import (
    NATURAL_VELOCITY_WORK,
    B_matrix,
    B_matrix_into,
    bregman_divergence,
    metric,
    natural_velocity,
)
from coopmanip_env.compiled.control.projection import (
    PROJECT_THETA_WORK,
    ParameterBox,
    box_step1,
    box_step_diag,
    project_box_diag,
    project_diag1,
    project_theta,
)

__all__ = [
    "MAX_LOG_STEP",
    "N_BISECT",
    "MIN_REL_EIG",
    "B_matrix_into",
    "B_matrix",
    "NATURAL_VELOCITY_WORK",
    "PROJECT_THETA_WORK",
    "GEODESIC_FACTORS_WORK",
    "GEODESIC_EVAL_WORK",
    "SPD_GEODESIC_STEP_WORK",
    "THETA_STEP_WORK",
    "natural_velocity",
    "metric",
    "SERIES_MAX_NORM",
    "spd_geodesic_step",
    "bregman_divergence",
    "project_diag1",
    "box_step1",
    "project_box_diag",
    "project_theta",
    "box_step_diag",
    "theta_step",
    "ParameterBox",
]
