"""Training an SB3 policy (PPO, SAC or TD3) on a scenario (``coopmanip train``, :mod:`baselines.cli`).

::

    coopmanip train --algo ppo --scenario paper-1 --timesteps 600000 --seed 0 --out runs/ppo1
    coopmanip train ... --out runs/ppo1 --resume            # continue from the last checkpoint
    coopmanip train ... --dt 0.05 --duration 40 --randomize fault mass=0.8:1.2

The learner acts on :class:`baselines.rl.vec_env.CoopManipVecEnv` (the batched core; adapter
``centralized`` or ``shared`` is its ``mode``). Everything not given on the command line comes
from :mod:`baselines.hyperparams`. The output directory holds:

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

import copy
import json
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from baselines.hyperparams import ACTIVATIONS, run_config
from baselines.rl.centralized import CentralizedEnv
from baselines.rl.features import NAMED_FIELDS, RewardShaping
from baselines.rl.randomization import DomainRandomization, rl_scenario
from baselines.study.outputs import OutputFolder, atomic_target, package_versions

MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
CONFIG_FILE = "config.json"
CURVE_FILE = "training_curve.png"
CKPT_DIR = "checkpoints"
CKPT_PREFIX = "model"

#: physics step [s] that ``--dt`` keeps by choosing the sub-steps (the scripted controllers' control period)
PHYSICS_DT = 0.01
#: a checkpoint every this many timesteps, unless asked otherwise
CHECKPOINT_FREQ = 100_000

#: ``--randomize NAME[=LO:HI]`` defaults
RANDOMIZE_DEFAULTS: dict[str, Any] = {
    "fault": (0.3, 1.0),       # efficiency range; probability 0.5, time uniform over the episode, per axis
    "mass": (0.7, 1.4),        # mass scale (inertia scaled with it)
    "inertia": (0.8, 1.25),    # extra inertia scale
    "saturation": (0.4, 1.0),  # per-axis limit [N, N m], probability 0.5
    "noise": (0.0, 2.0),       # sensor-noise scale
}


def parse_randomize(items: list[str] | None) -> dict | None:
    """``["fault", "mass=0.8:1.2"]`` -> the ``DomainRandomization`` dict of the run config.

    Raises ``ValueError`` naming the item for an unknown name or a range that is not ``LO:HI``."""
    if not items:
        return None
    d: dict[str, Any] = {}
    for item in items:
        for part in item.split(","):
            if not part:
                continue
            name, _, rng = part.partition("=")
            if name not in RANDOMIZE_DEFAULTS:
                raise ValueError(f"--randomize: unknown item {name!r}; known: {sorted(RANDOMIZE_DEFAULTS)}")
            if rng:
                try:
                    lo, hi = (float(x) for x in rng.split(":"))
                except ValueError:
                    raise ValueError(f"--randomize {part!r}: expected NAME=LO:HI") from None
            else:
                lo, hi = RANDOMIZE_DEFAULTS[name]
            if name == "fault":
                d["fault"] = {"probability": 0.5, "time": None, "efficiency": [lo, hi], "per_axis": True}
            else:
                d[name] = [lo, hi]
    DomainRandomization.from_dict(d)  # validate now
    return d


# -----------------------------------------------------------------------------------------
# Building blocks (also used by baselines.rl.policy and the tests)
# -----------------------------------------------------------------------------------------
def scenario_overrides(env_cfg: dict) -> dict:
    """The scenario fields a run config's ``env`` section sets (JSON lists back to tuples)."""
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in env_cfg["overrides"].items()}


def env_kwargs(env_cfg: dict) -> dict:
    """The CoopManipVecEnv / CentralizedEnv keyword arguments of a run config's ``env`` section."""
    over = scenario_overrides(env_cfg)
    return {
        "fields": tuple(env_cfg["fields"]),
        "randomization": DomainRandomization.from_dict(env_cfg.get("randomization")),
        "shaping": RewardShaping(**env_cfg.get("shaping", {})),
        **over,
    }


def make_single_env(cfg: dict, scenario: str | None = None, **extra: Any) -> CentralizedEnv:
    """One :class:`CentralizedEnv` built from a run config (``extra`` overrides scenario fields)."""
    kw = env_kwargs(cfg["env"])
    kw.update(extra)
    return CentralizedEnv(scenario or cfg["scenario"], **kw)


def make_vec_env(cfg: dict, seed: int | None, monitor_file: str | None = None):
    """The training VecEnv of a run config: ``n_envs`` copies in a :class:`CoopManipVecEnv` of the
    config's adapter (``mode``), in a ``VecMonitor`` (not normalized)."""
    from stable_baselines3.common.vec_env import VecMonitor

    from baselines.rl.vec_env import CoopManipVecEnv

    env_cfg = cfg["env"]
    venv = CoopManipVecEnv(cfg["scenario"], int(env_cfg["n_envs"]), mode=env_cfg["adapter"], seed=seed, **env_kwargs(env_cfg))
    return VecMonitor(venv, filename=monitor_file)


def algo_class(name: str):
    """The SB3 algorithm class by name (``ppo``, ``sac``, ``td3``)."""
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[name]


#: keys of a run config's ``algo_kwargs`` that :func:`_algo_kwargs` turns into SB3 arguments
_CONFIG_ONLY_KWARGS = ("action_noise_std",)


def check_algo_overrides(algo: str, overrides: dict) -> None:
    """Raises ``ValueError`` naming the keys of ``overrides`` (``--set``) that the SB3 class of
    ``algo`` does not take, and the ones it does."""
    import inspect

    params = inspect.signature(algo_class(algo).__init__).parameters
    known = {k for k in params if k not in ("self", "env")} | set(_CONFIG_ONLY_KWARGS)
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"{algo} takes no argument(s) {unknown}; it takes: {sorted(known)}")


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


def monitor_name(start: int) -> str:
    """The monitor file of a training session starting at step ``start`` (0: the first session):
    ``monitor.csv``, then ``resumed_<start>.monitor.csv`` (SB3's monitor names end in ``monitor.csv``)."""
    return "monitor.csv" if start == 0 else f"resumed_{int(start)}.monitor.csv"


def resume_point(out: Path, cfg: dict, resume: bool, steps_key: str = "timesteps") -> tuple[dict, tuple[Path, int] | None]:
    """(the config to train, the newest checkpoint or None). Resuming from a checkpoint, the config
    is the run's ``out/config.json``, its ``steps_key`` total raised to ``cfg[steps_key]`` if that is
    larger (``cfg`` may hold that key only); ``resume`` without a checkpoint says so and keeps ``cfg``."""
    ckpt = latest_checkpoint(out) if resume else None
    if resume and ckpt is None:
        print(f"--resume: no checkpoint in {out / CKPT_DIR}; starting from scratch")
    if ckpt is not None:
        saved = json.loads((out / CONFIG_FILE).read_text())
        saved[steps_key] = max(int(cfg.get(steps_key, saved[steps_key])), int(saved[steps_key]))
        cfg = saved
    return copy.deepcopy(cfg), ckpt


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def save_config(cfg: dict, path: Path) -> None:
    """Write the run config as JSON (atomically: a reader sees the old file or the new one)."""
    with atomic_target(path) as tmp:
        tmp.write_text(json.dumps(cfg, indent=2, default=_json_default) + "\n")


# -----------------------------------------------------------------------------------------
# Training
# -----------------------------------------------------------------------------------------
def build_config(
    algo: str, scenario: str, timesteps: int, seed: int, *, dt: float | None = None, substeps: int | None = None,
    duration: float | None = None, adapter: str | None = None, n_envs: int | None = None,
    randomize: dict | None = None, algo_overrides: dict | None = None, env_overrides: dict | None = None,
    checkpoint_freq: int = CHECKPOINT_FREQ,
) -> dict:
    """The run config: :func:`baselines.hyperparams.run_config` plus the command line's choices.

    ``dt`` without ``substeps`` keeps the physics step at :data:`PHYSICS_DT`."""
    cfg = run_config(algo, scenario)
    env = cfg["env"]
    if dt is not None:
        env["overrides"]["dt"] = float(dt)
        if substeps is None:  # keep the physics step at PHYSICS_DT
            env["overrides"]["physics_substeps"] = max(1, round(dt / PHYSICS_DT))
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


def train(cfg: dict, out: str | Path, resume: bool = False, progress_bar: bool = True, verbose: int = 0,
          threads: int = 1) -> dict:
    """Train (or resume) the run of ``cfg`` into ``out``; returns the saved config. The model, its
    normalization statistics and the curve are written atomically and listed in
    ``OUT/manifest.json`` (:class:`baselines.study.outputs.OutputFolder`), ``partial`` if the
    training is interrupted (the checkpoints in ``OUT/checkpoints`` then resume it)."""
    command = str(cfg.get("command") or "coopmanip train " + " ".join(sys.argv[1:])).split()
    with OutputFolder(out, command=command, config={k: cfg[k] for k in ("algo", "scenario", "seed", "timesteps")
                                                     if k in cfg}) as folder:
        return _train_into(folder, cfg, resume, progress_bar, verbose, threads)


def _train_into(folder: OutputFolder, cfg: dict, resume: bool, progress_bar: bool, verbose: int, threads: int) -> dict:
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(int(threads))
    out = folder.path
    cfg, ckpt = resume_point(out, cfg, resume)
    cls = algo_class(cfg["algo"])
    start = ckpt[1] if ckpt is not None else 0
    monitor = out / monitor_name(start)  # a resumed session writes its own file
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
        kwargs = _algo_kwargs(cfg, int(np.prod(venv.action_space.shape or ())))
        model = cls("MlpPolicy", venv, seed=cfg["seed"], device="cpu", tensorboard_log=str(out / "tb"), verbose=verbose, **kwargs)
        cfg["versions"] = package_versions()
        # provenance: the training scenario as it was (presets may be recalibrated later)
        cfg["scenario_config"] = repr(rl_scenario(cfg["scenario"], **scenario_overrides(cfg["env"])))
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
        model.learn(total_timesteps=remaining, callback=callback, progress_bar=progress_bar, tb_log_name="run",
                    reset_num_timesteps=ckpt is None)
    wall = time.perf_counter() - t0
    with folder.target(MODEL_FILE) as tmp:
        model.save(str(tmp))
    with folder.target(VECNORM_FILE) as tmp:
        venv.save(str(tmp))
    venv.close()
    cfg["training"] = {
        "wall_time_s": round(float(cfg.get("training", {}).get("wall_time_s", 0.0)) + wall, 1),
        "num_timesteps": int(model.num_timesteps),
        "finished": True,
        "steps_per_second": round(max(remaining, 0) / wall, 1) if wall > 0 else None,
    }
    with folder.target(CONFIG_FILE) as tmp:
        save_config(cfg, tmp)
    try:
        with folder.target(CURVE_FILE) as tmp:
            plot_training_curve(out, tmp)
    except Exception as exc:  # a plot must not lose a trained model
        print(f"training curve not plotted: {exc}")
    return cfg


def read_monitor(out: Path) -> tuple[np.ndarray, np.ndarray]:
    """(timesteps at each episode end, episode reward) from the run's monitor files (the units of
    their lengths and file names: team-steps for IPPO/MAPPO). A session's episodes past the step
    the next session resumed from (its checkpoint) are left out: that stretch was trained again."""
    import csv

    def offset(p: Path) -> int:
        m = re.fullmatch(r"resumed_(\d+)\.monitor\.csv", p.name)
        return int(m.group(1)) if m else 0

    xs, ys = [], []
    files = sorted([p for p in out.glob("*monitor.csv")], key=offset)
    for i, f in enumerate(files):
        start = offset(f)
        end = offset(files[i + 1]) if i + 1 < len(files) else None
        with f.open() as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
        if not rows:
            continue
        header = rows[0]
        ir, il = header.index("r"), header.index("l")
        steps = start
        for r in rows[1:]:
            steps += int(float(r[il]))
            if end is not None and steps > end:
                break
            xs.append(steps)
            ys.append(float(r[ir]))
    return np.array(xs), np.array(ys)


def plot_training_curve(out: str | Path, path: str | Path | None = None) -> Path:
    """Episode reward against (approximate) timesteps: the sum of the episode lengths so far, from
    the run in ``out``, saved to ``path`` (default ``out/training_curve.png``)."""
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
    path = Path(path) if path is not None else out / CURVE_FILE
    with atomic_target(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return path


def field_names(names: list[str]) -> list[str]:
    """``--fields``: observation field names, or one named set (``full``, ``tracking``, ``error``)."""
    if len(names) == 1 and names[0] in NAMED_FIELDS:
        return list(NAMED_FIELDS[names[0]])
    return list(names)
