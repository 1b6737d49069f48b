"""The non-adaptive reference: the direct controller's law with the prior's nominal parameters.

Agent i commands ``u_i_cmd = H(R, -r0_i) [Y(x, xdot, xddot_cmd, xdot_cmd) alpha_i theta0 - K_D,i s]``
with ``theta0 = prior.theta`` and ``r0_i = prior.grasp[i]`` held fixed (no adaptation), and the
same error signals and gains as :mod:`controllers.direct` (``s = xdot - xdot_cmd``, docs/mathematics.md section 6.1).

One implementation: this is :class:`controllers.direct.DirectAdaptiveController` with adaptation
switched off (packed gain ``G_ADAPT = 0``, which makes :func:`controllers.direct.direct_update` a
no-op); the compiled kernels are the same. The difference between "nominal" and "direct" in a
run is therefore exactly the effect of adaptation.
"""

from __future__ import annotations

from collections.abc import Sequence

from controllers.base import Prior
from controllers.direct import DirectAdaptiveController, DirectGains


class NominalController(DirectAdaptiveController):
    """Fixed-parameter version of the direct law (name ``"nominal"``).

    ``gains``: a :class:`DirectGains`; only ``k_p``, ``k_s`` and ``k_d`` matter (the adaptation
    gains, projection and dead band are unused). The estimates ``team[i].theta_hat`` (=
    ``alpha_i * prior.theta``) and ``team[i].r_hat`` (= ``prior.grasp[i]``) never change.
    """

    name = "nominal"
    _adapt = False

    def __init__(self, agents: Sequence[str], dt: float, prior: Prior, gains: DirectGains | None = None) -> None:
        super().__init__(agents, dt, prior, gains)
