"""IPPO and MAPPO on SB3 (baselines.rl.marl): the split policy, team-step accounting, one monitor
row per team episode, randomization by default, and a trained actor that runs any team size."""

import copy

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")
torch = pytest.importorskip("torch")
ss = pytest.importorskip("supersuit")
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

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


@pytest.mark.parametrize("name", ["mappo-paper-1", "ippo-paper-1"])
def test_shipped_marl_policies_load_through_the_registry_and_act(name):
    import hashlib
    import json

    from baselines.study.evaluate import run_episode
    from baselines.study.policies import SHIPPED_POLICY, load_policy

    path = SHIPPED_POLICY.parent / name
    policy = load_policy(str(path))
    assert isinstance(policy, MARLPolicy) and policy.period == 0.1 and policy.config["algo"] == name.split("-")[0]
    # the warm start's source is shipped beside it: the model its config names, by SHA-256
    source = json.loads((path / "config.json").read_text())["init_from"]
    assert hashlib.sha256((path / "stage1" / "model.zip").read_bytes()).hexdigest() == source["model_sha256"]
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


class _StopAt(BaseCallback):
    """Ctrl-C once the run has taken ``team_steps`` team-steps; notes the monitor file's rows then."""

    def __init__(self, team_steps, n_agents=4, out=None):
        super().__init__()
        self.stop, self.n, self.out = team_steps * n_agents, n_agents, out
        self.rows_seen = None
        self.start_state = None

    def _on_training_start(self):
        self.start_state = ({k: v.clone() for k, v in self.model.policy.state_dict().items()},
                            copy.deepcopy(self.model.policy.optimizer.state_dict()))  # its tensors change in place

    def _on_step(self):
        if self.out is not None and self.model.num_timesteps >= self.stop:
            assert not list(self.out.glob(".*monitor*")), "the monitor is written under its own name"
            self.rows_seen = (_monitor_rows(self.out / "monitor.csv"), len(self.model.get_env().episodes))
            raise KeyboardInterrupt
        return True


def _monitor_rows(path):
    """(return, length) of each row of a TeamMonitor CSV (after its comment line and header)."""
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    assert lines[0] == "r,l,t"
    return [(float(r), int(float(l_))) for r, l_, _ in (line.split(",") for line in lines[1:])]


def test_interrupted_warm_started_run_resumes_from_its_checkpoint_to_the_asked_team_steps(tmp_path):
    import json

    from baselines.rl.train import latest_checkpoint, read_monitor
    from baselines.study.outputs import read_manifest

    src, out = tmp_path / "src", tmp_path / "run"
    train_marl(_cfg("mappo", 128), src)
    # one rollout = 64 steps x 2 copies = 128 team-steps; a checkpoint every rollout
    cfg = marl_config("mappo", "paper-1", 512, 0, overrides=SMOKE, n_envs=2, ppo={"n_steps": 64, "batch_size": 128},
                      init_from=src, checkpoint_freq=128)
    stop = _StopAt(256, out=out)
    with pytest.raises(KeyboardInterrupt):
        train_marl(cfg, out, callback=stop)
    assert read_manifest(out)["status"] == "partial" and not (out / "model.zip").exists()
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["model_128_steps.zip", "model_256_steps.zip"]
    rows, episodes = stop.rows_seen
    assert len(rows) == episodes > 0  # visible during training, flushed per row
    mid = json.loads((out / "config.json").read_text())
    assert mid["training"]["finished"] is False and mid["training"]["team_steps"] == 256
    assert mid["training"]["team_episodes"] == len(_monitor_rows(out / "monitor.csv"))
    ckpt = PPO.load(out / "checkpoints" / "model_256_steps.zip", device="cpu",
                    custom_objects={"policy_class": split_policy_class()})
    assert ckpt.num_timesteps == 256 * 4

    watch = _StopAt(10**9)
    model, saved = train_marl({"team_steps": 640}, out, resume=True, callback=watch)  # --timesteps raises the total
    t = saved["training"]
    assert (t["team_steps"], t["agent_steps"], model.num_timesteps, t["finished"]) == (640, 2560, 2560, True)
    assert [s_["from_team_step"] for s_ in t["sessions"]] == [0, 256] and t["wall_time_s"] > mid["training"]["wall_time_s"]
    assert t["total_team_steps"] == 640 + 128  # the warm start's source counted once
    # the resumed session starts from the checkpoint's weights and optimizer state, not from the source's weights
    weights, optim = watch.start_state
    src_model = PPO.load(src / "model.zip", device="cpu", custom_objects={"policy_class": split_policy_class()})
    src_weights = src_model.policy.state_dict()
    for k, v in ckpt.policy.state_dict().items():
        np.testing.assert_array_equal(weights[k].numpy(), v.numpy())
    assert any(not np.array_equal(weights[k].numpy(), src_weights[k].numpy()) for k in weights)
    ref = ckpt.policy.optimizer.state_dict()["state"]
    assert ref and all(np.array_equal(optim["state"][i]["exp_avg"].numpy(), ref[i]["exp_avg"].numpy()) for i in ref)
    # the monitor files add up: every team episode of both sessions once, within the team-steps taken
    first, second = _monitor_rows(out / "monitor.csv"), _monitor_rows(out / "resumed_256.monitor.csv")
    assert len(first) + len(second) == t["team_episodes"] and sum(l_ for _, l_ in first) <= 256
    x, y = read_monitor(out)
    assert len(x) == t["team_episodes"] and x.max() <= 640 and x[len(first):].min() > 256
    np.testing.assert_array_equal(y, [r for r, _ in first + second])
    assert latest_checkpoint(out)[1] == 640
    manifest = read_manifest(out)
    assert manifest["status"] == "complete"
    assert {"model.zip", "config.json", "monitor.csv", "resumed_256.monitor.csv"} <= set(manifest["files"])
    assert manifest["files"]["monitor.csv"]["bytes"] == (out / "monitor.csv").stat().st_size
    with pytest.raises(ValueError, match="holds checkpoints"):
        train_marl(_cfg("mappo", 128), out)
    with pytest.raises(ValueError, match="whole run config"):
        train_marl({"team_steps": 128}, tmp_path / "empty", resume=True)


def test_cli_resumes_mappo_and_raises_the_total(tmp_path, capsys):
    import json

    from baselines.cli import main

    out = tmp_path / "m"
    args = ["train", "--algo", "mappo", "--duration", "10", "--dt", "0.1", "--substeps", "2", "--n-envs", "2",
            "--set", "n_steps=64", "batch_size=128", "--checkpoint-freq", "128", "--out", str(out), "--no-progress"]
    assert main(args + ["--timesteps", "128", "--resume"]) == 0  # nothing to resume: from scratch
    assert "starting from scratch" in capsys.readouterr().out
    assert main(args + ["--timesteps", "256", "--resume"]) == 0
    printed = capsys.readouterr().out
    assert "team-step 128" in printed and "256 team-steps" in printed
    saved = json.loads((out / "config.json").read_text())
    assert saved["team_steps"] == 256 and saved["checkpoint_freq"] == 128 and saved["training"]["agent_steps"] == 1024
    assert (out / "resumed_128.monitor.csv").exists()
    with pytest.raises(SystemExit) as exc:
        main(args + ["--timesteps", "256"])
    assert exc.value.code == 2 and "--resume" in capsys.readouterr().err


def test_training_is_reproducible_from_its_seed(tmp_path):
    """The same command gives the same model: what lets a shipped policy's README name its command."""
    import json

    first, _ = train_marl(_cfg("mappo", 256), tmp_path / "a")
    again, _ = train_marl(_cfg("mappo", 256), tmp_path / "b")
    other, _ = train_marl(marl_config("mappo", "paper-1", 256, 1, overrides=SMOKE, n_envs=2,
                                      ppo={"n_steps": 64, "batch_size": 128}), tmp_path / "c")
    a, b, c = (m.policy.state_dict() for m in (first, again, other))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    rows = [(tmp_path / d / "monitor.csv").read_text().splitlines()[2:] for d in ("a", "b")]
    assert [r.split(",")[:2] for r in rows[0]] == [r.split(",")[:2] for r in rows[1]]  # returns and lengths (not times)
    assert json.loads((tmp_path / "a" / "config.json").read_text())["seed"] == 0
