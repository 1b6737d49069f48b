"""The one SB3 VecEnv (baselines.rl.vec_env.CoopManipVecEnv) over the batched core.

The reference is the PettingZoo environment itself, driven the way SB3's ``DummyVecEnv`` drives
its sub-environments: copy b reset with seed s + b, the same actions, a reset without a seed in
the step that ends an episode. Its observations become learner rows through the documented
features, its rewards through the documented shaping; every row, reward, done flag, terminal
observation, ``TimeLimit.truncated`` and termination reason must be the same bit for bit, in
both layouts, over several episodes ending by truncation and by termination, with faults,
saturation, noise, a random initial pose and domain randomization.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecEnv, VecMonitor, VecNormalize

from baselines.rl.centralized import CentralizedEnv
from baselines.rl.features import ERROR_FIELDS, FULL_FIELDS, TRACKING_FIELDS, ObservationFeatures, RewardShaping
from baselines.rl.randomization import DomainRandomization, FaultRandomization, make_parallel_env
from baselines.rl.vec_env import CoopManipVecEnv
from coopmanip_env import FaultEvent
from coopmanip_env.observation import OBS
from coopmanip_env.scenario import ConfigError, ScenarioConfig

N = 4
SHORT = {"duration": 0.3, "dt": 0.05, "physics_substeps": 1}  # 6 control steps
SHAPING = RewardShaping(transform="exp", exp_scale=5.0, sliding_weight=1.0, sliding_gain=0.5, termination_penalty=-1.0)

CASES = {
    # saturation, a fault inside a control period, truncation every 10 steps, a random initial pose
    "truncated": dict(scenario="paper-3", duration=0.5, dt=0.05, physics_substeps=5, initial_pose_noise_std=0.01,
                        faults=(FaultEvent(0.12, 1, 0.3),)),
    # it starts at 5 cm/s and is "lost" beyond 2 cm: terminations at different steps per copy
    "terminated": dict(scenario="paper-1", duration=1.0, dt=0.05, physics_substeps=2, max_position_error=0.02,
                         initial_twist=(0.05, 0, 0, 0, 0, 0.01), initial_pose_noise_std=0.01),
}
RANDOMIZATION = DomainRandomization(fault=FaultRandomization(probability=1.0, time=(0.0, 0.4), per_axis=True), mass=(0.8, 1.2),
                                    saturation=(0.4, 1.0), saturation_probability=0.5, noise=(0.5, 2.0))


class _Reference:
    """Copy b as the PettingZoo environment gives it, mapped to learner rows by the documented features."""

    def __init__(self, mode: str, fields, shaping: RewardShaping, randomization, scenario: str, **overrides) -> None:
        self.env = make_parallel_env(scenario, randomization, **overrides)
        self.agents = list(self.env.possible_agents)
        self.mode = mode
        self.features = ObservationFeatures(fields, len(self.agents))
        self.shaping = shaping

    def _rows(self, obs: dict) -> np.ndarray:
        return self.features.learner(self.mode, np.stack([obs[a] for a in self.agents])[None])

    def reset(self, seed=None) -> np.ndarray:
        obs, _ = self.env.reset(seed=seed)
        return self._rows(obs)

    def step(self, actions: np.ndarray) -> tuple:
        a = np.asarray(actions, dtype=np.float64).reshape(len(self.agents), 6)
        obs, rewards, terms, truncs, infos = self.env.step({name: a[i] for i, name in enumerate(self.agents)})
        first = self.agents[0]
        terminated, truncated = bool(terms[first]), bool(truncs[first])
        reward = self.shaping(float(rewards[first]), terminated, obs[first])
        return self._rows(obs), reward, terminated, truncated, infos[first]


def _drive_and_compare(mode: str, case: dict, randomization=None, fields=TRACKING_FIELDS, B: int = 3, steps: int = 25,
                       seed: int = 11) -> dict:
    case = dict(case)
    venv = CoopManipVecEnv(case["scenario"], B, mode=mode, fields=fields, shaping=SHAPING, randomization=randomization, seed=seed,
                           **{k: v for k, v in case.items() if k != "scenario"})
    refs = [_Reference(mode, fields, SHAPING, randomization, **case) for _ in range(B)]
    P = 1 if mode == "centralized" else N
    obs = venv.reset()
    ref_obs = np.concatenate([r.reset(seed=seed + b) for b, r in enumerate(refs)])
    assert np.array_equal(obs, ref_obs)
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for _ in range(steps):
        # beyond the box: both faces clip alike
        actions = rng.uniform(-1.2, 1.2, (venv.num_envs,) + venv.action_space.shape).astype(np.float32)
        obs, rews, dones, infos = venv.step(actions)
        for b, ref in enumerate(refs):
            rows, reward, terminated, truncated, info = ref.step(actions[b * P : (b + 1) * P])
            for k in range(b * P, (b + 1) * P):
                assert rews[k] == np.float32(reward) and dones[k] == (terminated or truncated)
                assert infos[k]["TimeLimit.truncated"] is (truncated and not terminated)
                assert infos[k].get("termination_reason") == info.get("termination_reason")
                assert infos[k]["t"] == info["t"] and infos[k]["position_error"] == info["position_error"]
            if terminated or truncated:
                ends["terminated" if terminated else "truncated"] += 1
                terminal = np.stack([infos[k]["terminal_observation"] for k in range(b * P, (b + 1) * P)])
                assert np.array_equal(terminal, rows)
                rows = ref.reset()
                if randomization is not None:
                    assert venv.configs[b].mass == ref.env.config.mass and venv.configs[b].faults == ref.env.config.faults
            else:
                assert all("terminal_observation" not in infos[k] for k in range(b * P, (b + 1) * P))
            assert np.array_equal(obs[b * P : (b + 1) * P], rows)
    venv.close()
    return ends


@pytest.mark.parametrize("mode", ["centralized", "shared"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_every_copy_is_the_pettingzoo_env_bit_for_bit(mode, case):
    ends = _drive_and_compare(mode, CASES[case])
    assert ends[case] >= 3  # several episodes of the kind the case is about, each followed by a same-step reset


@pytest.mark.parametrize("mode", ["centralized", "shared"])
def test_randomized_copies_are_the_randomized_env_bit_for_bit(mode):
    ends = _drive_and_compare(mode, CASES["truncated"], randomization=RANDOMIZATION, fields=FULL_FIELDS)
    assert ends["truncated"] >= 3


def _check_vec_env(venv, steps: int = 14, seed: int = 0) -> None:
    """SB3's VecEnv contract: types, shapes and dtypes of every return, infos, no NaN (VecCheckNan), wrappers."""
    assert isinstance(venv, VecEnv)
    n = venv.num_envs
    assert venv.observation_space.dtype == np.float32 and venv.action_space.dtype == np.float32
    assert np.all(venv.action_space.low == -1.0) and np.all(venv.action_space.high == 1.0)
    assert len(venv.seed(seed)) == n and venv.env_is_wrapped(object) == [False] * n
    assert venv.get_attr("render_mode") == [None] * n and venv.render_mode is None
    wrapped = VecNormalize(VecMonitor(VecCheckNan(venv, raise_exception=True)))
    obs = wrapped.reset()
    assert obs.shape == (n,) + venv.observation_space.shape
    venv.action_space.seed(seed)
    for _ in range(steps):
        actions = np.stack([venv.action_space.sample() for _ in range(n)])
        obs, rews, dones, infos = wrapped.step(actions)
        raw = wrapped.get_original_obs()
        assert obs.shape == raw.shape == (n,) + venv.observation_space.shape and raw.dtype == np.float32
        assert np.all(np.isfinite(raw)) and venv.observation_space.contains(raw[0])
        assert rews.shape == (n,) and wrapped.get_original_reward().dtype == np.float32
        assert dones.shape == (n,) and dones.dtype == np.bool_
        assert isinstance(infos, list) and len(infos) == n and all(isinstance(i, dict) for i in infos)
        for done, info in zip(dones, infos, strict=True):
            assert isinstance(info["TimeLimit.truncated"], bool)
            assert ("terminal_observation" in info) == bool(done) == ("episode" in info)
            if done:
                term = info["terminal_observation"]
                assert term.shape == venv.observation_space.shape and term.dtype == np.float32
    wrapped.close()


@pytest.mark.parametrize("mode", ["centralized", "shared"])
@pytest.mark.parametrize("randomized", [False, True])
def test_sb3_vec_env_contract(mode, randomized):
    venv = CoopManipVecEnv("paper-1", 2, mode=mode, fields=ERROR_FIELDS, shaping=SHAPING,
                           randomization=RANDOMIZATION if randomized else None, **SHORT)
    assert venv.num_envs == (2 if mode == "centralized" else 2 * N)
    assert venv.action_space.shape == ((6 * N,) if mode == "centralized" else (6,))
    _check_vec_env(venv)


@pytest.mark.parametrize("mode", ["centralized", "shared"])
def test_time_limit_is_a_truncation_with_the_terminal_observation(mode):
    venv = CoopManipVecEnv("paper-1", 2, mode=mode, seed=5, **SHORT)
    venv.reset()
    for k in range(6):
        obs, _rews, dones, infos = venv.step(np.full((venv.num_envs,) + venv.action_space.shape, 0.25, dtype=np.float32))
        assert dones.all() == (k == 5) and dones.any() == (k == 5)
    for info in infos:
        assert info["TimeLimit.truncated"] is True and "termination_reason" not in info
        assert info["terminal_observation"][OBS.slices["t"]][0] == pytest.approx(SHORT["duration"])
    assert np.all(obs[:, OBS.slices["t"]] == 0.0)  # the same-step reset: the next episode's first observation


@pytest.mark.parametrize("mode", ["centralized", "shared"])
def test_termination_is_not_a_truncation(mode):
    venv = CoopManipVecEnv("paper-1", 1, mode=mode, seed=0, max_position_error=1e-4, **SHORT)
    venv.reset()
    for _ in range(6):
        obs, _rews, dones, infos = venv.step(np.ones((venv.num_envs,) + venv.action_space.shape, dtype=np.float32))
        if dones.any():
            break
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is False and "max_position_error" in info["termination_reason"]
        assert info["terminal_observation"][OBS.slices["t"]][0] > 0
    assert np.all(obs[:, OBS.slices["t"]] == 0.0)


def test_max_cycles_truncates():
    venv = CoopManipVecEnv("paper-1", 2, seed=0, max_cycles=3, **SHORT)
    venv.reset()
    zero = np.zeros((2, 6 * N), dtype=np.float32)
    assert [venv.step(zero)[2].all() for _ in range(6)] == [False, False, True, False, False, True]


def _rollout(venv, steps: int = 12) -> list:
    out = [venv.reset()]
    rng = np.random.default_rng(1)
    for _ in range(steps):
        obs, rews, dones, _infos = venv.step(rng.uniform(-1, 1, (venv.num_envs,) + venv.action_space.shape).astype(np.float32))
        out += [obs, rews, dones]
    return out


def test_seeding_is_reproducible_and_resets_continue_the_stream():
    kw = dict(mode="shared", fields=FULL_FIELDS, randomization=RANDOMIZATION, **SHORT)
    a = _rollout(CoopManipVecEnv("paper-1", 2, seed=3, **kw))
    b = _rollout(CoopManipVecEnv("paper-1", 2, seed=3, **kw))
    c = _rollout(CoopManipVecEnv("paper-1", 2, seed=4, **kw))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))  # episodes end at steps 6 and 12: autoresets included
    assert not np.array_equal(a[0], c[0])
    venv = CoopManipVecEnv("paper-1", 2, mode="shared", **SHORT)
    assert venv.seed(10) == [10] * N + [11] * N  # one seed per slot: copy j gets seed + j
    first = venv.reset()
    again = venv.reset()  # no new seed: the streams continue
    assert not np.array_equal(first, again)
    venv.seed(10)
    assert np.array_equal(venv.reset(), first)


def test_ppo_seeding_reaches_the_copies():
    from stable_baselines3 import PPO

    def first_obs(seed):
        venv = CoopManipVecEnv("paper-1", 2, mode="shared", **SHORT)
        model = PPO("MlpPolicy", venv, seed=seed, n_steps=8, batch_size=8, policy_kwargs={"net_arch": [4]}, device="cpu")
        return model.env.reset()

    assert np.array_equal(first_obs(3), first_obs(3))
    assert not np.array_equal(first_obs(3), first_obs(4))  # the sensor noise differs


def test_ppo_learns_the_same_as_on_a_dummy_vec_env_of_centralized_envs():
    import torch
    from stable_baselines3 import PPO

    kw = dict(fields=ERROR_FIELDS, shaping=SHAPING, duration=0.5, dt=0.1, physics_substeps=10, initial_pose_noise_std=0.05)
    faces = (CoopManipVecEnv("paper-1", 3, **kw), DummyVecEnv([lambda: CentralizedEnv("paper-1", **kw) for _ in range(3)]))
    params = []
    for venv in faces:
        model = PPO("MlpPolicy", venv, n_steps=16, batch_size=24, n_epochs=2, seed=1, device="cpu",
                    policy_kwargs={"net_arch": [8]})
        model.learn(96)  # 96 steps of 5-step episodes: a dozen automatic resets
        params.append(torch.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert torch.equal(params[0], params[1])


def test_attribute_access_addresses_copies():
    venv = CoopManipVecEnv("paper-1", 2, mode="shared", seed=0, initial_pose_noise_std=0.01, **SHORT)
    venv.reset()
    assert venv.get_attr("dt") == [SHORT["dt"]] * 8
    assert venv.get_attr("render_mode", indices=[0, 5]) == [None, None]
    assert isinstance(venv.get_attr("config", indices=0)[0], ScenarioConfig)
    venv.set_attr("marker", 7, indices=[5])
    assert venv.get_attr("marker", indices=[4]) == [7] and not hasattr(venv._handles[0], "marker")
    states = venv.env_method("state")
    assert len(states) == 8 and states[0].shape == (13,) and np.array_equal(states[0], states[3])
    assert not np.array_equal(states[0], states[4])  # another copy, another noise and pose
    assert venv.env_method("termination_reason", indices=2) == [None]


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="mode"):
        CoopManipVecEnv("paper-1", 1, mode="decentralized")
    with pytest.raises(ValueError, match="n_envs"):
        CoopManipVecEnv("paper-1", 0)
    with pytest.raises(ConfigError, match="normalized"):
        CoopManipVecEnv("paper-1", 1, action_mode="raw")
    venv = CoopManipVecEnv("paper-1", 2, seed=0, **SHORT)
    venv.reset()
    with pytest.raises(RuntimeError, match="step_async"):
        venv.step_wait()
    with pytest.raises(ValueError, match=r"shape \(2, 24\)"):
        venv.step(np.zeros((2, 6), dtype=np.float32))
    bad = np.zeros((2, 6 * N), dtype=np.float32)
    bad[1, 6 * 2 + 3] = np.nan
    with pytest.raises(ValueError, match="copy 1, agent_2"):
        venv.step(bad)


def test_the_plant_module_has_no_sb3_face():
    import coopmanip_env.vector as vector

    assert not [name for name in dir(vector) if "sb3" in name.lower()]
