"""Short training runs (tiny networks, a few thousand steps): both adapters, files, resume, save/load."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import cli
from baselines.rl.policy import RLPolicy
from baselines.rl.train import (
    CONFIG_FILE,
    CURVE_FILE,
    MODEL_FILE,
    VECNORM_FILE,
    build_config,
    latest_checkpoint,
    make_single_env,
    make_vec_env,
    parse_randomize,
    train,
)
from baselines.rl.vec_env import CoopManipVecEnv
from baselines.study.policies import run_rl

TINY_PPO = {"n_steps": 64, "batch_size": 64, "n_epochs": 2,
            "policy_kwargs": {"net_arch": [16], "activation_fn": "tanh", "log_std_init": -1.0}}
TINY_OFF_POLICY = {"learning_starts": 100, "buffer_size": 5000, "batch_size": 32, "policy_kwargs": {"net_arch": [16]}}


def _cfg(adapter: str, timesteps: int = 2048, algo: str = "ppo", **kw):
    over = TINY_PPO if algo == "ppo" else TINY_OFF_POLICY
    return build_config(algo, "paper-1", timesteps, 0, duration=3.0, adapter=adapter, n_envs=2, algo_overrides=over,
                        checkpoint_freq=1024, **kw)


@pytest.mark.parametrize("adapter", ["centralized", "shared"])
def test_ppo_trains_saves_and_reloads(tmp_path, adapter):
    out = tmp_path / adapter
    cfg = train(_cfg(adapter), out, progress_bar=False)
    for name in (MODEL_FILE, VECNORM_FILE, CONFIG_FILE, CURVE_FILE, "monitor.csv"):
        assert (out / name).exists(), name
    assert any((out / "tb").iterdir())
    saved = json.loads((out / CONFIG_FILE).read_text())
    assert saved["period"] == saved["env"]["overrides"]["dt"] == cfg["period"]
    assert saved["training"]["finished"] and saved["training"]["num_timesteps"] >= 2048
    assert latest_checkpoint(out) is not None
    # the saved policy acts through the public API, deterministically
    pol = RLPolicy(out)
    assert pol.period == saved["period"]
    a = run_rl(pol, "paper-1", seed=3, duration=1.0).record()
    b = run_rl(RLPolicy(out), "paper-1", seed=3, duration=1.0).record()
    assert a == b


def test_save_load_round_trip_gives_the_same_actions(tmp_path):
    from stable_baselines3 import PPO

    cfg = _cfg("centralized")
    env = make_single_env(cfg)
    model = PPO("MlpPolicy", env, seed=1, device="cpu", n_steps=64, batch_size=64, policy_kwargs={"net_arch": [16]})
    model.learn(128)
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    before, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "m.zip")
    after, _ = PPO.load(tmp_path / "m.zip", device="cpu").predict(obs, deterministic=True)
    np.testing.assert_array_equal(before, after)


def test_resume_continues_from_the_last_checkpoint(tmp_path):
    out = tmp_path / "run"
    train(_cfg("centralized", timesteps=1024), out, progress_bar=False)
    assert latest_checkpoint(out)[1] == 1024
    cfg = train({"timesteps": 2048}, out, resume=True, progress_bar=False)
    assert cfg["training"]["num_timesteps"] >= 2048
    assert latest_checkpoint(out)[1] == 2048
    assert (out / "resumed_1024.monitor.csv").exists()
    from baselines.rl.train import read_monitor

    x, _ = read_monitor(out)
    assert x.max() > 1024  # the curve covers both sessions


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_algorithms_run(tmp_path, algo):
    cfg = train(_cfg("centralized", timesteps=300, algo=algo), tmp_path / algo, progress_bar=False)
    assert cfg["algo"] == algo and (tmp_path / algo / MODEL_FILE).exists()


def test_cli_train_with_randomization(tmp_path):
    out = tmp_path / "cli"
    rc = cli.main(["train", "--algo", "ppo", "--timesteps", "256", "--out", str(out), "--duration", "2", "--n-envs", "2",
                   "--no-progress", "--randomize", "fault", "mass=0.8:1.2",
                   "--set", "n_steps=64", "batch_size=64", "policy_kwargs={\"net_arch\": [8]}"])
    assert rc == 0
    cfg = json.loads((out / CONFIG_FILE).read_text())
    assert cfg["env"]["randomization"]["mass"] == [0.8, 1.2]
    assert cfg["env"]["randomization"]["fault"]["efficiency"] == [0.3, 1.0]
    assert cfg["algo_kwargs"]["policy_kwargs"]["net_arch"] == [8]
    with pytest.raises(ValueError, match="gravity"):
        parse_randomize(["gravity"])
    with pytest.raises(SystemExit):  # the command line says so and exits
        cli.main(["train", "--out", str(tmp_path / "bad"), "--randomize", "gravity"])
    with pytest.raises(SystemExit):  # an existing model is never overwritten
        cli.main(["train", "--out", str(out), "--timesteps", "256"])


@pytest.mark.parametrize("adapter", ["centralized", "shared"])
def test_training_runs_on_the_batched_vec_env(adapter):
    cfg = _cfg(adapter, randomize={"mass": [0.8, 1.2]})
    venv = make_vec_env(cfg, seed=0)
    inner = venv.unwrapped
    assert isinstance(inner, CoopManipVecEnv) and inner.mode == adapter and inner.n_copies == 2
    assert inner.randomization is not None and inner.base.duration == 3.0
    assert venv.num_envs == (2 if adapter == "centralized" else 8)
    venv.close()
