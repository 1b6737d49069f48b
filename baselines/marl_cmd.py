"""The multi-agent branches of ``coopmanip train``: ``--algo ippo|mappo`` (:mod:`baselines.rl.marl`)
and ``--engine rllib`` (:mod:`baselines.rl.rllib_train`).

``--timesteps`` counts team-steps in both (one control step of the whole team; the learner sees
N agent-steps per team-step); ``config.json`` records both counts."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_engine_arguments", "run_marl_train", "run_rllib_train"]

#: team-steps when ``--timesteps`` is not given
DEFAULT_TEAM_STEPS = 100_000


def add_engine_arguments(p: argparse.ArgumentParser, positive_int: Any, kv: Any) -> None:
    """``--engine``, ``--address``, ``--env-runners`` and ``--rl-mode`` of the train subcommand
    (``positive_int`` and ``kv`` are :mod:`baselines.cli`'s argument checkers)."""
    p.add_argument("--engine", choices=("sb3", "rllib"), default="sb3",
                   help="sb3: stable-baselines3 in this process; rllib: RLlib PPO, one policy shared by the agents, "
                        "--timesteps in team-steps (extra rllib; default: %(default)s)")
    p.add_argument("--address", default=None,
                   help="--engine rllib: a running Ray cluster's address (default: start a local one)")
    p.add_argument("--env-runners", type=positive_int, default=None,
                   help="--engine rllib: RLlib env runners (default: sampling in the driver)")
    p.add_argument("--rl-mode", nargs="*", default=[], type=kv, metavar="KEY=VALUE",
                   help="--algo ippo|mappo: an RLMode field (coopmanip_env.rl_mode), e.g. reward_scale=0.3 "
                        "(default from baselines.hyperparams.MARL_DEFAULTS)")
    p.add_argument("--init-from", default=None, metavar="DIR",
                   help="--algo ippo|mappo: start from the weights of a finished run in DIR (same algorithm, team view "
                        "and network; --set log_std_init=X restarts the action noise)")


def _scenario_overrides(a: argparse.Namespace) -> dict:
    """The scenario fields the train subcommand's --dt, --substeps, --duration and --env-set give."""
    from baselines.rl import train as training

    over: dict = dict(a.env_set)
    if a.dt is not None:
        over["dt"] = a.dt
        over.setdefault("physics_substeps", max(1, round(a.dt / training.PHYSICS_DT)))
    if a.substeps is not None:
        over["physics_substeps"] = a.substeps
    if a.duration is not None:
        over["duration"] = a.duration
    return over


def run_rllib_train(a: argparse.Namespace) -> int:
    """Train RLlib PPO with the train subcommand's arguments; usage errors exit 2."""
    from baselines.rl.rllib_train import rllib_available, train_rllib

    p: argparse.ArgumentParser = a.parser
    if a.algo != "ppo":
        p.error(f"--engine rllib trains ppo (one shared policy), not {a.algo}")
    missing = rllib_available()
    if missing is not None:
        p.error(missing)
    cfg = train_rllib(a.scenario, a.timesteps or DEFAULT_TEAM_STEPS, a.out, seed=a.seed, env_runners=a.env_runners or 0,
                      address=a.address, overrides=_scenario_overrides(a))
    t = cfg["training"]
    print(f"trained rllib ppo for {t['team_steps']} team-steps ({t['agent_steps']} agent-steps) in {t['wall_time_s']:.0f} s, "
          f"team return {t['team_return_mean']} (RLlib's all-agent sum {t['episode_return_mean_all_agents']}), "
          f"load {t['load_average'][0]:.1f} -> {a.out}")
    return 0


def run_marl_train(a: argparse.Namespace) -> int:
    """Train IPPO or MAPPO with the train subcommand's arguments (``--resume``: continue from the
    newest checkpoint with the saved config, ``--timesteps`` raising the total); usage errors exit 2."""
    from baselines.rl import train as training
    from baselines.rl.marl import marl_config, train_marl
    from coopmanip_env.scenario import ConfigError

    p: argparse.ArgumentParser = a.parser
    out = Path(a.out)
    if (out / training.MODEL_FILE).exists() and not a.resume:
        p.error(f"{out / training.MODEL_FILE} exists: choose another --out or pass --resume")
    unsupported = [flag for flag, given in (("--adapter", a.adapter is not None), ("--fields", a.fields is not None)) if given]
    if unsupported:
        p.error(f"{', '.join(unsupported)}: not available with --algo {a.algo} (RL-ready observation)")
    ckpt = training.latest_checkpoint(out)
    if ckpt is not None and not a.resume:
        p.error(f"{out / training.CKPT_DIR} holds checkpoints of an earlier run: pass --resume or choose another --out")
    if a.resume and ckpt is not None:
        cfg: dict = {"team_steps": a.timesteps} if a.timesteps is not None else {}
        print(f"resuming {out} from its checkpoint at team-step {ckpt[1]} (its config.json)")
    else:
        over = _scenario_overrides(a)
        try:
            randomize = training.parse_randomize(a.randomize) if a.randomize is not None else "default"
            cfg = marl_config(a.algo, a.scenario, a.timesteps or DEFAULT_TEAM_STEPS, a.seed, overrides=over,
                              randomization=randomize, n_envs=a.n_envs, ppo=dict(a.set), mode=dict(a.rl_mode),
                              init_from=a.init_from, checkpoint_freq=a.checkpoint_freq)
        except (ValueError, ConfigError) as exc:
            p.error(str(exc))
        cfg["command"] = "coopmanip train " + " ".join(a.argv)
    _, saved = train_marl(cfg, out, progress_bar=not a.no_progress, threads=a.threads, resume=a.resume)
    t = saved["training"]
    total = (f" (with the runs it started from: {t['total_team_steps']} team-steps, {t['total_wall_time_s']:.0f} s)"
             if "total_team_steps" in t else "")
    print(f"trained {saved['algo']} for {t['team_steps']} team-steps ({t['agent_steps']} agent-steps, {t['team_episodes']} team "
          f"episodes) in {t['wall_time_s']:.0f} s{total}, load {t['load_average'][0]:.1f} -> {out}")
    return 0
