"""``coopmanip train``: train an SB3 policy (PPO, SAC or TD3) on a scenario.

::

    coopmanip train --algo ppo --scenario paper-1 --timesteps 600000 --seed 0 --out runs/ppo1
    coopmanip train ... --out runs/ppo1 --resume            # continue from the last checkpoint
    coopmanip train ... --dt 0.05 --duration 40 --randomize fault mass=0.8:1.2

Everything not given on the command line comes from :mod:`baselines.hyperparams`. The output
directory holds:

- ``model.zip`` (the SB3 model), ``vecnormalize.pkl`` (observation/reward normalization
  statistics), ``config.json`` (the run config: algorithm and its arguments, adapter,
  observation fields, scenario overrides, among them the control period ``dt``, shaping,
  randomization, seed, versions, wall time);
- ``checkpoints/`` (``CheckpointCallback``: model, VecNormalize and, off-policy, replay buffer),
  ``tb/`` (TensorBoard), ``monitor.csv`` (episode reward and length, ``VecMonitor``; a resumed
  session writes ``resumed_<step>.monitor.csv``) and
  ``training_curve.png`` (episode reward against timesteps).
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from baselines.adapters import (
    CentralizedEnv, DomainRandomization, FaultRandomization, RewardShaping, SharedPolicyVecEnv,
)
from baselines.hyperparams import ACTIVATIONS, ALGOS, run_config

MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
CONFIG_FILE = "config.json"
CURVE_FILE = "training_curve.png"
CKPT_DIR = "checkpoints"
CKPT_PREFIX = "model"

#: ``--randomize NAME[=LO:HI]`` defaults
RANDOMIZE_DEFAULTS: dict[str, Any] = {
    "fault": (0.3, 1.0),       # efficiency range; probability 0.5, time uniform over the episode, per axis
    "mass": (0.7, 1.4),        # mass scale (inertia scaled with it)
    "inertia": (0.8, 1.25),    # extra inertia scale
    "saturation": (0.4, 1.0),  # per-axis limit [N, N m], probability 0.5
    "noise": (0.0, 2.0),       # sensor-noise scale
}


def parse_randomize(items: list[str] | None) -> dict | None:
    """``["fault", "mass=0.8:1.2"]`` -> the ``DomainRandomization`` dict of the run config."""
    if not items:
        return None
    d: dict[str, Any] = {}
    for item in items:
        for part in item.split(","):
            if not part:
                continue
            name, _, rng = part.partition("=")
            if name not in RANDOMIZE_DEFAULTS:
                raise SystemExit(f"--randomize: unknown item {name!r}; known: {sorted(RANDOMIZE_DEFAULTS)}")
            if rng:
                try:
                    lo, hi = (float(x) for x in rng.split(":"))
                except ValueError:
                    raise SystemExit(f"--randomize {part!r}: expected NAME=LO:HI") from None
            else:
                lo, hi = RANDOMIZE_DEFAULTS[name]
            if name == "fault":
                d["fault"] = {"probability": 0.5, "time": None, "efficiency": [lo, hi], "per_axis": True}
            else:
                d[name] = [lo, hi]
    DomainRandomization.from_dict(d)  # validate now
    return d


# -----------------------------------------------------------------------------------------
# Building blocks (also used by baselines.evaluate and the tests)
# -----------------------------------------------------------------------------------------
def _env_kwargs(env_cfg: dict) -> dict:
    over = {k: (tuple(v) if isinstance(v, list) else v) for k, v in env_cfg["overrides"].items()}
    return {
        "fields": tuple(env_cfg["fields"]),
        "randomization": DomainRandomization.from_dict(env_cfg.get("randomization")),
        "shaping": RewardShaping(**env_cfg.get("shaping", {})),
        **over,
    }


def make_single_env(cfg: dict, scenario: str | None = None, **extra: Any) -> CentralizedEnv:
    """One :class:`CentralizedEnv` built from a run config (``extra`` overrides scenario fields)."""
    kw = _env_kwargs(cfg["env"])
    kw.update(extra)
    return CentralizedEnv(scenario or cfg["scenario"], **kw)


def make_vec_env(cfg: dict, seed: int | None, monitor_file: str | None = None):
    """The training VecEnv of a run config: adapter, ``n_envs`` copies, VecMonitor (not normalized)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    env_cfg = cfg["env"]
    n = int(env_cfg["n_envs"])
    if env_cfg["adapter"] == "centralized":
        venv = DummyVecEnv([lambda: make_single_env(cfg) for _ in range(n)])
        if seed is not None:
            venv.seed(seed)
    elif env_cfg["adapter"] == "shared":
        venv = SharedPolicyVecEnv(cfg["scenario"], n, seed=seed, **_env_kwargs(env_cfg))
    else:
        raise ValueError(f"unknown adapter {env_cfg['adapter']!r}; use 'centralized' or 'shared'")
    return VecMonitor(venv, filename=monitor_file)


def algo_class(name: str):
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[name]


def _algo_kwargs(cfg: dict, action_dim: int) -> dict:
    import torch

    kw = copy.deepcopy(cfg["algo_kwargs"])
    pk = kw.get("policy_kwargs", {})
    if "activation_fn" in pk:
        name = pk["activation_fn"]
        if name not in ACTIVATIONS:
            raise ValueError(f"activation_fn must be one of {ACTIVATIONS}, got {name!r}")
        pk["activation_fn"] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[name]
    if "action_noise_std" in kw:
        from stable_baselines3.common.noise import NormalActionNoise

        std = float(kw.pop("action_noise_std"))
        kw["action_noise"] = NormalActionNoise(np.zeros(action_dim), std * np.ones(action_dim))
    return kw


def latest_checkpoint(out: Path) -> tuple[Path, int] | None:
    """(path of the newest checkpoint model, its timestep) in ``out/checkpoints``, or None."""
    best = None
    for p in (out / CKPT_DIR).glob(f"{CKPT_PREFIX}_*_steps.zip"):
        m = re.fullmatch(rf"{CKPT_PREFIX}_(\d+)_steps\.zip", p.name)
        if m and (best is None or int(m.group(1)) > best[1]):
            best = (p, int(m.group(1)))
    return best


def versions() -> dict:
    import gymnasium
    import pettingzoo
    import stable_baselines3
    import torch

    return {
        "python": platform.python_version(), "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__, "gymnasium": gymnasium.__version__, "pettingzoo": pettingzoo.__version__,
    }


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def save_config(cfg: dict, path: Path) -> None:
    path.write_text(json.dumps(cfg, indent=2, default=_json_default) + "\n")


# -----------------------------------------------------------------------------------------
# Training
# -----------------------------------------------------------------------------------------
def build_config(
    algo: str, scenario: str, timesteps: int, seed: int, *, dt: float | None = None, substeps: int | None = None,
    duration: float | None = None, adapter: str | None = None, n_envs: int | None = None,
    randomize: dict | None = None, algo_overrides: dict | None = None, env_overrides: dict | None = None,
    checkpoint_freq: int = 100_000,
) -> dict:
    """The run config: :func:`baselines.hyperparams.run_config` plus the command line's choices."""
    cfg = run_config(algo, scenario)
    env = cfg["env"]
    if dt is not None:
        env["overrides"]["dt"] = float(dt)
        if substeps is None:  # keep the physics step at 0.01 s
            env["overrides"]["physics_substeps"] = max(1, int(round(dt / 0.01)))
    if substeps is not None:
        env["overrides"]["physics_substeps"] = int(substeps)
    if duration is not None:
        env["overrides"]["duration"] = float(duration)
    if adapter is not None:
        env["adapter"] = adapter
    if n_envs is not None:
        env["n_envs"] = int(n_envs)
    if randomize is not None:
        env["randomization"] = randomize
    for k, v in (env_overrides or {}).items():
        env[k] = v
    for k, v in (algo_overrides or {}).items():
        cfg["algo_kwargs"][k] = v
    cfg.update(seed=int(seed), timesteps=int(timesteps), checkpoint_freq=int(checkpoint_freq))
    cfg["period"] = float(env["overrides"]["dt"])
    cfg["physics_dt"] = cfg["period"] / int(env["overrides"].get("physics_substeps", 1))
    return cfg


def train(cfg: dict, out: str | Path, resume: bool = False, progress_bar: bool = True, verbose: int = 0, threads: int = 1) -> dict:
    """Train (or resume) the run of ``cfg`` into ``out``; returns the saved config."""
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(int(threads))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = latest_checkpoint(out) if resume else None
    if resume and ckpt is None:
        print(f"--resume: no checkpoint in {out / CKPT_DIR}; starting from scratch")
    if ckpt is not None:
        saved = json.loads((out / CONFIG_FILE).read_text())
        saved["timesteps"] = max(int(cfg.get("timesteps", saved["timesteps"])), saved["timesteps"]) if cfg else saved["timesteps"]
        cfg = saved
    cfg = copy.deepcopy(cfg)
    cls = algo_class(cfg["algo"])
    start = ckpt[1] if ckpt is not None else 0
    # VecMonitor's file names must end in "monitor.csv"; a resumed session writes its own file
    monitor = out / ("monitor.csv" if start == 0 else f"resumed_{start}.monitor.csv")
    venv = make_vec_env(cfg, cfg["seed"], monitor_file=str(monitor))
    on_policy = cfg["algo"] == "ppo"
    norm = cfg["env"]["normalize"]
    if ckpt is not None:
        venv = VecNormalize.load(str(out / CKPT_DIR / f"{CKPT_PREFIX}_vecnormalize_{start}_steps.pkl"), venv)
        venv.training = True
        model = cls.load(str(ckpt[0]), env=venv, device="cpu", tensorboard_log=str(out / "tb"))
        rb = out / CKPT_DIR / f"{CKPT_PREFIX}_replay_buffer_{start}_steps.pkl"
        if not on_policy and rb.exists():
            model.load_replay_buffer(str(rb))
    else:
        gamma = float(cfg["algo_kwargs"].get("gamma", 0.99))
        venv = VecNormalize(venv, gamma=gamma, **norm)
        kwargs = _algo_kwargs(cfg, int(np.prod(venv.action_space.shape)))
        model = cls("MlpPolicy", venv, seed=cfg["seed"], device="cpu", tensorboard_log=str(out / "tb"), verbose=verbose, **kwargs)
        cfg["versions"] = versions()
        # provenance: the training scenario as it was (presets may be recalibrated later)
        cfg["scenario_config"] = repr(make_single_env(cfg).config)
        cfg["command"] = cfg.get("command") or "coopmanip train " + " ".join(sys.argv[1:])
        cfg["training"] = {"wall_time_s": 0.0, "num_timesteps": 0, "finished": False}
        save_config(cfg, out / CONFIG_FILE)
    save_freq = max(1, int(cfg["checkpoint_freq"]) // venv.num_envs)
    callback = CheckpointCallback(
        save_freq=save_freq, save_path=str(out / CKPT_DIR), name_prefix=CKPT_PREFIX,
        save_replay_buffer=not on_policy, save_vecnormalize=True,
    )
    remaining = int(cfg["timesteps"]) - int(model.num_timesteps)
    t0 = time.perf_counter()
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=callback, progress_bar=progress_bar, tb_log_name="run", reset_num_timesteps=ckpt is None)
    wall = time.perf_counter() - t0
    model.save(str(out / MODEL_FILE))
    venv.save(str(out / VECNORM_FILE))
    venv.close()
    cfg["training"] = {
        "wall_time_s": round(float(cfg.get("training", {}).get("wall_time_s", 0.0)) + wall, 1),
        "num_timesteps": int(model.num_timesteps),
        "finished": True,
        "steps_per_second": round(max(remaining, 0) / wall, 1) if wall > 0 else None,
    }
    save_config(cfg, out / CONFIG_FILE)
    try:
        plot_training_curve(out)
    except Exception as exc:  # a plot must not lose a trained model
        print(f"training curve not plotted: {exc}")
    return cfg


def read_monitor(out: Path) -> tuple[np.ndarray, np.ndarray]:
    """(timesteps at each episode end, episode reward) from the run's monitor files."""
    import csv

    def offset(p: Path) -> int:
        m = re.fullmatch(r"resumed_(\d+)\.monitor\.csv", p.name)
        return int(m.group(1)) if m else 0

    xs, ys = [], []
    files = sorted([p for p in out.glob("*monitor.csv")], key=offset)
    for f in files:
        start = offset(f)
        with f.open() as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
        if not rows:
            continue
        header = rows[0]
        ir, il = header.index("r"), header.index("l")
        steps = start
        for r in rows[1:]:
            steps += int(float(r[il]))
            xs.append(steps)
            ys.append(float(r[ir]))
    return np.array(xs), np.array(ys)


def plot_training_curve(out: str | Path) -> Path:
    """Episode reward against (approximate) timesteps: the sum of the episode lengths so far."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    x, y = read_monitor(out)
    cfg = json.loads((out / CONFIG_FILE).read_text())
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    if len(x):
        ax.plot(x, y, ".", ms=2, alpha=0.35, label="episode")
        k = max(1, min(50, len(y) // 10))
        if len(y) >= k:
            ax.plot(x[k - 1 :], np.convolve(y, np.ones(k) / k, mode="valid"), "-", lw=1.5, label=f"mean of {k}")
        sh = cfg["env"].get("shaping", {})
        if sh.get("transform") == "exp" and not sh.get("offset"):
            n_steps = round(float(cfg["env"]["overrides"]["duration"]) / float(cfg["period"]))
            ax.axhline(n_steps, color="k", ls="--", lw=0.8, label=f"bound ({n_steps} steps x 1)")
        ax.legend(loc="lower right")
    ax.set_xlabel("timesteps (sum of episode lengths)")
    ax.set_ylabel("episode reward (shaped, unnormalized)")
    ax.set_title(f"{cfg['algo'].upper()} {cfg['env']['adapter']} on {cfg['scenario']} "
                 f"(dt = {cfg['period']} s, {cfg['env']['overrides'].get('duration')} s episodes)", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out / CURVE_FILE
    fig.savefig(path)
    plt.close(fig)
    return path


def _fields(names: list[str]) -> list[str]:
    from baselines.adapters import ERROR_FIELDS, FULL_FIELDS, TRACKING_FIELDS

    named = {"full": FULL_FIELDS, "tracking": TRACKING_FIELDS, "error": ERROR_FIELDS}
    if len(names) == 1 and names[0] in named:
        return list(named[names[0]])
    return list(names)


def _parse_value(s: str) -> Any:
    try:
        return json.loads(s)
    except json.JSONDecodeError:
        return s


def _kv(item: str) -> tuple[str, Any]:
    k, eq, v = item.partition("=")
    if not eq or not k:
        raise SystemExit(f"expected KEY=VALUE, got {item!r}")
    return k, _parse_value(v)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="coopmanip train", description="Train an SB3 policy on a coopmanip scenario.")
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--scenario", default="paper-1")
    p.add_argument("--timesteps", type=int, default=None, help="total environment steps (default 200000; on --resume: the saved run's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in OUT/checkpoints")
    p.add_argument("--dt", type=float, default=None, help="control period [s] (default from hyperparams: 0.05; sub-steps keep the physics step at 0.01 s)")
    p.add_argument("--substeps", type=int, default=None, help="RK4 sub-steps per control period")
    p.add_argument("--duration", type=float, default=None, help="training episode length [s] (default from hyperparams: 40)")
    p.add_argument("--adapter", choices=("centralized", "shared"), default=None)
    p.add_argument("--n-envs", type=int, default=None, help="environment copies")
    p.add_argument("--fields", nargs="+", default=None, help="observation fields (baselines.adapters), or one of: full, tracking, error")
    p.add_argument("--randomize", nargs="*", default=None, metavar="NAME[=LO:HI]",
                   help=f"domain randomization, any of {sorted(RANDOMIZE_DEFAULTS)} (defaults: {RANDOMIZE_DEFAULTS})")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override an algorithm argument (JSON value), e.g. learning_rate=1e-3")
    p.add_argument("--env-set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="override a scenario field for training (JSON value), e.g. reward_weights=[1,1,0.1]")
    p.add_argument("--checkpoint-freq", type=int, default=100_000, help="checkpoint every this many timesteps")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verbose", type=int, default=0)
    a = p.parse_args(argv)
    out = Path(a.out)
    if a.resume and latest_checkpoint(out) is not None:
        cfg = {"timesteps": a.timesteps} if a.timesteps is not None else {}
    else:
        if (out / MODEL_FILE).exists() and not a.resume:
            raise SystemExit(f"{out / MODEL_FILE} exists: choose another --out or pass --resume")
        overrides = dict(_kv(item) for item in a.set)
        env_set = dict(_kv(item) for item in a.env_set)
        cfg = build_config(
            a.algo, a.scenario, a.timesteps if a.timesteps is not None else 200_000, a.seed, dt=a.dt, substeps=a.substeps,
            duration=a.duration, adapter=a.adapter, n_envs=a.n_envs, randomize=parse_randomize(a.randomize),
            algo_overrides=overrides, checkpoint_freq=a.checkpoint_freq,
            env_overrides={"fields": _fields(a.fields)} if a.fields else None,
        )
        cfg["env"]["overrides"].update(env_set)
        cfg["command"] = "coopmanip train " + " ".join(argv if argv is not None else sys.argv[1:])
    cfg = train(cfg, out, resume=a.resume, progress_bar=not a.no_progress, verbose=a.verbose, threads=a.threads)
    t = cfg["training"]
    print(f"trained {cfg['algo']} for {t['num_timesteps']} steps in {t['wall_time_s']:.0f} s -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
