"""IPPO and MAPPO on SB3 (baselines.rl.marl): the split policy, team-step accounting, one monitor
row per team episode, randomization by default, and a trained actor that runs any team size."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")
torch = pytest.importorskip("torch")
ss = pytest.importorskip("supersuit")
from stable_baselines3 import PPO  # noqa: E402

from baselines.rl.marl import MARL_DEFAULTS, MARLPolicy, make_team_env, marl_config, split_policy_class, train_marl  # noqa: E402
from baselines.study.policies import run_rl  # noqa: E402

SMOKE = {"duration": 10.0, "dt": 0.1, "physics_substeps": 2}


def _cfg(algo, team_steps=512):
    return marl_config(algo, "paper-1", team_steps, 0, overrides=SMOKE, n_envs=2, ppo={"n_steps": 64, "batch_size": 128})


def test_defaults_randomize_fault_saturation_and_mass():
    r = MARL_DEFAULTS["randomization"]
    assert set(r) == {"fault", "saturation", "mass"}
    with pytest.raises(ValueError, match="algo must be one of"):
        marl_config("qmix", "paper-1", 10, 0)


@pytest.mark.parametrize("algo", ["ippo", "mappo"])
def test_training_counts_team_steps_and_writes_one_row_per_team_episode(algo, tmp_path):
    model, saved = train_marl(_cfg(algo), tmp_path)
    t = saved["training"]
    n = t["n_agents"]
    assert t["agent_steps"] == t["team_steps"] * n and t["team_steps"] >= 512
    lines = (tmp_path / "monitor.csv").read_text().splitlines()[2:]
    rows = [tuple(float(x) for x in line.split(",")) for line in lines]
    assert len(rows) == t["team_episodes"] > 0
    # each team episode once: its length in team-steps, and the lengths add up to at most the team-steps taken
    assert all(1 <= l_ <= 100 for _, l_, _ in rows) and sum(l_ for _, l_, _ in rows) <= t["team_steps"]
    # the bounded reward: a team return is positive and at most one per team-step
    assert all(0 < r <= l_ for r, l_, _ in rows)
    # SB3's episode buffer holds team episodes (not N copies of each)
    assert len(model.ep_info_buffer) == min(len(rows), 100)


def test_actor_reads_only_the_own_observation_and_mappo_critic_the_joint_one():
    for algo in ("ippo", "mappo"):
        env = make_team_env(_cfg(algo), randomized=False)
        venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 1, num_cpus=0, base_class="stable_baselines3")
        torch.manual_seed(0)
        kwargs = {"own_dim": env.own_dim, "critic": "joint" if algo == "mappo" else "own"}
        model = PPO(split_policy_class(), venv, policy_kwargs=kwargs, n_steps=64, batch_size=64)
        rng = np.random.default_rng(0)
        x = rng.uniform(-1, 1, (1, env.observation_space("agent_0").shape[0])).astype(np.float32)
        y = x.copy()
        y[0, env.own_dim :] = rng.uniform(-1, 1, y.shape[1] - env.own_dim)  # another joint part, same own part
        with torch.no_grad():
            ax, vx = model.policy.predict_values(torch.as_tensor(x)), model.policy(torch.as_tensor(x), deterministic=True)[0]
            ay, vy = model.policy.predict_values(torch.as_tensor(y)), model.policy(torch.as_tensor(y), deterministic=True)[0]
        np.testing.assert_array_equal(vx.numpy(), vy.numpy())  # actions: own part only
        assert (float(ax) != float(ay)) == (algo == "mappo")  # values: the joint part only for MAPPO


def test_trained_actor_runs_teams_of_three_and_six(tmp_path):
    train_marl(_cfg("mappo", 1024), tmp_path)
    policy = MARLPolicy(tmp_path)
    for n in (3, 4, 6):
        res = run_rl(policy, "paper-1", 0, n_agents=n, duration=5.0)
        assert res.record()["steps"] > 0 and np.isfinite(res.record()["position_error_mm"])


def test_cli_trains_mappo_and_refuses_single_agent_flags(tmp_path, capsys):
    from baselines.cli import main

    out = tmp_path / "m"
    args = ["train", "--algo", "mappo", "--timesteps", "200", "--duration", "10", "--dt", "0.1", "--substeps", "2",
            "--n-envs", "2", "--set", "n_steps=64", "batch_size=128", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    assert "team-steps" in capsys.readouterr().out and (out / "model.zip").exists()
    import json

    saved = json.loads((out / "config.json").read_text())
    assert saved["team_steps"] == 200 and saved["training"]["agent_steps"] == 4 * saved["training"]["team_steps"]
    with pytest.raises(SystemExit) as exc:
        main(["train", "--algo", "ippo", "--fields", "error", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and "--fields" in capsys.readouterr().err


def test_shipped_mappo_policy_loads_through_the_registry_and_acts():
    from baselines.study.evaluate import run_episode
    from baselines.study.policies import SHIPPED_POLICY, load_policy

    path = SHIPPED_POLICY.parent / "mappo-paper-1"
    policy = load_policy(str(path))
    assert isinstance(policy, MARLPolicy) and policy.period == 0.1
    rec, _ = run_episode(policy, "paper-1", 0, duration=10.0)
    assert rec["steps"] == 100 and rec["success"] and rec["position_error_mm"] < 100


def test_warm_start_continues_from_the_source_weights_and_records_the_chain(tmp_path):
    import json

    src = tmp_path / "src"
    model, _ = train_marl(_cfg("mappo", 256), src)
    # same weights before learning: a warm-started model with 0 updates acts as its source
    cfg = marl_config("mappo", "paper-1", 256, 1, overrides=SMOKE, n_envs=2, ppo={"n_steps": 64, "batch_size": 128},
                      init_from=src)
    fresh = marl_config("mappo", "paper-1", 256, 1, overrides=SMOKE, n_envs=2, ppo={"n_steps": 64, "batch_size": 128})
    env = make_team_env(cfg, randomized=False)
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 1, num_cpus=0, base_class="stable_baselines3")
    kwargs = {"own_dim": env.own_dim, "critic": "joint", "net_arch": [64, 64]}
    from baselines.rl.marl import warm_start

    x = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (5, env.observation_space("agent_0").shape[0])),
                        dtype=torch.float32)
    torch.manual_seed(5)  # SuperSuit's VecEnv cannot take PPO(seed=...)
    started = PPO(split_policy_class(), venv, policy_kwargs=kwargs, n_steps=64, batch_size=64)
    warm_start(started, cfg)
    untouched = PPO(split_policy_class(), venv, policy_kwargs=kwargs, n_steps=64, batch_size=64)
    with torch.no_grad():
        a_src = model.policy(x, deterministic=True)[0]
        np.testing.assert_array_equal(started.policy(x, deterministic=True)[0].numpy(), a_src.numpy())
        assert not np.array_equal(untouched.policy(x, deterministic=True)[0].numpy(), a_src.numpy())
        np.testing.assert_array_equal(started.policy.log_std.numpy(), model.policy.log_std.numpy())
    # log_std_init given: the action noise restarts there, the weights stay the source's
    cfg_noise = marl_config("mappo", "paper-1", 256, 1, overrides=SMOKE, n_envs=2,
                            ppo={"n_steps": 64, "batch_size": 128, "log_std_init": -2.5}, init_from=src)
    assert "log_std_init" not in cfg_noise["ppo"] and cfg_noise["init_from"]["reset_log_std"]
    warm_start(started, cfg_noise)
    np.testing.assert_allclose(started.policy.log_std.detach().numpy(), -2.5)
    # the chained run's record: its own steps and the source's
    _, saved = train_marl(cfg, tmp_path / "next")
    t, src_cfg = saved["training"], json.loads((src / "config.json").read_text())
    assert t["total_team_steps"] == t["team_steps"] + src_cfg["training"]["team_steps"]
    assert saved["init_from"]["chain"][0]["team_steps"] == src_cfg["training"]["team_steps"]
    assert "total_team_steps" not in fresh


@pytest.mark.parametrize(("change", "match"), [
    ({"mode": {"team_view": "own"}}, "team_view"),
    ({"ppo": {"net_arch": [32]}}, "net_arch"),
    ({"algo": "ippo"}, "algo"),
])
def test_warm_start_refuses_a_source_of_another_layout(tmp_path, change, match):
    train_marl(_cfg("mappo", 128), tmp_path)
    kwargs = {"overrides": SMOKE, "mode": change.get("mode"), "ppo": change.get("ppo"), "init_from": tmp_path}
    with pytest.raises(ValueError, match=match):
        marl_config(change.get("algo", "mappo"), "paper-1", 128, 0, **kwargs)
    with pytest.raises(ValueError, match="does not exist"):
        marl_config("mappo", "paper-1", 128, 0, init_from=tmp_path / "nothing")
    with pytest.raises(ValueError, match="log_std_init"):
        marl_config("mappo", "paper-1", 128, 0, ppo={"log_std_init": "big"})
    with pytest.raises(ValueError, match="net_arch"):
        marl_config("mappo", "paper-1", 128, 0, ppo={"net_arch": [0]})


def test_cli_init_from_only_for_multi_agent_learners(tmp_path, capsys):
    from baselines.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["train", "--algo", "ppo", "--init-from", str(tmp_path), "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and "--init-from" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["train", "--algo", "mappo", "--init-from", str(tmp_path / "none"), "--out", str(tmp_path / "y")])
    assert exc.value.code == 2 and "does not exist" in capsys.readouterr().err
