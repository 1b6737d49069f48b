"""The simulator's compiled steps: one copy with its noise stream, and a batch of copies.

Both are :func:`copy_step` (inlined): the plant step of :mod:`coopmanip_env.compiled.plant` for one
copy, reading that copy's next measurement-noise row from its buffer and advancing its step
counter. :func:`step_one` is the entry of :class:`coopmanip_env.simulator.Simulator` (the
PettingZoo environment), :func:`batch_step` that of :class:`coopmanip_env.simulator.BatchedSimulator`.
The Python side (:mod:`coopmanip_env.simulator`) refills a noise buffer before it runs out.
"""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.jit import njit, njit_inline
from coopmanip_env.compiled.plant import (
    STEP_WORK,
    is_noisy,
    step_dt,
    step_unchecked,
    validate_commands,
)
from coopmanip_env.compiled.views import row_view

#: op codes of :func:`batch_step`
SKIP, STEP = 0, 1


@njit_inline
def copy_step(
    params: np.ndarray, traj: np.ndarray, faults: np.ndarray, state: np.ndarray, b: int, k: np.ndarray, noise: np.ndarray,
    noise_pos: np.ndarray, u: np.ndarray, wrenches: np.ndarray, obs: np.ndarray, diag: np.ndarray, work: np.ndarray,
    checked: bool,
) -> tuple:
    """One step of copy b (its :class:`~coopmanip_env.compiled.plant.PlantArrays` given as the
    four arrays): the plant step at step ``k[b]`` with the noise row ``noise[b, noise_pos[b]]``
    of its buffer (B, NOISE_BLOCK, 12) (a noiseless copy reads its row 0, zeros, and does not
    advance), then ``k[b]`` and ``noise_pos[b]`` advanced. The caller refills the buffer before
    it runs out (``noise_pos[b] < NOISE_BLOCK``: the row is not range-checked here).
    ``checked``: refuse non-finite actions as :func:`~coopmanip_env.compiled.plant.plant_step`
    does (False: the caller has checked them).
    Returns ``(code, reward)``; a refused action (code < 0) changes nothing.
    """
    if checked:  # what plant_step checks first
        bad = validate_commands(u)
        if bad >= 0:
            return -1 - bad, 0.0
    pos = noise_pos[b]
    code, r = step_unchecked(params, traj, faults, state, k[b], u, noise[b, pos], wrenches, obs, diag, work)
    k[b] += 1
    if is_noisy(params):
        noise_pos[b] = pos + 1
    return code, r


@njit_inline
def truncated_at(code: int, k: int, max_steps: int) -> bool:
    """The episode was truncated: ``k`` steps done, the horizon ``max_steps`` reached, no termination."""
    return code == 0 and k >= max_steps


@njit
def step_one(
    params: np.ndarray, traj: np.ndarray, faults: np.ndarray, state: np.ndarray, k: np.ndarray, max_steps: int,
    noise: np.ndarray, noise_pos: np.ndarray, u: np.ndarray, wrenches: np.ndarray, obs: np.ndarray, diag: np.ndarray,
) -> tuple:
    """:func:`copy_step` of one copy given as its arrays (``k``, ``noise_pos`` (1,), ``noise``
    (1, NOISE_BLOCK, 12): a batch of one; flat arguments, since a NamedTuple argument costs
    ~1.5 us more to dispatch from Python).

    Returns ``(code, reward, truncated, t)`` with ``t = k[0] dt`` the time after the step [s].
    """
    code, r = copy_step(params, traj, faults, state, 0, k, noise, noise_pos, u, wrenches, obs, diag, np.empty(STEP_WORK),
                        True)
    return code, r, truncated_at(code, k[0], max_steps), k[0] * step_dt(params)


@njit
def batch_step(
    op: np.ndarray, params: np.ndarray, traj: np.ndarray, traj_of: np.ndarray, faults: np.ndarray, state: np.ndarray,
    k: np.ndarray, max_steps: np.ndarray, actions: np.ndarray, noise: np.ndarray, noise_pos: np.ndarray,
    wrenches: np.ndarray, obs: np.ndarray, diag: np.ndarray, rewards: np.ndarray, codes: np.ndarray,
    truncated: np.ndarray, work: np.ndarray,
) -> int:
    """:func:`copy_step` of every copy b with ``op[b] == STEP`` (arrays with a leading copy axis;
    copy b's trajectory is row ``traj_of[b]`` of ``traj``, read through an unchecked view so that
    threads sharing that array do not share reference counts; ``work`` one step's scratch).

    Returns 0, or ``-1 - (b N + i)`` for the first non-finite action (copy b, agent i): then
    nothing is stepped.
    """
    B = op.shape[0]
    n = actions.shape[1]
    for b in range(B):
        if op[b] == STEP:
            bad = validate_commands(actions[b])
            if bad >= 0:
                return -1 - (b * n + bad)
    for b in range(B):
        if op[b] != STEP:
            continue
        code, r = copy_step(params[b], row_view(traj, traj_of[b]), faults[b], state[b], b, k, noise, noise_pos, actions[b],
                            wrenches[b], obs[b], diag[b], work, False)
        rewards[b] = r
        codes[b] = code
        truncated[b] = truncated_at(code, k[b], max_steps[b])
    return 0
