"""PettingZoo conformance of the environment over a small parameter grid (STYLE, Tests).

Grid: N in {1, 4, 6} x faults on/off x normalized actions on/off, each with a short episode
(0.3 s at dt = 0.01: 30 steps) so the whole grid runs in seconds. The faults of the grid fall
inside the episode, one on the control grid and one between two control instants.
"""

from __future__ import annotations

import functools
import itertools
import pickle

import gymnasium
import matplotlib
import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test, state_test

import coopmanip_env
from coopmanip_env import coopmanip_v0
from coopmanip_env.observation import OBS_DIM
from coopmanip_env.scenario import FaultEvent

matplotlib.use("Agg")  # headless: the "human" mode draws into a non-interactive backend

DURATION = 0.3

# PettingZoo warns that unbounded boxes are "probably too low/high": raw wrenches and the state
# are unbounded by design (normalized actions are offered for RL)
pytestmark = pytest.mark.filterwarnings("ignore:.*space value is.*infinity:UserWarning")


def _kwargs(n, faults, normalized):
    kw = {"n_agents": n, "duration": DURATION, "faults": ()}
    if faults:
        kw["faults"] = (FaultEvent(0.1, 0, 0.4), FaultEvent(0.155, n - 1, (0.3, 0.5, 1.0, 0.3, 0.5, 1.0)))
        kw["force_limit"] = 0.8
    if normalized:
        kw["action_mode"] = "normalized"
        kw["action_scale"] = (2.0, 0.5)
    return kw


GRID = list(itertools.product([1, 4, 6], [False, True], [False, True]))
IDS = [f"N{n}-{'faults' if f else 'healthy'}-{'norm' if z else 'raw'}" for n, f, z in GRID]


@pytest.mark.parametrize("n, faults, normalized", GRID, ids=IDS)
def test_parallel_api(n, faults, normalized):
    env = coopmanip_v0.parallel_env("paper-1", **_kwargs(n, faults, normalized))
    parallel_api_test(env, num_cycles=100)


@pytest.mark.parametrize("n, faults, normalized", GRID, ids=IDS)
def test_aec_api(n, faults, normalized):
    """The AEC test also checks that observations lie in their space with its dtype."""
    api_test(coopmanip_v0.env("paper-1", **_kwargs(n, faults, normalized)), num_cycles=100)


@pytest.mark.parametrize("n, faults, normalized", GRID, ids=IDS)
def test_parallel_seed(n, faults, normalized):
    parallel_seed_test(functools.partial(coopmanip_v0.parallel_env, "paper-1", **_kwargs(n, faults, normalized)), num_cycles=20)


@pytest.mark.parametrize("n, faults", [(1, False), (4, True), (6, True)])
def test_state(n, faults):
    kw = _kwargs(n, faults, False)
    state_test(coopmanip_v0.env("paper-1", **kw), coopmanip_v0.parallel_env("paper-1", **kw), num_cycles=10)


def test_max_cycles():
    max_cycles_test(coopmanip_v0)


@pytest.mark.parametrize("n, faults", [(1, False), (4, True)])
def test_render(n, faults):
    render_test(functools.partial(coopmanip_v0.env, "paper-1", **_kwargs(n, faults, False)))


def test_observations_in_space_and_dtype_over_an_episode():
    env = coopmanip_v0.parallel_env("paper-3", **_kwargs(4, True, True))
    obs, _ = env.reset(seed=3)
    steps = 0
    while env.agents:
        for a, o in obs.items():
            assert o.dtype == np.float64 and o.shape == (OBS_DIM,)
            assert env.observation_space(a).contains(o)
        obs, rewards, terms, truncs, _infos = env.step({a: env.action_space(a).sample() for a in env.agents})
        steps += 1
        for a in env.possible_agents:
            assert isinstance(rewards[a], float) and rewards[a] <= 0.0
    assert steps == round(DURATION / 0.01)
    assert all(truncs.values()) and not any(terms.values())  # the horizon is a truncation


def test_spaces_are_the_same_object_each_call():
    env = coopmanip_v0.parallel_env("paper-1", n_agents=3)
    for a in env.possible_agents:
        assert env.action_space(a) is env.action_space(a)
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_spaces[a]
    # distinct agents get distinct objects (seeding one must not seed the others)
    spaces = [env.action_space(a) for a in env.possible_agents]
    assert len({id(s) for s in spaces}) == len(spaces)
    assert isinstance(env.state_space, gymnasium.spaces.Box) and env.state_space.shape == (13,)
    raw = coopmanip_v0.parallel_env("paper-1").action_space("agent_0")
    norm = coopmanip_v0.parallel_env("paper-1", action_mode="normalized").action_space("agent_0")
    assert np.all(np.isinf(raw.high)) and np.all(norm.high == 1.0) and np.all(norm.low == -1.0)


def test_metadata_and_factories():
    assert coopmanip_v0.raw_env.metadata["name"] == "coopmanip_v0"
    env = coopmanip_v0.parallel_env()
    assert env.metadata["name"] == "coopmanip_v0"
    assert env.unwrapped.metadata["render_modes"] == ["human", "rgb_array"]
    assert coopmanip_env.parallel_env is coopmanip_v0.parallel_env
    aec = coopmanip_v0.env(n_agents=2)
    assert aec.unwrapped.metadata["name"] == "coopmanip_v0"
    assert aec.possible_agents == ["agent_0", "agent_1"]


def _rollout(env, seed, n_steps, action_seed=5):
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    out = [np.stack([obs[a] for a in env.possible_agents])]
    for _ in range(n_steps):
        acts = {a: rng.normal(size=6) for a in env.agents}
        obs, rew, *_ = env.step(acts)
        out.append(np.stack([obs[a] for a in env.possible_agents]))
        out.append(np.array([rew[a] for a in env.possible_agents])[:, None].repeat(OBS_DIM, axis=1))
    return np.concatenate(out), env.state()


@pytest.mark.parametrize("scenario", ["paper-1", "paper-3"])
def test_pickle_round_trip(scenario):
    env = coopmanip_v0.parallel_env(scenario, n_agents=4, duration=1.0, faults=(FaultEvent(0.05, 2, 0.5),))
    env.reset(seed=1)
    env.step({a: np.ones(6) for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    assert clone.config == env.config
    assert clone.possible_agents == env.possible_agents
    a, sa = _rollout(env, 11, 20)
    b, sb = _rollout(clone, 11, 20)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sa, sb)
    # pickling a rendering environment works too (the renderer is created lazily)
    renv = coopmanip_v0.parallel_env(scenario, render_mode="rgb_array", duration=1.0)
    renv.reset(seed=0)
    frame = renv.render()
    rclone = pickle.loads(pickle.dumps(renv))
    rclone.reset(seed=0)
    np.testing.assert_array_equal(rclone.render(), frame)
    renv.close()
    rclone.close()


def test_render_without_mode_warns_and_returns_none():
    env = coopmanip_v0.parallel_env(duration=1.0)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="render_mode"):
        coopmanip_v0.parallel_env(render_mode="ansi")
    with pytest.raises(ValueError, match="max_cycles"):
        coopmanip_v0.parallel_env(max_cycles=0)
    with pytest.raises(ValueError, match="n_agnets"):
        coopmanip_v0.parallel_env(n_agnets=3)


def test_max_cycles_caps_the_horizon_as_truncation():
    env = coopmanip_v0.parallel_env("paper-1", max_cycles=7, duration=1.0)
    env.reset(seed=0)
    for _ in range(7):
        _, _, terms, truncs, _ = env.step({a: np.zeros(6) for a in env.agents})
    assert all(truncs.values()) and not any(terms.values()) and env.agents == []
    assert env.time == pytest.approx(0.07)
