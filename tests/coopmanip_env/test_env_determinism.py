"""Whole-episode determinism with faults, saturation and sensor noise (Gymnasium's semantics).

PettingZoo's ``parallel_seed_test`` compares a single step; this restates
``gymnasium/tests/envs/test_envs.py::test_env_determinism_rollout`` for the whole episode:
paper-3 shortened to 100 s (10 000 steps; the faults at 85 s are inside it), random actions from
a seeded generator, two environments with the same seed must agree bit for bit in observations,
rewards, terminations, truncations, infos and true states.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip_env import coopmanip_v0

DURATION = 100.0
# random actions do not track the reference: widen the termination bounds so the episode runs
# through the faults at 85 s to its end
KW = {"duration": DURATION, "max_position_error": 1e3, "max_speed": 1e3}
INFO_ARRAYS = ("commanded", "produced", "delivered", "dead_zone", "p_error", "sigma_error")
INFO_SCALARS = ("t", "position_error", "orientation_error")


def _episode(env, seed, action_seed, max_steps=None):
    """Run to the end with N(0, 0.6^2) actions; everything returned as arrays."""
    names = env.possible_agents
    n = len(names)
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    rec = {"obs": [np.stack([obs[a] for a in names])], "state": [env.state()], "reward": [], "term": [], "trunc": [],
           "reasons": []}
    for key in INFO_ARRAYS:
        rec[key] = [np.stack([infos[a][key] for a in names])]
    for key in INFO_SCALARS:
        rec[key] = [[infos[a][key] for a in names]]
    k = 0
    while env.agents and (max_steps is None or k < max_steps):
        acts = 0.6 * rng.standard_normal((n, 6))
        obs, rew, term, trunc, infos = env.step({a: acts[i] for i, a in enumerate(names)})
        rec["obs"].append(np.stack([obs[a] for a in names]))
        rec["state"].append(env.state())
        rec["reward"].append([rew[a] for a in names])
        rec["term"].append([term[a] for a in names])
        rec["trunc"].append([trunc[a] for a in names])
        rec["reasons"].append(tuple(infos[a].get("termination_reason") for a in names))
        for key in INFO_ARRAYS:
            rec[key].append(np.stack([infos[a][key] for a in names]))
        for key in INFO_SCALARS:
            rec[key].append([infos[a][key] for a in names])
        assert set(infos[names[0]]) >= set(INFO_ARRAYS + INFO_SCALARS)
        k += 1
    return {key: (np.asarray(v) if key != "reasons" else v) for key, v in rec.items()}


@pytest.fixture(scope="module")
def twin_runs():
    e1 = coopmanip_v0.parallel_env("paper-3", **KW)
    e2 = coopmanip_v0.parallel_env("paper-3", **KW)
    return _episode(e1, seed=123, action_seed=7), _episode(e2, seed=123, action_seed=7)


def test_same_seed_same_episode_bit_for_bit(twin_runs):
    a, b = twin_runs
    assert a.keys() == b.keys()
    for key in a:
        if key == "reasons":
            assert a[key] == b[key]
        else:
            assert a[key].shape == b[key].shape, key
            assert a[key].dtype == b[key].dtype, key
            # bit for bit: compare the bytes, not the values (also catches -0.0 vs 0.0)
            assert a[key].tobytes() == b[key].tobytes(), f"{key} differs"


def test_the_twin_episode_covers_faults_saturation_and_noise(twin_runs):
    """Guard against a vacuous determinism test: the episode really contains what it claims."""
    a, _ = twin_runs
    steps = a["reward"].shape[0]
    assert steps == round(DURATION / 0.01)
    assert a["trunc"][-1].all() and not a["term"].any()
    t = a["t"][1:, 0]
    after = t > 85.0 + 1e-9
    # after the fault, agent_1 delivers 0.3 of what it produces; before, everything it produces
    prod, deliv = a["produced"][1:], a["delivered"][1:]
    np.testing.assert_array_equal(deliv[~after], prod[~after])
    np.testing.assert_allclose(deliv[after, 1], 0.3 * prod[after, 1], rtol=1e-15)
    np.testing.assert_allclose(deliv[after, 3], np.array([0.3, 0.5, 1.0, 0.3, 0.5, 1.0]) * prod[after, 3], rtol=1e-15)
    # saturation at 0.5 is active on a good share of the samples
    assert np.mean(np.abs(a["dead_zone"]) > 0) > 0.2
    assert np.abs(prod).max() == 0.5
    # measurement noise is present: observed position differs from the true one
    assert np.std(a["obs"][:, 0, 1:4] - a["state"][:, 0:3]) > 5e-4


def test_same_seed_twice_on_one_env():
    env = coopmanip_v0.parallel_env("paper-3", **KW)
    first = _episode(env, seed=5, action_seed=1, max_steps=300)
    second = _episode(env, seed=5, action_seed=1, max_steps=300)
    np.testing.assert_array_equal(first["obs"][0], second["obs"][0])
    for key in ("obs", "state", "reward", "delivered"):
        assert first[key].tobytes() == second[key].tobytes(), key


def test_reset_without_seed_continues_the_stream():
    e1 = coopmanip_v0.parallel_env("paper-3", **KW)
    e2 = coopmanip_v0.parallel_env("paper-3", **KW)
    ep1 = _episode(e1, seed=9, action_seed=2, max_steps=50)
    _episode(e2, seed=9, action_seed=2, max_steps=50)
    obs1, _ = e1.reset()
    obs2, _ = e2.reset()
    # the continuation is itself deterministic ...
    for a in e1.possible_agents:
        np.testing.assert_array_equal(obs1[a], obs2[a])
    # ... and is not a replay of the seeded episode (the noise stream moved on)
    assert not np.array_equal(obs1["agent_0"], ep1["obs"][0, 0])
    # a second unseeded reset moves on again
    obs1b, _ = e1.reset()
    assert not np.array_equal(obs1b["agent_0"], obs1["agent_0"])
    # while the true initial state is the same (no initial-pose noise in this scenario)
    np.testing.assert_array_equal(e1.state(), ep1["state"][0])


def test_different_seeds_differ():
    e = coopmanip_v0.parallel_env("paper-3", **KW)
    a = _episode(e, seed=1, action_seed=3, max_steps=100)
    b = _episode(e, seed=2, action_seed=3, max_steps=100)
    assert not np.array_equal(a["obs"][0], b["obs"][0])
    assert not np.array_equal(a["obs"], b["obs"])
    # the true state depends on the actions only (the plant has no process noise)
    np.testing.assert_array_equal(a["state"], b["state"])


def test_initial_pose_noise_is_seeded():
    kw = dict(KW, initial_pose_noise_std=0.05, sensor_noise_std=0.0)
    e1, e2 = coopmanip_v0.parallel_env("paper-1", **kw), coopmanip_v0.parallel_env("paper-1", **kw)
    e1.reset(seed=4)
    e2.reset(seed=4)
    np.testing.assert_array_equal(e1.state(), e2.state())
    s_first = e1.state()
    e1.reset(seed=5)
    assert not np.array_equal(e1.state(), s_first)
    e1.reset()
    s_cont = e1.state()
    e2.reset(seed=5)
    e2.reset()
    np.testing.assert_array_equal(s_cont, e2.state())


def test_unseeded_environments_differ():
    e1 = coopmanip_v0.parallel_env("paper-1", duration=1.0)
    e2 = coopmanip_v0.parallel_env("paper-1", duration=1.0)
    o1, _ = e1.reset()
    o2, _ = e2.reset()
    assert not np.array_equal(o1["agent_0"], o2["agent_0"])
