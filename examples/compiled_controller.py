"""Your own compiled controller: a computed-torque law written against the compiled-law protocol.

Each agent commands an equal share of one wrench at P, moved to its own (nominal) grasp point:

    F = m^ (a_cmd + k_d (v_cmd - v)),       T = J^ (alpha_cmd + k_d (w_cmd - w))
    f_i = F / N,                            t_i = T / N - (R r_i) x f_i

with the commanded velocity and acceleration of docs/mathematics.md section 4.3 (``v_cmd = v_ref - k_p p~``, ...; the
signals the adaptive controllers use) and a *fixed* mass and inertia estimate (no adaptation),
so it tracks with a visible error where the adaptive controllers learn the load.

How it is written (:mod:`controllers.protocol`): two compiled functions over two float64
vectors, ``update(state, params, obs, k)`` and ``command(state, params, obs, u_out)``, the layouts
of those vectors, and a :class:`~controllers.protocol.CompiledPolicy` subclass that fills them.
``controllers.runner.simulate`` then runs the law and the plant in one compiled loop (cached on
disk like every kernel: the second run of this script does not compile), and the same object is
an ordinary policy for ``env.step(policy(obs))`` loops.

    python examples/compiled_controller.py --scenario paper-1 --duration 60
"""

from __future__ import annotations

import argparse
import time
from typing import Any, ClassVar

import numpy as np

from controllers.protocol import CompiledPolicy
from controllers.runner import simulate
from coopmanip_env.compiled.control.signals import command_signals_tuple
from coopmanip_env.compiled.jit import njit
from coopmanip_env.compiled.layout import Layout
from coopmanip_env.env import CoopManipEnv
from coopmanip_env.observation import OBS

#: The law's constants: gains [1/s], the fixed mass [kg] and inertia [kg m^2] estimates, and per
#: agent its nominal grasp point [m, P coordinates].
PARAMS = Layout("computed torque parameters", [("k_p", 1), ("k_d", 1), ("mass", 1), ("inertia", 1)],
                per_agent=[("grasp", 3)])

#: The law's state: per agent the wrench it commanded last (recorded in the runner's traces as
#: ``traces["wrench"]``); nothing is shared.
STATE = Layout("computed torque state", [], per_agent=[("wrench", 6)])

_KP, _KD, _MASS, _INERTIA = (PARAMS[name].offset for name in ("k_p", "k_d", "mass", "inertia"))
_AGENT0, _AGENT, _GRASP = PARAMS.fixed_size, PARAMS.agent_size, PARAMS.agent_block("grasp").offset
_R = OBS.slices["R"].start


@njit
def update(state: np.ndarray, params: np.ndarray, obs: np.ndarray, k: int) -> int:
    """Nothing to integrate: the law is static (its state is only what it commanded)."""
    return 0


@njit
def command(state: np.ndarray, params: np.ndarray, obs: np.ndarray, u_out: np.ndarray) -> int:
    """u_out (N, 6) <- every agent's share of the computed-torque wrench, at its grasp point."""
    n = obs.shape[0]
    m, J, kp, kd = params[_MASS], params[_INERTIA], params[_KP], params[_KD]
    for i in range(n):
        o = obs[i]
        # xdot (6), xdot_cmd (6), xddot_cmd (6), p~ (3), sigma~ (3)
        cs = command_signals_tuple(o, kp, kp)
        f0 = m * (cs[12] + kd * (cs[6] - cs[0])) / n
        f1 = m * (cs[13] + kd * (cs[7] - cs[1])) / n
        f2 = m * (cs[14] + kd * (cs[8] - cs[2])) / n
        t0 = J * (cs[15] + kd * (cs[9] - cs[3])) / n
        t1 = J * (cs[16] + kd * (cs[10] - cs[4])) / n
        t2 = J * (cs[17] + kd * (cs[11] - cs[5])) / n
        g = _AGENT0 + i * _AGENT + _GRASP
        # arm = R r_i (inertial), torque about the grasp point: t_i = T/N - arm x f_i
        a0 = o[_R] * params[g] + o[_R + 1] * params[g + 1] + o[_R + 2] * params[g + 2]
        a1 = o[_R + 3] * params[g] + o[_R + 4] * params[g + 1] + o[_R + 5] * params[g + 2]
        a2 = o[_R + 6] * params[g] + o[_R + 7] * params[g + 1] + o[_R + 8] * params[g + 2]
        w = (f0, f1, f2, t0 - (a1 * f2 - a2 * f1), t1 - (a2 * f0 - a0 * f2), t2 - (a0 * f1 - a1 * f0))
        for j in range(6):
            u_out[i, j] = w[j]
            state[i * 6 + j] = w[j]
    return 0


class ComputedTorque(CompiledPolicy):
    """PD + feed-forward computed torque with a fixed mass ``mass`` [kg] and inertia ``inertia``
    [kg m^2] (defaults: the prior's), gains ``k_p``, ``k_d`` [1/s]; grasp points from the prior."""

    name = "computed-torque"
    law_kernels = (update, command)
    alarm_reasons: ClassVar[dict[int, str]] = {}

    def __init__(self, agents, dt, prior, k_p: float = 0.5, k_d: float = 2.0, mass: float | None = None,
                 inertia: float | None = None) -> None:
        self.k_p, self.k_d = float(k_p), float(k_d)
        self.mass = float(prior.theta[0]) if mass is None else float(mass)
        # the prior's inertia about P across a face (theta[4] is I_xx about P)
        self.inertia = float(prior.theta[4]) if inertia is None else float(inertia)
        super().__init__(agents, dt, prior)

    def _layouts(self, n: int) -> tuple:
        return STATE, PARAMS

    def _init_params(self, params: np.ndarray) -> None:
        for name in ("k_p", "k_d", "mass", "inertia"):
            PARAMS.view(params, name)[:] = getattr(self, name)
        for i in range(len(self.agents)):
            PARAMS.view(params, "grasp", agent=i)[:] = self.prior.grasp[i]

    def _reset_state(self, state: np.ndarray, obs: np.ndarray) -> None:
        """Nothing commanded yet (the state is zero on entry)."""

    def _init_args(self) -> dict:
        return {**super()._init_args(), "k_p": self.k_p, "k_d": self.k_d, "mass": self.mass, "inertia": self.inertia}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-1")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mass", type=float, default=None, help="the fixed mass estimate [kg] (default: the prior's)")
    args = ap.parse_args(argv)
    # a class is built from the environment's public face with the default prior; an instance
    # (here with its own mass estimate) is run as it is
    controller: Any = ComputedTorque
    if args.mass is not None:
        controller = ComputedTorque.from_env(CoopManipEnv(args.scenario), mass=args.mass)
    t0 = time.perf_counter()
    res = simulate(args.scenario, controller, seed=args.seed, duration=args.duration)
    wall = time.perf_counter() - t0
    m = res.metrics
    print(f"computed torque, {args.scenario}, {res.steps} steps: mean position error {m['position_error_mm']:.2f} mm, "
          f"max {m['max_position_error_mm']:.2f} mm, orientation error {m['orientation_error_1e3']:.3f} e-3, "
          f"fuel {m['fuel_force']:.1f} (force) {m['fuel_torque']:.1f} (torque); "
          f"{f'ended: {res.reason}' if res.diverged else 'ran to the end'}; {wall:.2f} s wall (first run: compile)")
    return m


if __name__ == "__main__":
    main()
