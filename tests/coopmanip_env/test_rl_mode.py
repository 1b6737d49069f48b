"""The RL-ready mode (coopmanip_env.rl_mode): bounded spaces, rewards, squeezing, team-size
independence, and the community route PettingZoo -> SuperSuit -> SB3 PPO."""

import pickle

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from coopmanip_env import ConfigError, CoopManipEnv
from coopmanip_env.compiled.actuation import grasp_map
from coopmanip_env.compiled.rotations import quat_to_rot
from coopmanip_env.rl_mode import OBS_SCALES, RLMode, RLReadyEnv, internal_wrench, rl_observation_layout

SHORT = {"dt": 0.1, "physics_substeps": 2, "duration": 20.0}


def _zero(env):
    return {a: np.zeros(6, np.float32) for a in env.agents}


def _rot(rng):
    q = rng.normal(size=4)
    return quat_to_rot(q / np.linalg.norm(q))


def test_parallel_api_and_bounded_spaces():
    env = RLReadyEnv("paper-1", **SHORT)
    parallel_api_test(env, num_cycles=30)
    for a in env.possible_agents:
        for space in (env.observation_space(a), env.action_space(a)):
            assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    obs, _ = env.reset(seed=0)
    seen = []
    while env.agents:  # the zero policy loses the object: observations stay inside the box throughout
        seen += list(obs.values())
        obs, *_ = env.step(_zero(env))
    seen = np.array(seen)
    assert np.all(np.abs(seen) <= 1) and seen.dtype == np.float32  # tanh, rounded to float32: closed box
    assert seen[:, env.layout.slices["p_err"]].max() > 0.9  # the error is large before the object is lost


def test_no_raw_time_in_the_observation():
    """The reference phase replaces t: two instants one lap apart look the same apart from progress."""
    env = RLReadyEnv("paper-1", sensor_noise_std=0.0, dt=0.1, physics_substeps=1, duration=300.0, max_position_error=1e6)
    L = env.layout.slices
    period = env.config.trajectory.period
    obs, _ = env.reset(seed=0)
    rows = {}
    while env.agents and env.env.time < 2 * period + 30.1:
        obs, *_ = env.step(_zero(env))
        k = round(env.env.time / env.dt)
        if k in (round((period + 30) / 0.1), round((2 * period + 30) / 0.1)):
            rows[k] = obs["agent_0"]
    a, b = rows.values()
    np.testing.assert_allclose(a[L["phase"]], b[L["phase"]], atol=1e-6)
    assert a[L["progress"]] < b[L["progress"]]


@pytest.mark.parametrize("field, value", [("reward", "exp"), ("credit", "mine"), ("team_view", "every"), ("frame", "body"),
                                          ("reward_scale", 0.0), ("squeeze_weight", -1.0), ("reward_scale", float("nan")),
                                          ("squeeze_weight", True), ("coarse_scale", -1.0), ("coarse_weight", 1.5),
                                          ("coarse_weight", float("inf"))])
def test_mode_refuses_bad_fields(field, value):
    with pytest.raises(ConfigError, match=f"RLMode.{field}"):
        RLMode(**{field: value})


def test_coarse_scale_belongs_to_the_bounded_reward():
    with pytest.raises(ConfigError, match=r"RLMode\.coarse_scale"):
        RLMode(reward="linear", coarse_scale=5.0)


def test_two_scale_bounded_reward_keeps_a_gradient_where_the_fine_one_is_flat():
    kw = {**SHORT, "max_position_error": 0.5}
    fine = RLReadyEnv("paper-1", RLMode(reward_scale=0.1), **kw)
    two = RLReadyEnv("paper-1", RLMode(reward_scale=0.1, coarse_scale=5.0, coarse_weight=0.25), **kw)
    plain = CoopManipEnv("paper-1", action_mode="normalized", **kw)
    for e in (fine, two, plain):
        e.reset(seed=0)
    costs, rewards = [], []
    while plain.agents:
        _, rf, *_ = fine.step(_zero(fine))
        _, r2, *_ = two.step(_zero(two))
        _, rp, *_ = plain.step({a: np.zeros(6) for a in plain.agents})
        c = -rp["agent_0"]  # the plain env's team cost of the step
        assert r2["agent_0"] == pytest.approx(0.75 * np.exp(-c / 0.1) + 0.25 * np.exp(-c / 5.0), rel=1e-12)
        assert rf["agent_0"] == pytest.approx(np.exp(-c / 0.1), rel=1e-12)
        assert 0 < r2["agent_0"] <= 1
        costs.append(c)
        rewards.append((rf["agent_0"], r2["agent_0"]))
    # the object drifts off: at the end the fine reward has flattened out, the two-scale one has not
    (f0, t0), (f1, t1) = rewards[-2], rewards[-1]
    assert costs[-1] > costs[-2] > 2.0
    assert abs(f1 - f0) < 1e-8 < abs(t1 - t0)


def test_raw_actions_refused():
    with pytest.raises(ConfigError, match="action_mode"):
        RLReadyEnv("paper-1", action_mode="raw")


def test_linear_team_reward_is_the_plain_reward():
    kw = {**SHORT, "action_mode": "normalized"}
    plain = CoopManipEnv("paper-1", **kw)
    env = RLReadyEnv("paper-1", RLMode(reward="linear", frame="inertial"), **SHORT)
    plain.reset(seed=3)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(20):
        acts = {a: rng.uniform(-1, 1, 6).astype(np.float32) for a in env.possible_agents}
        _, r0, *_ = plain.step({a: u.astype(np.float64) for a, u in acts.items()})
        _, r1, _, _, infos = env.step(acts)
        for a in env.possible_agents:
            assert r1[a] == pytest.approx(r0[a], rel=1e-12, abs=1e-15)
            assert infos[a]["team_reward"] == pytest.approx(r0[a], rel=1e-12, abs=1e-15)


def test_internal_wrench_first_principles():
    rng = np.random.default_rng(1)
    R = _rot(rng)
    grasps = np.array([[0.5, 0, -0.5], [0, 0.5, -0.5], [-0.5, 0, -0.5], [0, -0.5, -0.5]])
    scale = np.array([1.0, 1, 1, 0.5, 0.5, 0.5])
    # equal forces, no torques: the team's wrench moves the object, nothing is internal
    x = np.tile([0.3, -0.2, 0.1, 0, 0, 0], (4, 1))
    np.testing.assert_allclose(internal_wrench(R, grasps, x, scale), 0, atol=1e-12)
    # two agents facing each other push against each other along the line between their grasps
    d = R @ (grasps[0] - grasps[2])
    x = np.zeros((4, 6))
    x[0, :3], x[2, :3] = -d, d
    np.testing.assert_allclose(internal_wrench(R, grasps, x, scale), x, atol=1e-12)
    # any wrenches: the internal part produces no net wrench at P, and the rest is orthogonal to it
    x = rng.normal(size=(4, 6))
    xi = internal_wrench(R, grasps, x, scale)
    net = sum(grasp_map(R, grasps[i]) @ (xi[i] * scale) for i in range(4))
    np.testing.assert_allclose(net, 0, atol=1e-12)
    assert float(np.sum(xi * (x - xi))) == pytest.approx(0.0, abs=1e-12)


def test_squeeze_penalty_costs_only_opposing_pushes():
    mode = RLMode(reward="linear", squeeze_weight=1.0, frame="inertial")
    env = RLReadyEnv("paper-1", mode, sensor_noise_std=0.0, grasp_error=0.0, **SHORT)
    plain = RLReadyEnv("paper-1", RLMode(reward="linear", frame="inertial"), sensor_noise_std=0.0, grasp_error=0.0, **SHORT)
    env.reset(seed=0)
    plain.reset(seed=0)
    # agents 0 and 2 (faces +x and -x) squeeze along x with 0.5 units each: internal squeeze 0.25 per agent
    acts = {a: np.zeros(6, np.float32) for a in env.possible_agents}
    acts["agent_0"][0], acts["agent_2"][0] = -0.5, 0.5
    _, r, *_ = env.step(acts)
    _, r0, *_ = plain.step(acts)
    # the attitude is the reference's at t = 0 up to the motion of one step: x stays nearly internal
    assert r0["agent_0"] - r["agent_0"] == pytest.approx(0.25 * 2 / 4, rel=1e-3)


def test_own_credit_differs_by_own_effort():
    env = RLReadyEnv("paper-1", RLMode(reward="linear", credit="own", frame="inertial"), **SHORT)
    env.reset(seed=0)
    acts = {a: np.zeros(6, np.float32) for a in env.possible_agents}
    acts["agent_1"][:] = [0.5, 0, 0, 0, 0, 0]
    _, r, _, _, infos = env.step(acts)
    w_u = env.config.reward_weights[2]
    assert r["agent_0"] - r["agent_1"] == pytest.approx(w_u * 0.25, rel=1e-9)
    assert r["agent_0"] == r["agent_2"] == r["agent_3"]
    # the team reward charges the mean effort
    assert infos["agent_0"]["team_reward"] == pytest.approx(r["agent_0"] - w_u * 0.25 / 4, rel=1e-9)


def test_bounded_reward_and_the_linear_termination_penalty():
    kw = {**SHORT, "max_position_error": 0.05}
    bounded = RLReadyEnv("paper-1", **kw)
    linear = RLReadyEnv("paper-1", RLMode(reward="linear", frame="inertial"), **kw)
    plain = CoopManipEnv("paper-1", action_mode="normalized", **kw)
    for e in (bounded, linear, plain):
        e.reset(seed=0)
    while plain.agents:
        _, rb, *_ = bounded.step(_zero(bounded))
        _, rl, tl, _, _ = linear.step(_zero(linear))
        _, rp, *_ = plain.step({a: np.zeros(6) for a in plain.agents})
        assert 0 < rb["agent_0"] <= 1
        assert rb["agent_0"] == pytest.approx(np.exp(rp["agent_0"]), rel=1e-12)
    assert tl["agent_0"]  # lost, not truncated
    left = linear.max_steps - round(linear.env.time / linear.dt)
    assert left > 10
    assert rl["agent_0"] == pytest.approx(rp["agent_0"] * (1 + left), rel=1e-12)


def test_reference_frame_actions_are_rotated_by_the_reference_attitude():
    env = RLReadyEnv("paper-1", sensor_noise_std=0.0, dt=0.1, physics_substeps=1, duration=60.0, max_position_error=1e6)
    env.reset(seed=0)
    for _ in range(300):  # 30 s: the reference has turned
        env.step(_zero(env))
    R_ref = env.env.simulator.reference(env.env.time).R
    a = np.array([0.5, -0.25, 0.125, 0.1, 0.2, -0.3], np.float32)
    _, _, _, _, infos = env.step({n: a for n in env.possible_agents})
    F, T = env.config.action_scale
    expected = np.concatenate([R_ref @ a[:3] * F, R_ref @ a[3:] * T])
    np.testing.assert_allclose(infos["agent_0"]["produced"], expected, rtol=1e-12, atol=1e-15)
    assert not np.allclose(R_ref, np.eye(3), atol=0.1)


@pytest.mark.parametrize("team_view", ["own", "neighbours"])
def test_observation_does_not_depend_on_the_team_size(team_view):
    sizes = {n: RLReadyEnv("paper-1", RLMode(team_view=team_view), n_agents=n, **SHORT).observation_space("agent_0").shape
             for n in (3, 4, 6)}
    assert len(set(sizes.values())) == 1
    assert rl_observation_layout("all", 6).size == rl_observation_layout("own", 6).size + 5 * 6


def test_neighbours_see_ring_neighbours_outputs():
    env = RLReadyEnv("paper-1", RLMode(team_view="neighbours", frame="inertial"), **SHORT)
    env.reset(seed=0)
    acts = {a: np.full(6, 0.1 * (i + 1), np.float32) for i, a in enumerate(env.possible_agents)}
    obs, *_ = env.step(acts)
    L = env.layout.slices
    seen = {j: np.arctanh(obs["agent_0"][L[f"u_nb{j}"]].astype(float)) * OBS_SCALES["u"] for j in (1, 2)}
    np.testing.assert_allclose(seen[1], 0.4, rtol=1e-5)  # agent 3 (i - 1)
    np.testing.assert_allclose(seen[2], 0.2, rtol=1e-5)  # agent 1 (i + 1)


def test_copy_continues():
    env = RLReadyEnv("paper-1", RLMode(squeeze_weight=0.5, credit="own"), **SHORT)
    env.reset(seed=4)
    rng = np.random.default_rng(2)
    acts = [{a: rng.uniform(-1, 1, 6).astype(np.float32) for a in env.possible_agents} for _ in range(10)]
    env.step(acts[0])
    twin = pickle.loads(pickle.dumps(env))
    for a in acts[1:]:
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = twin.step(a)
        assert r1 == r2
        for k in o1:
            np.testing.assert_array_equal(o1[k], o2[k])


# -- the community route: PettingZoo -> SuperSuit -> SB3 PPO ---------------------------------------------
ROUTE = {"dt": 0.1, "physics_substeps": 2, "duration": 20.0, "max_position_error": 0.05, "action_scale": (5.0, 2.5)}


def _supersuit(env, copies):
    ss = pytest.importorskip("supersuit")
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(venv, copies, num_cpus=0, base_class="stable_baselines3")


def test_supersuit_route_refuses_the_plain_unbounded_env():
    sb3 = pytest.importorskip("stable_baselines3")
    with pytest.raises(AssertionError, match="finite lower and upper bound"):
        sb3.PPO("MlpPolicy", _supersuit(CoopManipEnv("paper-1", **SHORT), 1))


def test_supersuit_passes_our_time_limit_flag_and_cannot_seed():
    venv = _supersuit(RLReadyEnv("paper-1", dt=0.5, physics_substeps=5, duration=2.0), 2)
    with pytest.raises(AttributeError, match="seed"):
        venv.seed(0)  # what PPO(..., seed=s) calls: SuperSuit's ConcatVecEnv has no seed()
    venv.venv.reset(seed=0)  # the way to seed: copy j resets with seed 0 + j
    for _ in range(4):
        venv.step_async(np.zeros((8, 6), np.float32))
        _, _, dones, infos = venv.step_wait()
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)


def _time_to_loss(env, policy, seeds):
    out = []
    for s in seeds:
        obs, infos = env.reset(seed=s)
        t = 0.0
        while env.agents:
            obs, _, _, _, infos = env.step(policy(obs))
            t = infos["agent_0"]["t"]
        out.append(t)
    return np.array(out)


@pytest.mark.slow
def test_ppo_through_supersuit_keeps_the_object_longer_than_the_zero_policy():
    """Exactly the community route, on a short task (the object is lost 5 cm off the reference):
    PPO for 65536 agent-steps (~15 s) must keep it longer than doing nothing on held-out seeds."""
    torch = pytest.importorskip("torch")
    sb3 = pytest.importorskip("stable_baselines3")
    torch.manual_seed(0)
    torch.set_num_threads(1)
    venv = _supersuit(RLReadyEnv("paper-1", **ROUTE), 2)
    venv.venv.reset(seed=0)
    model = sb3.PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=5, learning_rate=1e-3, gamma=0.98,
                    policy_kwargs={"net_arch": [32, 32], "log_std_init": -1.0})
    model.learn(65536)
    env = RLReadyEnv("paper-1", **ROUTE)
    seeds = (100, 101, 102)
    zero = _time_to_loss(env, lambda obs: {a: np.zeros(6, np.float32) for a in obs}, seeds)
    learned = _time_to_loss(env, lambda obs: {a: model.predict(o, deterministic=True)[0] for a, o in obs.items()}, seeds)
    assert zero.max() < 10.0  # the task is hard enough: doing nothing loses the object early
    assert np.all(learned > zero + 3.0), (learned, zero)


def test_a_policy_built_for_four_agents_runs_teams_of_three_and_six():
    sb3 = pytest.importorskip("stable_baselines3")
    venv = _supersuit(RLReadyEnv("paper-1", RLMode(team_view="neighbours"), **ROUTE), 1)
    venv.venv.reset(seed=0)
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=64)
    model.learn(256)
    for n in (3, 6):
        env = RLReadyEnv("paper-1", RLMode(team_view="neighbours"), n_agents=n, **ROUTE)
        t = _time_to_loss(env, lambda obs: {a: model.predict(o, deterministic=True)[0] for a, o in obs.items()}, (0,))
        assert t[0] > 0
