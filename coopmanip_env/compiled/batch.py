"""The batched step (compiled): every copy of a batch through the one-copy plant step."""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.jit import njit
from coopmanip_env.compiled.plant import (
    transition_into,
)

#: op codes of the batch kernel
_SKIP, _STEP = 0, 1


@njit
def _batch_step(
    op, params, x, lam, next_fault, fault_times, fault_agents, fault_lams, k, max_steps, actions, noise, noise_pos, noisy,
    zero, ref_given, wrenches, obs, diag, rewards, codes, truncated, work,
):
    """Step every copy b with ``op[b] == 1`` (see :class:`BatchedCoopManip`); 0, or ``-1 - (b N + i)``
    for the first non-finite action (copy b, agent i; nothing is stepped then)."""
    B = op.shape[0]
    n = actions.shape[1]
    for b in range(B):
        if op[b] == _STEP:
            for i in range(n):
                for j in range(6):
                    if not np.isfinite(actions[b, i, j]):
                        return -1 - (b * n + i)
    for b in range(B):
        if op[b] != _STEP:
            continue
        if noisy[b]:
            z = noise[b, noise_pos[b]]
            noise_pos[b] += 1
        else:
            z = zero
        code, r = transition_into(params[b], x[b], lam[b], next_fault[b], fault_times[b], fault_agents[b], fault_lams[b],
                                  k[b], actions[b], z, ref_given, wrenches[b], obs[b], diag[b], work)
        k[b] += 1
        rewards[b] = r
        codes[b] = code
        truncated[b] = code == 0 and k[b] >= max_steps[b]
    return 0
