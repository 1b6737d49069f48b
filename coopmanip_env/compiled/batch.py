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
from coopmanip_env.compiled.plant import STEP_WORK, PlantArrays, is_noisy, plant_step
from coopmanip_env.compiled.views import row_view

#: op codes of :func:`batch_step`
SKIP, STEP = 0, 1


@njit_inline
def copy_step(
    plant: PlantArrays, k: np.ndarray, max_steps: int, noise: np.ndarray, noise_pos: np.ndarray, u: np.ndarray,
    wrenches: np.ndarray, obs: np.ndarray, diag: np.ndarray, work: np.ndarray,
) -> tuple:
    """One step of one copy: :func:`plant_step` at step ``k[0]`` with the noise row
    ``noise[noise_pos[0]]`` of its buffer (NOISE_BLOCK, 12) (a noiseless copy reads its row 0,
    zeros, and does not advance), then ``k[0]`` and ``noise_pos[0]`` advanced.

    Returns ``(code, reward, truncated)``; ``truncated``: the episode reached ``max_steps``
    without terminating. A refused action (code < 0) changes nothing.
    """
    pos = noise_pos[0]
    if pos >= noise.shape[0]:  # the caller refills the buffer before a step; reading past it would read garbage
        raise IndexError("copy_step: the noise buffer has no row left (refill it before stepping)")
    code, r = plant_step(plant, k[0], u, row_view(noise, pos), wrenches, obs, diag, work)
    if code < 0:
        return code, r, False
    if is_noisy(plant.params):
        noise_pos[0] = pos + 1
    k[0] += 1
    return code, r, code == 0 and k[0] >= max_steps


@njit
def step_one(
    params: np.ndarray, traj: np.ndarray, faults: np.ndarray, state: np.ndarray, k: np.ndarray, max_steps: int,
    noise: np.ndarray, noise_pos: np.ndarray, u: np.ndarray, wrenches: np.ndarray, obs: np.ndarray, diag: np.ndarray,
) -> tuple:
    """:func:`copy_step` of one copy given as its arrays (one numba call with flat arguments: a
    NamedTuple argument costs ~1.5 us more to dispatch from Python)."""
    return copy_step(PlantArrays(params, traj, faults, state), k, max_steps, noise, noise_pos, u, wrenches, obs, diag,
                     np.empty(STEP_WORK))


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
            for i in range(n):
                for j in range(6):
                    if not np.isfinite(actions[b, i, j]):
                        return -1 - (b * n + i)
    for b in range(B):
        if op[b] != STEP:
            continue
        plant = PlantArrays(params[b], row_view(traj, traj_of[b]), faults[b], state[b])
        code, r, trunc = copy_step(plant, k[b : b + 1], max_steps[b], noise[b], noise_pos[b : b + 1], actions[b],
                                   wrenches[b], obs[b], diag[b], work)
        rewards[b] = r
        codes[b] = code
        truncated[b] = trunc
    return 0
