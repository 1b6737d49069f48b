"""Controllers behave like values: pickle and deepcopy, before, during and after an episode,
give an independent object that continues bit for bit like the original.

(Every array of a controller is a view of its law state; a copy is rebuilt by its constructor and
given the state vector, so the views share one buffer again.)
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from controllers.direct import DirectGains
from controllers.registry import make_controller
from controllers.runner import simulate
from coopmanip_env.env import CoopManipEnv

CONTROLLERS = ["indirect", "direct", "direct-noproj", "nominal"]
COPIES = {"pickle": lambda c: pickle.loads(pickle.dumps(c)), "deepcopy": copy.deepcopy}
KW = dict(duration=3.0)  # paper-3 (noise, saturation) for 300 steps


def drive(env: CoopManipEnv, lead, others, obs, steps: int | None = None):
    """Step ``env`` with ``lead``'s actions; every controller of ``others`` must act identically.
    Returns the last observations (None once the episode ended)."""
    k = 0
    while env.agents and (steps is None or k < steps):
        act = lead(obs)
        for c in others:
            other = c(obs)
            for name in act:
                assert np.array_equal(act[name], other[name]), f"step {k}, {name}: {act[name]} != {other[name]}"
        obs, *_ = env.step(act)
        k += 1
    assert all(np.array_equal(lead.state, c.state) for c in others)
    return obs if env.agents else None


def start(controller: str, seed: int = 0, **kw):
    env = CoopManipEnv("paper-3", **{**KW, **kw})
    obs, infos = env.reset(seed=seed)
    return env, make_controller(controller, env), obs, infos


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_copy_of_an_unused_controller_runs_the_same_episode(controller, how):
    env, ctrl, obs, infos = start(controller)
    twin = COPIES[how](ctrl)
    for c in (ctrl, twin):
        c.reset(obs, infos)
    drive(env, ctrl, [twin], obs)


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_copy_made_during_an_episode_continues_it(controller, how):
    env, ctrl, obs, infos = start(controller)
    ctrl.reset(obs, infos)
    obs = drive(env, ctrl, [], obs, steps=150)
    twin = COPIES[how](ctrl)
    assert twin.steps == ctrl.steps == 150 and np.array_equal(twin.state, ctrl.state)
    if controller == "indirect":
        assert all(np.array_equal(a, b) for a, b in zip(twin.leader.last_messages, ctrl.leader.last_messages, strict=True))
    drive(env, ctrl, [twin], obs)


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_copy_of_a_used_controller_runs_a_fresh_episode_after_reset(controller, how):
    """After a whole episode, copy and reset: the copy, the original and a new controller run the
    same next episode (nothing of the last one survives a reset)."""
    env, ctrl, obs, infos = start(controller)
    ctrl.reset(obs, infos)
    drive(env, ctrl, [], obs)
    twin = COPIES[how](ctrl)
    env2, fresh, obs, infos = start(controller, seed=7)
    for c in (ctrl, twin, fresh):
        c.reset(obs, infos)
    drive(env2, fresh, [ctrl, twin], obs)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_copies_are_independent(controller):
    env, ctrl, obs, infos = start(controller)
    ctrl.reset(obs, infos)
    obs = drive(env, ctrl, [], obs, steps=50)
    twin = copy.deepcopy(ctrl)
    before = ctrl.state.copy()
    twin(obs)
    twin.team[0].s[:] = 0.0
    assert np.array_equal(ctrl.state, before) and ctrl.steps == 50 and twin.steps == 51
    assert not np.shares_memory(twin.state, ctrl.state) and not np.shares_memory(twin.params, ctrl.params)


@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copy_keeps_the_controllers_alarm(how):
    """direct-noproj with an absurd gain: every agent's first update is rejected; the copy keeps
    the alarm, the frozen estimates and goes on frozen."""
    env = CoopManipEnv("paper-1", duration=1.0, initial_twist=(0.5, 0, 0, 0, 0, 0.5))
    ctrl = make_controller("direct-noproj", env, gains=DirectGains(projection=False, gamma=1e12))
    obs, infos = env.reset(seed=0)
    ctrl.reset(obs, infos)
    obs = drive(env, ctrl, [], obs, steps=5)
    assert ctrl.diverged and ctrl.alarm.startswith("agent 0 at t = 0.010 s")
    twin = COPIES[how](ctrl)
    assert twin.alarm == ctrl.alarm and [a.divergence_time for a in twin.team] == [a.divergence_time for a in ctrl.team]
    drive(env, ctrl, [twin], obs)


@pytest.mark.parametrize("controller", ["indirect", "direct"])
def test_a_copy_of_a_controller_after_a_compiled_run_continues(controller):
    """simulate(instance) advances the instance's own state; a copy of it then continues."""
    env = CoopManipEnv("paper-3", duration=2.0)
    ctrl = make_controller(controller, env)
    simulate("paper-3", ctrl, seed=3, duration=1.0)
    twin = pickle.loads(pickle.dumps(ctrl))
    assert twin.steps == ctrl.steps == 100
    obs, infos = env.reset(seed=3)
    ref = make_controller(controller, env)
    ref.reset(obs, infos)
    obs = drive(env, ref, [], obs, steps=100)
    drive(env, ref, [ctrl, twin], obs)
