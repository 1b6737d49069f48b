"""The closed loop (compiled): a controller's team step and the plant step in one loop."""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.control.direct import TEAM_WORK as DIRECT_TEAM_WORK
from coopmanip_env.compiled.control.direct import direct_team_step
from coopmanip_env.compiled.control.indirect import TEAM_WORK as INDIRECT_TEAM_WORK
from coopmanip_env.compiled.control.indirect import indirect_team_step
from coopmanip_env.compiled.jit import njit
from coopmanip_env.compiled.plant import (
    DIAG_DIM,
    P_DT,
    REF_DIM,
    transition,
)

KIND_INDIRECT = 0


KIND_DIRECT = 1  # the direct controller and the nominal one (adaptation off in its gains)


@njit
def _run(
    kind: int, params: np.ndarray, x: np.ndarray, lam: np.ndarray, next_fault: np.ndarray,
    fault_times: np.ndarray, fault_agents: np.ndarray, fault_lams: np.ndarray, noise: np.ndarray, obs0: np.ndarray, S: np.ndarray, G: np.ndarray, LO: np.ndarray, HI: np.ndarray, EPS: np.ndarray,
    frozen: np.ndarray,
    out_perr: np.ndarray, out_serr: np.ndarray, out_cmd: np.ndarray, out_wrench: np.ndarray, out_state: np.ndarray,
) -> tuple:
    """One episode: the controller's team step (:func:`controllers.indirect.indirect_team_step`
    or :func:`controllers.direct.direct_team_step`, the very call the controller objects make)
    and the environment's own step (:func:`coopmanip_env.plant.transition`),
    ``noise.shape[0]`` steps at most.

    ``params``, ``fault_*``: the packed plant data and fault schedule (``pack_params``,
    ``pack_faults``; padding faults at t = inf never fire); ``x``, ``lam``,
    ``next_fault``: the state after ``env.reset`` (advanced in place); ``noise`` (T, 12): the
    environment's noise rows, row k for step k; ``obs0`` (N, OBS_DIM): the reset observations;
    ``S, G, LO, HI, EPS``: per-agent controller state (advanced in place), gains and bounds;
    ``frozen`` (N, 2) int: per agent, the direct controller's alarm code and the step at which it
    was raised (0 = none). Returns (steps done, termination code of :data:`_REASONS`).
    """
    n_steps = noise.shape[0]
    n = obs0.shape[0]
    obs = obs0.copy()
    obs_prev = obs0.copy()
    obs_next = np.empty_like(obs0)
    u_cmd = np.empty((n, 6))
    wrenches = np.empty((4 * n, 6))
    diag = np.empty(DIAG_DIM)
    ref_given = np.zeros(REF_DIM)
    work = np.empty(max(INDIRECT_TEAM_WORK, DIRECT_TEAM_WORK))
    # the leader's broadcast after reset (the sum of the agents' xi_i, as Leader.broadcast)
    xi_sum = np.zeros(6)
    for i in range(n):
        xi_sum += S[i, 0:6]
    messages = np.empty((n, 6))
    broadcast = np.empty(6)
    dt = params[P_DT]
    for k in range(n_steps):
        # --- controller: update with the wrench produced over the last period (from step 1
        # on), then command; the team step also moves obs into obs_prev
        if kind == KIND_INDIRECT:
            indirect_team_step(S, obs, obs_prev, k > 0, xi_sum, messages, broadcast, G, LO, HI, EPS, dt, u_cmd, work)
        else:
            direct_team_step(S, obs, obs_prev, k > 0, k, G, LO, HI, EPS, dt, frozen, u_cmd, work)
        # --- plant: the environment's step (a non-finite command is refused: code 4)
        code, _r = transition(params, x, lam, next_fault, fault_times, fault_agents, fault_lams, k, u_cmd, noise[k], ref_given,
                              wrenches, obs_next, diag)
        if code < 0:
            return k, 4
        obs[:, :] = obs_next
        out_perr[k] = diag[0]
        out_serr[k] = diag[1]
        out_cmd[k] = wrenches[0:n]
        out_wrench[k] = wrenches[n : 3 * n].reshape((2, n, 6))
        out_state[k] = S
        if code != 0:
            return k + 1, code
    return n_steps, 0


@njit
def _batch(
    kind, params, x, lam, next_fault, fault_times, fault_agents, fault_lams, noise, obs0, S, G, LO, HI, EPS, frozen,
    out_perr, out_serr, out_cmd, out_wrench, out_state, steps, codes,
):
    """:func:`_run` for every run r (arrays with a leading run axis); ``steps``/``codes`` (R,) out."""
    for r in range(params.shape[0]):
        st, cd = _run(kind, params[r], x[r], lam[r], next_fault[r], fault_times[r], fault_agents[r], fault_lams[r], noise[r],
                      obs0[r], S[r], G[r], LO[r], HI[r], EPS[r], frozen[r], out_perr[r], out_serr[r], out_cmd[r], out_wrench[r],
                      out_state[r])
        steps[r] = st
        codes[r] = cd
