"""The single-environment RL face and what every face shares: checkers, feature layouts, shaping, randomization."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import coopmanip_env
from baselines.rl.centralized import CentralizedEnv
from baselines.rl.features import ERROR_FIELDS, FULL_FIELDS, TRACKING_FIELDS, ObservationFeatures, RewardShaping, team_errors
from baselines.rl.randomization import DomainRandomization, FaultRandomization, RandomizedParallelEnv, rl_scenario
from coopmanip_env.observation import OBS, OBS_DIM
from coopmanip_env.scenario import (
    ConfigError,
    make_scenario,
)

SHORT = {"duration": 0.3, "dt": 0.05, "physics_substeps": 1}  # 6 control steps


def _checks(env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
    return [str(w.message) for w in caught]


@pytest.mark.parametrize("fields", [FULL_FIELDS, TRACKING_FIELDS, ERROR_FIELDS])
def test_centralized_env_passes_both_checkers(fields):
    env = CentralizedEnv("paper-1", fields=fields, **SHORT)
    msgs = _checks(env)
    # the only complaint allowed: the observation box is unbounded (it is: positions, errors)
    assert all("infinity" in m for m in msgs), msgs
    assert env.action_space.shape == (24,) and env.action_space.dtype == np.float32
    assert env.observation_space.dtype == np.float32


def test_centralized_env_with_randomization_passes_checkers():
    rnd = DomainRandomization(fault=FaultRandomization(probability=1.0), mass=(0.8, 1.2))
    env = CentralizedEnv("paper-1", fields=ERROR_FIELDS, randomization=rnd, **SHORT)
    assert all("infinity" in m for m in _checks(env))


def test_centralized_layout_is_one_observation_without_duplicates_plus_every_u():
    env = CentralizedEnv("paper-1", fields=FULL_FIELDS, **SHORT)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (OBS_DIM - 6 + 6 * 4,)
    penv = coopmanip_env.parallel_env("paper-1", action_mode="normalized", action_scale=(1.0, 0.5), **SHORT)
    pobs, _ = penv.reset(seed=0)
    np.testing.assert_array_equal(obs[: OBS_DIM - 6], pobs["agent_0"][: OBS_DIM - 6].astype(np.float32))
    a = np.linspace(-1, 1, 24).astype(np.float32)
    obs, *_ = env.step(a)
    pobs, *_ = penv.step({f"agent_{i}": a[6 * i : 6 * i + 6].astype(np.float64) for i in range(4)})
    for i in range(4):
        u_i = pobs[f"agent_{i}"][OBS.slices["u"]].astype(np.float32)
        np.testing.assert_array_equal(obs[OBS_DIM - 6 + 6 * i : OBS_DIM + 6 * i], u_i)


def test_error_features_are_the_tracking_errors():
    penv = coopmanip_env.parallel_env("paper-1", initial_pose_offset=(0.1, -0.2, 0.05, 0.0, 0.0, 0.1))
    obs, _ = penv.reset(seed=1)
    arr = np.stack([obs[a] for a in penv.possible_agents])
    f = ObservationFeatures(ERROR_FIELDS, 4).centralized(arr)
    o = arr[0]
    np.testing.assert_allclose(f[0:3], o[OBS.slices["p"]] - o[OBS.slices["p_ref"]], atol=1e-6)
    np.testing.assert_allclose(f[12:15], o[OBS.slices["a_ref"]], atol=1e-6)
    assert np.linalg.norm(f[3:6]) > 0.02  # the 0.1 rad rotation offset shows in sigma~
    with pytest.raises(ValueError, match="nonsense"):
        ObservationFeatures(("p_err", "nonsense"), 4)


def test_reward_shaping():
    obs = np.zeros(OBS_DIM)
    obs[4:13] = np.eye(3).ravel()
    obs[22:31] = np.eye(3).ravel()
    assert RewardShaping()(-0.25, False, obs) == -0.25
    assert RewardShaping(termination_penalty=-5.0)(-0.25, True, obs) == -5.25
    assert RewardShaping(termination_penalty=-5.0)(-0.25, False, obs) == -0.25
    assert RewardShaping(transform="exp", exp_scale=1.0)(0.0, False, obs) == 1.0
    obs[13] = 0.05  # v~ = 0.05 m/s: one sliding scale
    assert RewardShaping(sliding_weight=1.0)(0.0, False, obs) == pytest.approx(-1.0)
    assert 0 < RewardShaping(transform="exp", exp_scale=5.0, sliding_weight=1.0)(-3.0, False, obs) < 1
    with pytest.raises(ValueError, match="termination_penalty <= 0"):
        RewardShaping(termination_penalty=1.0)
    with pytest.raises(ValueError, match="transform"):
        RewardShaping(transform="square")


def test_domain_randomization_draws_faults_and_masses_reproducibly():
    base = make_scenario("paper-1", action_mode="normalized", duration=10.0, dt=0.05)
    rnd = DomainRandomization(fault=FaultRandomization(probability=1.0, time=(1.0, 9.0), efficiency=(0.3, 0.6), per_axis=True),
                              mass=(0.5, 2.0), saturation=(0.4, 1.0), saturation_probability=1.0, noise=(0.0, 2.0))
    env = RandomizedParallelEnv(base, rnd)
    draws = []
    for seed in (0, 0, 1):
        env.reset(seed=seed)
        cfg = env.config
        draws.append((cfg.mass, cfg.faults, cfg.limits[0, 0], tuple(cfg.noise_std)))
        assert 50.0 <= cfg.mass <= 200.0
        np.testing.assert_allclose(np.asarray(cfg.inertia_com), np.asarray(base.inertia_com) * cfg.mass / base.mass)
        (ev,) = cfg.faults
        assert 1.0 <= ev.time <= 9.0 and 0 <= ev.agent < 4 and all(0.3 <= e <= 0.6 for e in ev.efficiency)
        assert 0.4 <= cfg.limits[0, 0] <= 1.0 and np.all(cfg.limits == cfg.limits[0, 0])
    assert draws[0] == draws[1] and draws[0] != draws[2]
    # without a seed the stream continues: a new draw
    env.reset()
    assert env.config.mass != draws[1][0]
    # the fault really happens in the episode
    env.reset(seed=0)
    ev = env.config.faults[0]
    while env.agents:
        env.step({a: np.zeros(6) for a in env.possible_agents})
    assert np.allclose(env.env.efficiency[ev.agent], ev.efficiency)


def test_domain_randomization_round_trips_through_a_dict():
    rnd = DomainRandomization(fault=FaultRandomization(probability=0.5, efficiency=(0.3, 1.0)), mass=(0.7, 1.4))
    assert DomainRandomization.from_dict(rnd.to_dict()) == rnd
    with pytest.raises(ValueError, match="mass"):
        DomainRandomization(mass=(1.2, 0.8))


def test_shaping_of_a_batch_is_the_shaping_of_each_row_bit_for_bit():
    rng = np.random.default_rng(3)
    errors = rng.normal(0.0, 0.05, (7, 12))
    rewards = -rng.uniform(0.0, 2.0, 7)
    terminated = rng.random(7) < 0.3
    for s in (RewardShaping(), RewardShaping(transform="exp", exp_scale=5.0, sliding_weight=1.0, termination_penalty=-2.0),
              RewardShaping(sliding_weight=0.5, sliding_gain=2.0, sliding_scales=(0.1, 0.2), offset=1.5)):
        batch = s.batch(rewards, terminated, errors)
        for b in range(7):
            assert s.batch(rewards[b : b + 1], terminated[b : b + 1], errors[b : b + 1])[0] == batch[b]
    # the single-step call reads the errors from the observation (R = R_ref: sigma~ = 0, w~ = w - w_ref)
    o = np.zeros(OBS_DIM)
    o[OBS.slices["R"]] = o[OBS.slices["R_ref"]] = np.eye(3).ravel()
    o[OBS.slices["p"]] = (0.01, -0.02, 0.03)
    o[OBS.slices["v"]] = (0.04, 0.0, -0.01)
    s = RewardShaping(sliding_weight=1.0)
    e = team_errors(o[None, None])
    assert s(-0.5, False, o) == s.batch(np.array([-0.5]), np.array([False]), e)[0]
    cost = 0.5 + 1.0 * np.linalg.norm(o[OBS.slices["v"]] + 0.5 * o[OBS.slices["p"]]) / 0.05  # v_ref = 0, w = 0
    assert s(-0.5, False, o) == pytest.approx(-cost, rel=1e-12)
    with pytest.raises(ValueError, match="tracking errors"):
        s.batch(np.array([-0.5]), np.array([False]))
    with pytest.raises(ValueError, match="observation"):
        s(-0.5, False)


def test_shared_layout_is_the_agents_own_features_and_a_one_hot_id():
    penv = coopmanip_env.parallel_env("paper-1", initial_pose_offset=(0.1, -0.2, 0.05, 0.0, 0.0, 0.1))
    obs, _ = penv.reset(seed=2)
    penv.step({a: np.full(6, 0.1 * (i + 1)) for i, a in enumerate(penv.possible_agents)})
    obs, *_ = penv.step({a: np.full(6, 0.1 * (i + 1)) for i, a in enumerate(penv.possible_agents)})
    arr = np.stack([obs[a] for a in penv.possible_agents])
    f = ObservationFeatures(TRACKING_FIELDS, 4)
    rows = f.learner("shared", arr[None])
    assert rows.shape == (4, f.dim_agent + 4) == (4, f.dim("shared")) and rows.dtype == np.float32
    cen = f.learner("centralized", arr[None])
    assert cen.shape == (1, f.dim_centralized)
    for i in range(4):
        np.testing.assert_array_equal(rows[i, : f.shared_dim], cen[0, : f.shared_dim])  # the shared blocks, once per agent
        np.testing.assert_array_equal(rows[i, f.shared_dim : f.dim_agent], arr[i, OBS.slices["u"]].astype(np.float32))
        np.testing.assert_array_equal(rows[i, f.dim_agent :], np.eye(4, dtype=np.float32)[i])
    with pytest.raises(ValueError, match="mode"):
        f.learner("decentralized", arr[None])


def test_rl_scenario_is_the_rl_interface_under_the_overrides():
    cfg = rl_scenario("paper-2", dt=0.1, physics_substeps=10)
    assert cfg.action_mode == "normalized" and cfg.dt == 0.1 and cfg.physics_substeps == 10
    assert tuple(cfg.action_scale) == (1.0, 0.5) and cfg.faults == make_scenario("paper-2").faults
    with pytest.raises(ConfigError, match="normalized"):
        rl_scenario("paper-1", action_mode="raw")
