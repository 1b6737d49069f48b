"""Copies that continue: ``pickle`` and ``copy.deepcopy`` of every face of the simulator.

A copy taken before, during or after an episode must continue bit for bit like the original:
the same observations, rewards, terminations, truncations and infos for the next 500+ steps
(with a fault, saturation and sensor noise inside them), and the same generator state (an
unseeded reset afterwards draws the same noise and initial pose). Covered: the PettingZoo
parallel environment, its AEC wrapper, the batched core (serial, and threaded after a threaded
step), the Gymnasium vector env.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from coopmanip_env import FaultEvent, coopmanip_v0, make_scenario
from coopmanip_env.vector import BatchedCoopManip, CoopManipVectorEnv

STEPS = 520
# saturation, noise, a random initial pose (draws from the generator) and faults inside a control
# period both before and after the copy point; random actions do not track the reference, so
# the termination bounds are wide enough for the whole continuation
KW = dict(duration=12.0, max_position_error=1e3, max_speed=1e3, initial_pose_noise_std=0.01,
          faults=(FaultEvent(0.505, 1, 0.3), FaultEvent(3.333, 3, (0.3, 0.5, 1.0, 0.3, 0.5, 1.0))))
COPIERS = {"pickle": lambda obj: pickle.loads(pickle.dumps(obj)), "deepcopy": copy.deepcopy}


def _same(a, b, where: str) -> None:
    """Bit for bit (bytes, so -0.0 != 0.0 and NaN == NaN), recursing into dicts and sequences."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (u, v) in enumerate(zip(a, b, strict=True)):
            _same(u, v, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, where
        if a.dtype == object:  # e.g. the vector env's final observations
            _same(list(a.ravel()), list(b.ravel()), where)
        else:
            assert a.tobytes() == b.tobytes(), where
    else:
        assert type(a) is type(b) and (a == b or (a != a and b != b)), f"{where}: {a!r} != {b!r}"


def _parallel_rollout(env, n_steps: int, action_seed: int) -> list:
    """``n_steps`` steps (resetting without a seed whenever the episode ends); every output."""
    rng = np.random.default_rng(action_seed)
    out = []
    for _ in range(n_steps):
        if not env.agents:
            out.append(("reset", env.reset()))
        acts = {a: 0.4 * rng.standard_normal(6) for a in env.agents}
        out.append(("step", env.step(acts), env.state()))
    return out


def _generator_state(env) -> dict:
    return env.np_random.bit_generator.state


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("when", ["before_reset", "after_reset", "mid_episode", "after_end"])
def test_parallel_env_copy_continues(how, when):
    env = coopmanip_v0.parallel_env("paper-3", **KW)
    if when != "before_reset":
        env.reset(seed=7)
    if when in ("mid_episode", "after_end"):
        rng = np.random.default_rng(1)
        while env.agents and (when == "after_end" or env.time < 0.3):
            env.step({a: 0.4 * rng.standard_normal(6) for a in env.agents})
    clone = COPIERS[how](env)
    assert clone.agents == env.agents and clone.time == env.time
    _same(clone.state(), env.state(), "state")
    if when == "before_reset":  # a fresh environment: both start with the same unseeded generator
        _same(env.reset(), clone.reset(), "first reset")
    a = _parallel_rollout(env, STEPS, action_seed=2)
    b = _parallel_rollout(clone, STEPS, action_seed=2)
    _same(a, b, "rollout")
    assert _generator_state(env) == _generator_state(clone)
    _same(env.reset(), clone.reset(), "unseeded reset after the rollout")


def test_the_continuation_covers_what_it_claims():
    """Guard against a vacuous copy test: after the copy point the run has a fault, saturation,
    noise and an episode end followed by an unseeded reset."""
    env = coopmanip_v0.parallel_env("paper-3", **dict(KW, duration=4.0))
    env.reset(seed=7)
    rollout = _parallel_rollout(env, 450, action_seed=2)
    steps = [r[1] for r in rollout if r[0] == "step"]
    assert any(r[0] == "reset" for r in rollout)
    infos = [s[4]["agent_3"] for s in steps]
    before = [i for i in infos if i["t"] < 3.333]
    after = [i for i in infos if i["t"] > 3.34]
    assert before and after
    np.testing.assert_array_equal(before[-1]["delivered"], before[-1]["produced"])
    np.testing.assert_allclose(after[-1]["delivered"], np.array([0.3, 0.5, 1.0, 0.3, 0.5, 1.0]) * after[-1]["produced"])
    assert max(np.abs(i["produced"]).max() for i in infos) == 0.5  # saturated
    assert any(np.any(i["dead_zone"] != 0) for i in infos)


def _aec_rollout(env, n_steps: int, action_seed: int) -> list:
    rng = np.random.default_rng(action_seed)
    out = []
    for _ in range(n_steps):
        if not env.agents:
            env.reset()
            out.append("reset")
        agent = env.agent_selection
        obs, rew, term, trunc, info = env.last()
        out.append((agent, obs, rew, term, trunc, info))
        env.step(None if term or trunc else 0.4 * rng.standard_normal(6))
    return out


@pytest.mark.parametrize("how", sorted(COPIERS))
def test_aec_env_copy_continues(how):
    env = coopmanip_v0.env("paper-3", **dict(KW, duration=2.0))
    env.reset(seed=3)
    _aec_rollout(env, 37, action_seed=4)  # mid-cycle: some agents have acted in this step
    clone = COPIERS[how](env)
    _same(_aec_rollout(env, 4 * STEPS, action_seed=5), _aec_rollout(clone, 4 * STEPS, action_seed=5), "aec rollout")


def _batched_rollout(core, n_steps: int, action_seed: int) -> list:
    """Steps with random actions; ended copies are reset (their streams continue)."""
    rng = np.random.default_rng(action_seed)
    out = []
    for _ in range(n_steps):
        obs, rew, term, trunc = core.step(0.4 * rng.standard_normal((core.num_envs, core.n_agents * 6)))
        out.append((obs.copy(), rew, term, trunc, core.wrenches, core.position_error, core.codes.copy()))
        done = np.flatnonzero(term | trunc)
        if done.size:
            core.reset_copies(done, None, obs)
            out.append(obs.copy())
    return out


def _batch_configs():
    return [make_scenario("paper-3", **KW),
            make_scenario("paper-2", **dict(KW, duration=1.5)),  # ends (truncation) inside the continuation
            make_scenario("paper-1", duration=2.0, max_position_error=0.02, initial_twist=(0.05, 0, 0, 0, 0, 0.01))]


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("when", ["before_reset", "mid_episode", "after_end"])
def test_batched_core_copy_continues(how, threads, when, monkeypatch):
    import coopmanip_env.simulator as simulator

    monkeypatch.setattr(simulator, "MIN_COPIES_PER_THREAD", 1)  # threads even for 3 copies
    core = BatchedCoopManip(configs=_batch_configs(), parallel=threads)
    if when != "before_reset":
        core.reset(seed=11)
        rng = np.random.default_rng(6)
        for _ in range(40 if when == "mid_episode" else 160):  # copy 2 has terminated after 160 steps
            core.step(0.4 * rng.standard_normal((3, 24)))
        if when == "after_end":
            assert core.codes[2] != 0
    clone = COPIERS[how](core)
    assert clone.n_threads == core.n_threads
    if when == "before_reset":
        _same(core.reset(), clone.reset(), "first reset")
    _same(_batched_rollout(core, STEPS, 8), _batched_rollout(clone, STEPS, 8), "batched rollout")
    for b in range(3):
        assert core._rngs[b].bit_generator.state == clone._rngs[b].bit_generator.state
    _same(core.reset(), clone.reset(), "unseeded reset after the rollout")
    core.close()
    clone.close()


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_vector_env_copy_continues(how, mode):
    venv = CoopManipVectorEnv(configs=_batch_configs(), autoreset_mode=mode)
    venv.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(30):
        venv.step(0.4 * rng.standard_normal((3, 24)))
    clone = COPIERS[how](venv)

    def rollout(v):
        r = np.random.default_rng(9)
        return [v.step(0.4 * r.standard_normal((3, 24))) for _ in range(STEPS)]

    _same(rollout(venv), rollout(clone), "vector rollout")
    _same(venv.reset(), clone.reset(), "unseeded reset")
