"""The SB3 adapters: spaces, checkers, episode ends, seeding, VecEnv attribute access, shaping, randomization."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gymnasium.utils.env_checker import check_env as gym_check_env  # noqa: E402
from stable_baselines3.common.env_checker import check_env as sb3_check_env  # noqa: E402

import coopmanip_env  # noqa: E402
from baselines.adapters import (  # noqa: E402
    ERROR_FIELDS, FULL_FIELDS, TRACKING_FIELDS, CentralizedEnv, DomainRandomization, FaultRandomization,
    ObservationFeatures, RandomizedParallelEnv, RewardShaping, SharedPolicyVecEnv,
)
from coopmanip_env.observation import OBS, OBS_DIM  # noqa: E402
from coopmanip_env.scenario import make_scenario  # noqa: E402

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
        np.testing.assert_array_equal(obs[OBS_DIM - 6 + 6 * i : OBS_DIM + 6 * i], pobs[f"agent_{i}"][OBS.slices["u"]].astype(np.float32))


def test_error_features_are_the_tracking_errors():
    penv = coopmanip_env.parallel_env("paper-1", initial_pose_offset=(0.1, -0.2, 0.05, 0.0, 0.0, 0.1))
    obs, _ = penv.reset(seed=1)
    arr = np.stack([obs[a] for a in penv.possible_agents])
    f = ObservationFeatures(ERROR_FIELDS, 4).centralized(arr)
    o = arr[0]
    np.testing.assert_allclose(f[0:3], o[OBS.slices["p"]] - o[OBS.slices["p_ref"]], atol=1e-6)
    np.testing.assert_allclose(f[12:15], o[OBS.slices["a_ref"]], atol=1e-6)
    assert np.linalg.norm(f[3:6]) > 0.02  # the 0.1 rad rotation offset shows in sigma~
    with pytest.raises(ValueError):
        ObservationFeatures(("p_err", "nonsense"), 4)


def test_shared_vecenv_spaces_and_one_hot():
    venv = SharedPolicyVecEnv("paper-1", n_envs=2, seed=0, **SHORT)
    assert venv.num_envs == 8
    obs = venv.reset()
    assert obs.shape == (8, OBS_DIM + 4) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs[:, OBS_DIM:], np.tile(np.eye(4, dtype=np.float32), (2, 1)))
    # each slot's observation is its agent's observation (own u)
    penv = coopmanip_env.parallel_env("paper-1", action_mode="normalized", action_scale=(1.0, 0.5), **SHORT)
    pobs, _ = penv.reset(seed=0)
    for i in range(4):
        np.testing.assert_array_equal(obs[i, :OBS_DIM], pobs[f"agent_{i}"].astype(np.float32))


def test_shared_vecenv_time_limit_is_a_truncation_with_terminal_observation():
    venv = SharedPolicyVecEnv("paper-1", n_envs=2, seed=5, **SHORT)
    ref = coopmanip_env.parallel_env("paper-1", action_mode="normalized", action_scale=(1.0, 0.5), **SHORT)
    robs, _ = ref.reset(seed=5)  # copy 0 is seeded 5
    venv.reset()
    actions = np.full((8, 6), 0.25, dtype=np.float32)  # exact in float32
    for k in range(6):
        obs, rews, dones, infos = venv.step(actions)
        robs, rrew, _, rtrunc, _ = ref.step({a: np.full(6, 0.25) for a in ref.possible_agents})
        assert np.all(rews[:4] == np.float32(rrew["agent_0"]))  # the team reward in every slot
        if k < 5:
            assert not dones.any()
            assert all(not i["TimeLimit.truncated"] and "terminal_observation" not in i for i in infos)
    assert dones.all() and rtrunc["agent_0"]
    for i in range(8):
        assert infos[i]["TimeLimit.truncated"] is True
        assert infos[i]["terminal_observation"].shape == (OBS_DIM + 4,)
    for i in range(4):
        np.testing.assert_array_equal(infos[i]["terminal_observation"][:OBS_DIM], robs[f"agent_{i}"].astype(np.float32))
    # auto-reset: the returned observation starts a new episode (t = 0)
    assert np.all(obs[:, 0] == 0.0) and np.all(infos[0]["terminal_observation"][0] > 0.29)


def test_shared_vecenv_termination_is_not_a_truncation():
    venv = SharedPolicyVecEnv("paper-1", n_envs=1, seed=0, max_position_error=1e-4, **SHORT)
    venv.reset()
    for _ in range(6):
        obs, rews, dones, infos = venv.step(np.ones((4, 6), dtype=np.float32))
        if dones.any():
            break
    assert dones.all()
    for i in range(4):
        assert infos[i]["TimeLimit.truncated"] is False
        assert "terminal_observation" in infos[i]
        assert "max_position_error" in infos[i]["termination_reason"]


def test_shared_vecenv_seeding_through_ppo():
    from stable_baselines3 import PPO

    def first_obs(seed):
        venv = SharedPolicyVecEnv("paper-1", n_envs=2, **SHORT)
        model = PPO("MlpPolicy", venv, seed=seed, n_steps=8, batch_size=8, policy_kwargs={"net_arch": [4]}, device="cpu")
        return model.env.reset(), venv

    a, venv = first_obs(3)
    b, _ = first_obs(3)
    c, _ = first_obs(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)  # the sensor noise differs
    # seed() returns one seed per slot: copy j gets seed + j
    assert venv.seed(10) == [10] * 4 + [11] * 4


def test_shared_vecenv_attribute_access():
    venv = SharedPolicyVecEnv("paper-1", n_envs=2, seed=0, **SHORT)
    venv.reset()
    assert venv.get_attr("dt") == [0.05] * 8
    assert venv.get_attr("render_mode", indices=[0, 5]) == [None, None]
    venv.set_attr("marker", 7, indices=[5])
    assert not hasattr(venv.envs[0], "marker") and venv.envs[1].marker == 7
    states = venv.env_method("state")
    assert len(states) == 8 and states[0].shape == (13,)
    assert venv.env_method("state", indices=2)[0].shape == (13,)
    assert venv.env_is_wrapped(object) == [False] * 8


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
    with pytest.raises(ValueError):
        RewardShaping(termination_penalty=1.0)
    with pytest.raises(ValueError):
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
    assert np.allclose(env.env._lam[ev.agent], ev.efficiency)


def test_domain_randomization_round_trips_through_a_dict():
    rnd = DomainRandomization(fault=FaultRandomization(probability=0.5, efficiency=(0.3, 1.0)), mass=(0.7, 1.4))
    assert DomainRandomization.from_dict(rnd.to_dict()) == rnd
    with pytest.raises(ValueError):
        DomainRandomization(mass=(1.2, 0.8))
