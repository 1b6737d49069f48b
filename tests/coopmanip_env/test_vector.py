"""The batched environment (coopmanip_env.vector) against B separate PettingZoo environments.

The reference is the PettingZoo environment itself, driven the way a Gymnasium vector env drives
its sub-environments: same seeds (copy b gets seed s + b), same actions, the sub-environment is
reset without a seed when its episode ended (next step, or the same step). Every observation,
reward, termination and truncation must be the same bit for bit, over episodes with faults at
times inside a control period, saturation, sensor noise, a random initial pose (the generator
is shared by the pose and the noise) and several automatic resets.
"""

from __future__ import annotations

import subprocess
import sys

import gymnasium
import numpy as np
import pytest

import coopmanip_env
from coopmanip_env import FaultEvent, make_scenario
from coopmanip_env.observation import OBS, OBS_DIM
from coopmanip_env.vector import BatchedCoopManip, CoopManipVectorEnv

N = 4


def _configs():
    """Three copies that differ in everything a copy may differ in."""
    return [
        # saturation, a fault inside a control period, truncation at 0.5 s
        make_scenario("paper-3", duration=0.5, faults=(FaultEvent(0.105, 1, 0.3),)),
        # two faults at once, a random initial pose (draws from the noise generator), short episode
        make_scenario("paper-2", duration=0.3, initial_pose_noise_std=0.01,
                      faults=(FaultEvent(0.2, 0, 0.5), FaultEvent(0.2, 3, (0.3, 0.5, 1.0, 0.3, 0.5, 1.0)))),
        # terminations: it starts at 5 cm/s and is "lost" beyond 2 cm; delivered saturation, 3 RK4 sub-steps
        make_scenario("paper-1", duration=1.0, max_position_error=0.02, initial_twist=(0.05, 0, 0, 0, 0, 0.01),
                      saturation_mode="delivered", force_limit=0.8, physics_substeps=3),
    ]


def _flat(obs: dict) -> np.ndarray:
    return np.concatenate([obs[f"agent_{i}"] for i in range(N)])


def _env_step(env, a):
    obs, rew, term, trunc, _ = env.step({f"agent_{i}": a[6 * i : 6 * i + 6].copy() for i in range(N)})
    return _flat(obs), rew["agent_0"], term["agent_0"], trunc["agent_0"]


def _actions(rng, B):
    return 2.0 * rng.standard_normal((B, 6 * N))


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_batched_is_bit_identical_to_separate_environments(mode):
    cfgs = _configs()
    B = len(cfgs)
    venv = CoopManipVectorEnv(configs=cfgs, autoreset_mode=mode)
    assert venv.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode[mode.upper()]
    envs = [coopmanip_env.parallel_env(c) for c in cfgs]
    obs_v, _ = venv.reset(seed=10)
    for b, e in enumerate(envs):
        obs, _ = e.reset(seed=10 + b)
        assert np.array_equal(obs_v[b], _flat(obs))
    rng = np.random.default_rng(0)
    ended = np.zeros(B, dtype=bool)
    counts = {"resets": 0, "terminations": 0, "truncations": 0, "finals": 0}
    for _ in range(160):
        a = _actions(rng, B)
        ov, rv, tv, trv, info = venv.step(a)
        for b, e in enumerate(envs):
            if mode == "next_step" and ended[b]:
                o = _flat(e.reset()[0])
                r, t, tr = 0.0, False, False
                counts["resets"] += 1
            else:
                o, r, t, tr = _env_step(e, a[b])
                if mode == "same_step" and (t or tr):
                    assert info["_final_obs"][b] and np.array_equal(info["final_obs"][b], o)
                    counts["finals"] += 1
                    o = _flat(e.reset()[0])
                    counts["resets"] += 1
            counts["terminations"] += t
            counts["truncations"] += tr
            ended[b] = t or tr
            assert np.array_equal(ov[b], o) and rv[b] == r and tv[b] == t and trv[b] == tr, (b, e.time)
    # the run exercised what it should
    assert counts["resets"] >= 6 and counts["terminations"] >= 1 and counts["truncations"] >= 4
    if mode == "same_step":
        assert counts["finals"] == counts["resets"]


def test_core_seeding_semantics_match_the_environment():
    cfg = make_scenario("paper-1", duration=0.2)
    core = BatchedCoopManip(cfg, 2)
    env = coopmanip_env.parallel_env(cfg)
    o1 = core.reset(seed=5).copy()
    assert np.array_equal(o1[1].ravel(), _flat(env.reset(seed=6)[0]))
    # same seed twice: same observations; reset without a seed continues each stream
    assert np.array_equal(core.reset(seed=5), o1)
    o2 = core.reset()
    env.reset(seed=6)
    assert np.array_equal(o2[1].ravel(), _flat(env.reset()[0]))
    assert not np.array_equal(o2, o1)
    # a list of seeds
    o3 = core.reset(seed=[7, 6])
    assert np.array_equal(o3[1].ravel(), _flat(env.reset(seed=6)[0]))
    assert core.seeds == [7, 6]


def test_reset_mask_resets_only_the_chosen_copies():
    venv = CoopManipVectorEnv("paper-1", 3, duration=1.0, autoreset_mode="disabled")
    obs0, _ = venv.reset(seed=0)
    a = np.zeros((3, 6 * N))
    obs1, *_ = venv.step(a)
    obs2, _ = venv.reset(seed=0, options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(obs2[1], obs0[1])
    assert np.array_equal(obs2[0], obs1[0]) and np.array_equal(obs2[2], obs1[2])


def test_non_finite_action_names_copy_and_agent_and_changes_nothing():
    core = BatchedCoopManip("paper-1", 3, duration=1.0)
    core.reset(seed=0)
    x = core.x.copy()
    k = core.k.copy()
    a = np.zeros((3, N, 6))
    a[2, 1, 4] = np.nan
    with pytest.raises(ValueError, match=r"copy 2, agent_1 must be finite"):
        core.step(a)
    assert np.array_equal(core.x, x) and np.array_equal(core.k, k)
    with pytest.raises(ValueError, match="actions must have shape"):
        core.step(np.zeros((3, 5)))


def test_normalized_actions_are_clipped_and_scaled_as_in_the_environment():
    kw = dict(duration=0.2, action_mode="normalized", action_scale=(2.0, 0.5))
    venv = CoopManipVectorEnv("paper-1", 1, **kw)
    assert venv.single_action_space == gymnasium.spaces.Box(-1.0, 1.0, (6 * N,), np.float64)
    assert venv.single_observation_space.shape == (N * OBS_DIM,)
    env = coopmanip_env.parallel_env("paper-1", **kw)
    venv.reset(seed=1)
    env.reset(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(10):
        a = 3.0 * rng.standard_normal((1, 6 * N))  # partly outside [-1, 1]
        ov, rv, *_ = venv.step(a)
        o, r, *_ = _env_step(env, a[0])
        assert np.array_equal(ov[0], o) and rv[0] == r


@pytest.mark.slow
def test_parallel_kernel_gives_the_same_results(monkeypatch):
    import coopmanip_env.simulator as simulator

    monkeypatch.setattr(simulator, "MIN_COPIES_PER_THREAD", 1)  # threads even for 3 copies
    cfgs = _configs()
    a_rng, b_rng = np.random.default_rng(3), np.random.default_rng(3)
    serial = BatchedCoopManip(configs=cfgs)
    par = BatchedCoopManip(configs=cfgs, parallel=2)  # chunks of 1 and 2 copies, one thread each
    assert par.n_threads == 2
    assert np.array_equal(serial.reset(seed=1), par.reset(seed=1))
    for _ in range(20):
        s = serial.step(_actions(a_rng, 3))
        p = par.step(_actions(b_rng, 3))
        for u, v in zip(s, p, strict=True):
            assert np.array_equal(u, v)
    # a non-finite action in the second chunk is refused before either chunk steps
    x_before, k_before = par.x.copy(), par.k.copy()
    bad = _actions(b_rng, 3)
    bad = np.asarray(bad, dtype=float).reshape(3, -1)
    bad[2, 7] = np.nan
    with pytest.raises(ValueError, match="copy 2, agent_1"):
        par.step(bad)
    assert np.array_equal(par.x, x_before) and np.array_equal(par.k, k_before)
    par.close()


def test_importing_the_module_does_not_import_sb3():
    code = "import sys, coopmanip_env.vector; print('stable_baselines3' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.strip() == "False"


def test_any_trajectory_runs_batched_as_in_the_environment():
    """A trajectory without a compiled closed form (tabulated at the control instants), next to
    the default lemniscate in one batch: each copy is its environment bit for bit."""
    from coopmanip_env.trajectory import Reference

    class Drift:  # a slow straight line along x, turning about z at a constant rate
        def evaluate(self, t):
            c, s = np.cos(0.01 * t), np.sin(0.01 * t)
            R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            z = np.zeros(3)
            return Reference(np.array([0.02 * t, 0.0, 0.0]), R, np.array([0.02, 0.0, 0.0]), np.array([0.0, 0.0, 0.01]), z, z)

    cfgs = [make_scenario("paper-1", duration=0.3, trajectory=Drift()), make_scenario("paper-3", duration=0.3)]
    core = BatchedCoopManip(configs=cfgs)
    envs = [coopmanip_env.parallel_env(c) for c in cfgs]
    obs = core.reset(seed=3)
    for b, e in enumerate(envs):
        assert np.array_equal(obs[b].ravel(), _flat(e.reset(seed=3 + b)[0]))
    rng = np.random.default_rng(4)
    for _ in range(30):
        a = _actions(rng, 2)
        ob, rew, term, trunc = core.step(a)
        for b, e in enumerate(envs):
            o, r, t, tr = _env_step(e, a[b])
            assert np.array_equal(ob[b].ravel(), o) and rew[b] == r and term[b] == t and trunc[b] == tr
    # the drifting reference is what the copy observes (not the lemniscate of the other copy)
    p_ref = ob[0, 0, OBS.slices["p_ref"]]
    np.testing.assert_allclose(p_ref, [0.02 * 0.3, 0.0, 0.0], rtol=1e-12)
    assert trunc.all()


def test_configuration_errors():
    from coopmanip_env.scenario import ConfigError

    with pytest.raises(ConfigError, match="same n_agents"):
        BatchedCoopManip(configs=[make_scenario("paper-1"), make_scenario("paper-1", n_agents=3)])
    with pytest.raises(ConfigError, match="num_envs"):
        BatchedCoopManip("paper-1", 0)
    with pytest.raises(ConfigError, match="max_cycles"):
        BatchedCoopManip("paper-1", 1, max_cycles=0)
