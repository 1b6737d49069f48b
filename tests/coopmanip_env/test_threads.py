"""The chunked thread runner used by the batched environment and the batched closed-loop runner."""

import numpy as np
import pytest

from coopmanip_env._threads import ChunkRunner, thread_count
from coopmanip_env.compiled.jit import njit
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


@njit
def _scaled_rows(x, table, which, scratch, out):
    """out[b] = table[which[b], 0] * x[b], through a scratch entry (written by every chunk)."""
    for b in range(x.shape[0]):
        scratch[0] = table[which[b], 0]
        out[b] = scratch[0] * x[b]
    return x.shape[0]


def test_arguments_named_by_parameter_name():
    x = np.arange(8.0)
    table = np.array([[2.0], [3.0]])
    which = np.array([0, 1, 0, 1, 1, 0, 0, 1])
    scratch = np.zeros(1)
    out = np.zeros(8)
    runner = ChunkRunner(_scaled_rows, 8, 2, shared=("scratch",), whole=("table",))
    assert runner.shared == {3} and runner.whole == {1}
    assert runner(x, table, which, scratch, out) == [4, 4]
    np.testing.assert_array_equal(out, table[which, 0] * x)
    assert scratch[0] == 0.0  # each chunk wrote its own copy
    runner.close()
    with pytest.raises(ValueError, match="no parameter 'nope'"):
        ChunkRunner(_scaled_rows, 8, 2, shared=("nope",))


def test_a_copied_runner_starts_its_own_threads():
    import copy
    import pickle

    runner = ChunkRunner(_cumulate, 10, 2, shared=("offset",))
    x, offset = np.arange(10.0), np.array([1.0])
    out = np.zeros(10)
    runner(x, 3.0, out, offset)  # threads started
    for clone in (pickle.loads(pickle.dumps(runner)), copy.deepcopy(runner)):
        out2 = np.zeros(10)
        assert clone(x, 3.0, out2, offset) == [5, 5]
        np.testing.assert_array_equal(out2, out)
        clone.close()
    runner.close()
