"""Malformed actions and misuse of the episode protocol are rejected without side effects;
diverging runs end with a reason and never hand out NaN observations."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip_env import ActionError, EpisodeEndedError, coopmanip_v0

GOOD = np.array([0.1, -0.2, 0.05, 0.01, -0.02, 0.03])


def _env(**kw):
    kw.setdefault("duration", 1.0)
    return coopmanip_v0.parallel_env("paper-3", **kw)


def _good(env):
    return {a: GOOD * (i + 1) for i, a in enumerate(env.possible_agents)}


def _with(env, agent, value):
    acts = _good(env)
    acts[agent] = value
    return acts


def _bad_cases(env):
    """(label, actions, agent or field the message must name)."""
    a1 = "agent_1"
    nan = GOOD.copy()
    nan[3] = np.nan
    pinf = GOOD.copy()
    pinf[0] = np.inf
    ninf = GOOD.copy()
    ninf[5] = -np.inf
    missing = _good(env)
    del missing["agent_2"]
    unknown = _good(env)
    unknown["agent_9"] = GOOD
    renamed = _good(env)
    renamed["robot_3"] = renamed.pop("agent_3")
    return [
        ("nan", _with(env, a1, nan), a1),
        ("+inf", _with(env, a1, pinf), a1),
        ("-inf", _with(env, a1, ninf), a1),
        ("nan list", _with(env, a1, [float("nan")] * 6), a1),
        ("short", _with(env, a1, GOOD[:5]), a1),
        ("long", _with(env, a1, np.r_[GOOD, 0.0]), a1),
        ("2-d", _with(env, a1, GOOD[None, :]), a1),
        ("scalar", _with(env, a1, 1.0), a1),
        ("none", _with(env, a1, None), a1),
        ("strings", _with(env, a1, np.array(["0.1"] * 6)), a1),
        ("string", _with(env, a1, "0.1 0.2 0.3 0 0 0"), a1),
        ("complex", _with(env, a1, GOOD.astype(complex)), a1),
        ("object", _with(env, a1, np.array(list(GOOD), dtype=object)), a1),
        ("bool", _with(env, a1, np.ones(6, dtype=bool)), a1),
        ("dict value", _with(env, a1, {"f": GOOD[:3]}), a1),
        ("missing agent", missing, "agent_2"),
        ("unknown agent", unknown, "agent_9"),
        ("renamed agent", renamed, "robot_3"),
        ("empty dict", {}, "agent_0"),
        ("list", [GOOD] * 4, "dict"),
        ("array", np.tile(GOOD, (4, 1)), "dict"),
        ("none actions", None, "dict"),
    ]


CASE_LABELS = [c[0] for c in _bad_cases(coopmanip_v0.parallel_env("paper-3", duration=1.0))]


def _snapshot(env):
    return env.state(), env.time, list(env.agents)


@pytest.mark.parametrize("label", CASE_LABELS)
def test_bad_action_raises_names_the_culprit_and_changes_nothing(label):
    env, twin = _env(), _env()
    env.reset(seed=3)
    twin.reset(seed=3)
    for e in (env, twin):
        e.step(_good(e))
    before = _snapshot(env)
    _, acts, needle = next(c for c in _bad_cases(env) if c[0] == label)
    with pytest.raises(ActionError, match=needle) as info:
        env.step(acts)
    assert isinstance(info.value, ValueError)
    after = _snapshot(env)
    np.testing.assert_array_equal(after[0], before[0])
    assert after[1] == before[1] and after[2] == before[2]
    # the next valid step gives what the untouched twin gives (no noise draw was consumed,
    # no fault or time advanced)
    o1, r1, _, _, i1 = env.step(_good(env))
    o2, r2, _, _, i2 = twin.step(_good(twin))
    for a in env.possible_agents:
        np.testing.assert_array_equal(o1[a], o2[a])
        assert r1[a] == r2[a]
        np.testing.assert_array_equal(i1[a]["produced"], i2[a]["produced"])
    np.testing.assert_array_equal(env.state(), twin.state())


def test_non_finite_normalized_action_is_rejected_not_clipped():
    env = _env(action_mode="normalized")
    env.reset(seed=0)
    acts = _good(env)
    acts["agent_0"] = np.array([np.inf, 0, 0, 0, 0, 0])
    with pytest.raises(ActionError, match="agent_0"):
        env.step(acts)


def test_accepted_numeric_forms_are_equivalent():
    """Lists, tuples, float32 and integer arrays are converted; the result equals float64 input."""
    ref_env = _env(sensor_noise_std=0.0)
    ref_env.reset(seed=0)
    ints = np.array([1, -2, 0, 0, 1, 0])
    ref = ref_env.step({a: ints.astype(np.float64) for a in ref_env.possible_agents})[0]
    for conv in (list, tuple, lambda x: x.astype(np.float32), lambda x: x.astype(np.int32), lambda x: x):
        env = _env(sensor_noise_std=0.0)
        env.reset(seed=0)
        obs = env.step({a: conv(ints) for a in env.possible_agents})[0]
        for a in env.possible_agents:
            np.testing.assert_array_equal(obs[a], ref[a])


def test_caller_arrays_are_not_modified_or_aliased():
    env = _env(action_mode="normalized")
    env.reset(seed=0)
    acts = {a: np.array([2.0, -3.0, 0.5, 0.0, 0.0, 0.0]) for a in env.possible_agents}
    keep = {a: v.copy() for a, v in acts.items()}
    infos = env.step(acts)[4]
    for a in env.possible_agents:
        np.testing.assert_array_equal(acts[a], keep[a])  # clipping happened on a copy
    np.testing.assert_array_equal(infos["agent_0"]["commanded"], [1.0, -1.0, 0.5, 0.0, 0.0, 0.0])


def test_step_before_reset():
    env = _env()
    with pytest.raises(EpisodeEndedError, match="reset"):
        env.step(_good(env))
    assert isinstance(EpisodeEndedError("x"), RuntimeError)
    env.reset(seed=0)
    env.step(_good(env))  # fine afterwards


def test_render_before_reset():
    env = _env(render_mode="rgb_array")
    with pytest.raises(EpisodeEndedError, match="reset"):
        env.render()
    env.reset(seed=0)
    assert env.render().ndim == 3
    env.close()


def test_step_after_truncation():
    env = _env(duration=0.05)
    env.reset(seed=0)
    for _ in range(5):
        _, _, terms, truncs, _ = env.step(_good(env))
    assert all(truncs.values()) and not any(terms.values())
    assert env.agents == []
    state, t = env.state(), env.time
    with pytest.raises(EpisodeEndedError, match="reset"):
        env.step(_good(env))
    np.testing.assert_array_equal(env.state(), state)
    assert env.time == t
    env.reset(seed=0)
    assert env.agents == env.possible_agents


@pytest.mark.parametrize(
    "label, wrench, reason",
    [
        ("force", [1e3, 0, 0, 0, 0, 0], "position error"),
        ("fast force", [1e4, 0, 0, 0, 0, 0], "speed"),
        ("torque", [0, 0, 0, 0, 0, 3e3], "speed"),
        # the grasps are off the centre of mass: a huge force also spins the body, w x (w x c) overflows
        ("huge force", [1e200, -1e200, 1e200, 0, 0, 0], "non-finite"),
        ("huge torque", [0, 0, 0, 1e300, 1e300, -1e300], "non-finite"),
    ],
)
def test_diverging_run_terminates_with_a_reason_and_finite_observations(label, wrench, reason):
    env = coopmanip_v0.parallel_env("paper-1", duration=10.0)
    obs, _ = env.reset(seed=0)
    acts = {a: np.array(wrench, dtype=float) for a in env.possible_agents}
    steps = 0
    while env.agents:
        last_state = env.state()
        obs, rew, terms, truncs, infos = env.step(acts)
        steps += 1
        for a in env.possible_agents:
            assert np.all(np.isfinite(obs[a])), f"{label}: non-finite observation at step {steps}"
            assert not np.isnan(rew[a])
        assert np.all(np.isfinite(env.state()))
        assert steps < 1000, "no termination"
    assert all(terms.values()) and not any(truncs.values())
    for a in env.possible_agents:
        assert reason in infos[a]["termination_reason"]
    if reason == "non-finite":
        np.testing.assert_array_equal(env.state(), last_state)  # the last finite state is kept
    with pytest.raises(EpisodeEndedError):
        env.step(acts)
    # a reset recovers a healthy episode
    obs, _ = env.reset(seed=0)
    assert all(np.all(np.isfinite(o)) for o in obs.values())
    env.step({a: np.zeros(6) for a in env.possible_agents})
