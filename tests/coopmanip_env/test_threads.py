"""The chunked thread runner used by the batched environment and the batched closed-loop runner."""

import numpy as np
import pytest

from coopmanip_env.compiled.jit import njit
from coopmanip_env._threads import ChunkRunner, thread_count
from coopmanip_env.scenario import ConfigError
from coopmanip_env.vector import BatchedCoopManip


@njit
def _cumulate(x, scale, out, offset):
    for b in range(x.shape[0]):
        out[b] = scale * x[b] + offset[0]
    return x.shape[0]


def test_thread_count():
    assert thread_count(False) == 1 and thread_count(None) == 1
    assert thread_count(3) == 3
    assert thread_count(True) >= 1
    for bad in (0, -2, 1.5, "2"):
        with pytest.raises(ValueError, match="parallel"):
            thread_count(bad)
    with pytest.raises(ConfigError, match="parallel"):
        BatchedCoopManip("paper-1", 2, parallel="yes")


def test_chunks_cover_every_item_once_and_write_in_place():
    x = np.arange(10.0)
    out = np.zeros(10)
    offset = np.array([0.5])
    runner = ChunkRunner(_cumulate, 10, 3, shared=(3,))
    sizes = runner(x, 2.0, out, offset)
    assert sizes == [3, 3, 4] and sum(sizes) == 10
    np.testing.assert_array_equal(out, 2.0 * x + 0.5)
    runner.close()
    assert ChunkRunner(_cumulate, 2, 8).n_threads == 2  # never more threads than items
    assert ChunkRunner(_cumulate, 100, 4, min_chunk=40).n_threads == 2  # small batches: fewer threads
