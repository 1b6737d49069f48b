"""The ``coopmanip`` command: one parser, seven subcommands.

::

    coopmanip reproduce [--scenario S ...] [--controller C ...] [--seeds K] [--duration T] [--sweep] [--out DIR]
    coopmanip train     --out DIR [--algo A] [--scenario S] [--timesteps N] [--seed S] [--resume] [--dt DT] ...
    coopmanip evaluate  --policy P --out DIR [--scenario S ...] [--episodes K] [--seed S] [--duration T]
    coopmanip compare   --out DIR [--policies P ...] [--scenarios S ...] [--episodes K] [--seed S] [--duration T]
    coopmanip diagnose  --scenario S --controller C --out DIR [--seed K] [--duration T]
    coopmanip noise-map --out DIR [--scenario S ...] [--noise F ...] [--seeds K] [--duration T] [--agents N]
    coopmanip campaign  CONFIG --out DIR [--runs N] [--backend serial|process|ray] [--workers K] [--address ADDR]
    coopmanip render    --policy P --out FILE.gif|.mp4 [--scenario S] [--seed S] [--duration T] [--fps F] [--speed X]

It sits in ``baselines`` because that package is the top of the dependency chain
(baselines -> controllers -> coopmanip_env). Every default, and the help text that states it,
is read from where it is configured: the presets (:func:`coopmanip_env.scenario.make_scenario`)
for run lengths, :mod:`baselines.hyperparams` for training, the study modules' constants
(:mod:`baselines.study.reproduce`, :mod:`baselines.study.compare`) and the policy registry
(:mod:`baselines.study.policies`) for the rest. PyTorch and stable-baselines3 are imported only
by a subcommand that trains or runs an RL policy, never to build the parser.

A controller (``reproduce --controller``) or policy (``evaluate --policy``, ``compare
--policies``) may also be a user's ScriptedPolicy subclass, ``package.module:ClassName``: it is
imported while the arguments are parsed, so a bad one is a usage error (exit status 2).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from baselines import hyperparams
from baselines.rl import train as training
from baselines.rl.features import MODES, NAMED_FIELDS, ObservationFeatures
from baselines.study import campaign as campaigning
from baselines.study import compare as comparing
from baselines.study import diagnose as diagnosing
from baselines.study import noise_map
from baselines.study import reproduce as reproducing
from baselines.study.evaluate import FAULT_SOURCES
from baselines.study.policies import check_policy, controller_names, load_controller, policy_names
from controllers.registry import ControllerSpecError
from coopmanip_env.scenario import PRESETS, ConfigError, make_scenario

__all__ = ["build_parser", "main"]


# -----------------------------------------------------------------------------------------
# Defaults as configured, stated in the help
# -----------------------------------------------------------------------------------------
def _durations(scenarios: Sequence[str]) -> str:
    """The presets' run lengths, e.g. ``"260 s"`` (or ``"paper-1 260 s, paper-2 200 s"`` when they differ)."""
    d = {s: make_scenario(s).duration for s in scenarios}
    if len(set(d.values())) == 1:
        return f"{next(iter(d.values())):g} s"
    return ", ".join(f"{s} {v:g} s" for s, v in d.items())


def _training_defaults() -> dict:
    """What :mod:`baselines.hyperparams` gives a run unless the command line says otherwise
    (the ``default`` entries: a scenario's own entry may override them)."""
    env = hyperparams.ENV["default"]
    over = env["overrides"]
    return {"dt": over["dt"], "substeps": over.get("physics_substeps", 1), "duration": over["duration"],
            "adapter": env["adapter"], "n_envs": env["n_envs"], "fields": env["fields"]}


def _int_at_least(text: str, low: int, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if v < low:
        raise argparse.ArgumentTypeError(f"must be >= {low}, got {v}")
    return v


def _positive_int(text: str) -> int:
    """An integer >= 1 (a count)."""
    return _int_at_least(text, 1, "a positive integer")


def _seed(text: str) -> int:
    """A seed: an integer >= 0 (what the environments' random generators accept)."""
    return _int_at_least(text, 0, "an integer >= 0")


def _positive_float(text: str) -> float:
    """A finite number > 0 (a duration or period [s]): ``0``, ``-5``, ``nan`` and ``inf`` are usage errors."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _out_dir(text: str) -> str:
    """An output folder that is, or can be made, a writable directory (checked before any work):
    not an existing file, not under one, not in a read-only place."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not a directory")
    parent = path
    while not parent.exists():  # the nearest existing ancestor is where the folder would be made
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"cannot make the directory {text!r}: {str(parent)!r} is a file")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write to {text!r}: {str(parent)!r} is not writable")
    return text


#: the preset names, the scenarios the command line accepts
_PRESETS = sorted(PRESETS)


def _check_sizes(p: argparse.ArgumentParser, scenarios: Sequence[str], runs_held: int, overrides: dict) -> None:
    """A usage error, before any run, for overrides a scenario refuses (e.g. a duration shorter than
    its control period) or traces that would not fit (:func:`baselines.study.reproduce.check_trace_memory`)."""
    try:
        reproducing.check_trace_memory(scenarios, runs_held, **overrides)
    except (ConfigError, reproducing.StudySizeError) as exc:
        p.error(str(exc))


def _controller_spec(text: str) -> str:
    """A registered controller name or an importable ``package.module:ClassName`` of a
    ScriptedPolicy subclass, checked here so that a bad one is a usage error (exit status 2)."""
    try:
        load_controller(text)
    except ControllerSpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _policy_spec(text: str) -> str:
    """A policy :func:`baselines.study.policies.load_policy` can load (checked without loading an
    RL policy, :func:`baselines.study.policies.check_policy`); a bad one is a usage error."""
    try:
        return check_policy(text)
    except (ControllerSpecError, FileNotFoundError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


#: how the help names a user's controller class
_CLASS_SPEC = "package.module:ClassName (a ScriptedPolicy subclass)"


def _kv(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with a JSON value (a bare word stays a string)."""
    k, eq, v = item.partition("=")
    if not eq or not k:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {item!r}")
    try:
        return k, json.loads(v)
    except json.JSONDecodeError:
        return k, v


def _duration_overrides(duration: float | None) -> dict:
    return {} if duration is None else {"duration": duration}


# -----------------------------------------------------------------------------------------
# Subcommands
# -----------------------------------------------------------------------------------------
def _add_reproduce(sub: Any) -> None:
    p = sub.add_parser(
        "reproduce", help="run the paper's study: Tables I-II, Fig. 2, sensitivity sweep (--sweep)",
        description="Reproduce the paper's comparison (Tables I-II, Fig. 2) of the indirect and direct adaptive controllers.")
    scen = list(reproducing.SCENARIOS)
    p.add_argument("--scenario", nargs="+", default=scen, choices=scen, help=f"scenarios to run (default: {' '.join(scen)})")
    p.add_argument("--controller", nargs="+", default=list(reproducing.CONTROLLERS), type=_controller_spec,
                   help=f"controllers: any of {' '.join(controller_names())} or {_CLASS_SPEC} "
                        f"(default: {' '.join(reproducing.CONTROLLERS)})")
    p.add_argument("--seeds", type=_positive_int, default=1,
                   help="noise seeds per run (default: %(default)s); tables show mean and spread")
    p.add_argument("--out", default=reproducing.OUT, type=_out_dir,
                   help="output folder for JSON, CSV and PNG (default: %(default)s)")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help=f"override the run length [s] (default: the preset's, {_durations(scen)}; refused if the "
                        f"traces would need more than {reproducing.MAX_TRACE_BYTES / 2**30:g} GiB)")
    p.add_argument("--sweep", action="store_true", help="also run the scenario-3 sensitivity sweep over trajectory demand")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=_run_reproduce, parser=p)


def _run_reproduce(a: argparse.Namespace) -> int:
    _check_sizes(a.parser, a.scenario, reproducing.study_runs_held(a.scenario, a.controller, a.seeds),
                 _duration_overrides(a.duration))
    reproducing.reproduce(a.scenario, a.controller, a.seeds, a.out, sweep=a.sweep, progress=not a.no_progress,
                          command=a.command_line, **_duration_overrides(a.duration))
    return 0


def _add_train(sub: Any) -> None:
    d = _training_defaults()
    p = sub.add_parser(
        "train", help="train an RL policy (PPO, SAC, TD3) with stable-baselines3",
        description="Train an SB3 policy on a coopmanip scenario. Defaults not shown here come from baselines.hyperparams.")
    p.add_argument("--algo", choices=hyperparams.ALGOS + hyperparams.MARL_ALGOS, default=hyperparams.ALGOS[0],
                   help="algorithm (default: %(default)s); ippo, mappo: multi-agent, RL-ready mode, --timesteps in team-steps")
    p.add_argument("--scenario", default="paper-1", choices=_PRESETS, help="preset to train on (default: %(default)s)")
    p.add_argument("--timesteps", type=_positive_int, default=None,
                   help=f"total environment steps (default: {hyperparams.DEFAULT_TIMESTEPS}; on --resume: the saved run's)")
    p.add_argument("--seed", type=_seed, default=0,
                   help="seed of the learner and of the copies (copy b: seed + b; default: %(default)s)")
    p.add_argument("--out", required=True, type=_out_dir, help="output directory")
    p.add_argument("--resume", action="store_true",
                   help="continue from the newest checkpoint in OUT/checkpoints, with the run's saved config "
                        "(--timesteps may raise the total; none there: start from scratch)")
    p.add_argument("--dt", type=_positive_float, default=None,
                   help=f"control period [s] (default from baselines.hyperparams: {d['dt']:g} s); the sub-steps then keep the "
                        f"physics step at {training.PHYSICS_DT:g} s")
    p.add_argument("--substeps", type=_positive_int, default=None,
                   help=f"RK4 sub-steps per control period (default from baselines.hyperparams: {d['substeps']})")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help=f"training episode length [s] (default from baselines.hyperparams: {d['duration']:g} s)")
    p.add_argument("--adapter", choices=MODES, default=None,
                   help="centralized: one learner for the team; shared: one slot per agent "
                        f"(default from baselines.hyperparams: {d['adapter']})")
    p.add_argument("--n-envs", type=_positive_int, default=None,
                   help=f"environment copies (default from baselines.hyperparams: {d['n_envs']})")
    p.add_argument("--fields", nargs="+", default=None,
                   help=f"observation fields (baselines.rl.features), or one of: {', '.join(NAMED_FIELDS)} "
                        f"(default from baselines.hyperparams: {' '.join(d['fields'])})")
    p.add_argument("--randomize", nargs="*", default=None, metavar="NAME[=LO:HI]",
                   help=f"domain randomization, any of {sorted(training.RANDOMIZE_DEFAULTS)} "
                        f"(ranges: {training.RANDOMIZE_DEFAULTS})")
    p.add_argument("--set", nargs="*", default=[], type=_kv, metavar="KEY=VALUE",
                   help="override an algorithm argument (JSON value), e.g. learning_rate=1e-3")
    p.add_argument("--env-set", nargs="*", default=[], type=_kv, metavar="KEY=VALUE",
                   help="override a scenario field for training (JSON value), e.g. reward_weights=[1,1,0.1]")
    p.add_argument("--checkpoint-freq", type=_positive_int, default=training.CHECKPOINT_FREQ,
                   help="checkpoint every this many timesteps (--algo ippo|mappo: team-steps; default: %(default)s)")
    p.add_argument("--threads", type=_positive_int, default=1, help="torch threads (default: %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity (default: %(default)s)")
    from baselines.marl_cmd import add_engine_arguments

    add_engine_arguments(p, _positive_int, _kv)
    p.set_defaults(run=_run_train, parser=p)


def _run_train(a: argparse.Namespace) -> int:
    if a.engine == "rllib":
        from baselines.marl_cmd import run_rllib_train

        return run_rllib_train(a)
    if a.algo in hyperparams.MARL_ALGOS:
        from baselines.marl_cmd import run_marl_train

        return run_marl_train(a)
    p = a.parser
    marl_only = [flag for flag, given in (("--rl-mode", bool(a.rl_mode)), ("--init-from", a.init_from is not None)) if given]
    if marl_only:
        p.error(f"{', '.join(marl_only)}: only with --algo ippo|mappo (the RL-ready mode's learners), not --algo {a.algo}")
    out = Path(a.out)
    if a.resume and training.latest_checkpoint(out) is not None:
        cfg: dict = {"timesteps": a.timesteps} if a.timesteps is not None else {}
    else:
        if (out / training.MODEL_FILE).exists() and not a.resume:
            p.error(f"{out / training.MODEL_FILE} exists: choose another --out or pass --resume")
        try:
            randomize = training.parse_randomize(a.randomize)
            training.check_algo_overrides(a.algo, dict(a.set))
            if a.fields:
                ObservationFeatures(training.field_names(a.fields), 1)  # names checked where they are defined
        except ValueError as exc:
            p.error(str(exc))
        cfg = training.build_config(
            a.algo, a.scenario, a.timesteps if a.timesteps is not None else hyperparams.DEFAULT_TIMESTEPS, a.seed, dt=a.dt,
            substeps=a.substeps, duration=a.duration, adapter=a.adapter, n_envs=a.n_envs, randomize=randomize,
            algo_overrides=dict(a.set), checkpoint_freq=a.checkpoint_freq,
            env_overrides={"fields": training.field_names(a.fields)} if a.fields else None,
        )
        cfg["env"]["overrides"].update(dict(a.env_set))
        cfg["command"] = "coopmanip train " + " ".join(a.argv)
    cfg = training.train(cfg, out, resume=a.resume, progress_bar=not a.no_progress, verbose=a.verbose, threads=a.threads)
    t = cfg["training"]
    print(f"trained {cfg['algo']} for {t['num_timesteps']} steps in {t['wall_time_s']:.0f} s -> {out}")
    return 0


def _add_evaluate(sub: Any) -> None:
    p = sub.add_parser("evaluate", help="evaluate a policy (a controller, zero, rl or a model directory) on scenarios",
                       description="Evaluate a policy on scenarios over several seeds (docs/mathematics.md section 7.4 metrics).")
    p.add_argument("--policy", required=True, type=_policy_spec,
                   help=f"{' | '.join(policy_names())} | PATH (a `coopmanip train` output directory) | {_CLASS_SPEC}")
    p.add_argument("--scenario", nargs="+", default=["paper-1"], choices=_PRESETS,
                   help="one or more presets (default: %(default)s)")
    p.add_argument("--episodes", type=_positive_int, default=1, help="seeds per scenario (default: %(default)s)")
    p.add_argument("--seed", type=_seed, default=0, help="first seed (default: %(default)s)")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help=f"shorten the episode [s] (default: the scenario's, {_durations(reproducing.SCENARIOS)} for the presets)")
    p.add_argument("--out", required=True, type=_out_dir, help="output directory")
    _add_faults_argument(p)
    p.set_defaults(run=_run_evaluate, parser=p)


def _add_faults_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--faults", choices=FAULT_SOURCES, default=FAULT_SOURCES[0],
                   help="scenario: its own fault schedule; heldout: one draw per seed "
                        "(baselines.study.evaluate.heldout_faults; default: %(default)s)")


def _run_evaluate(a: argparse.Namespace) -> int:
    from baselines.study.evaluate import evaluate, load_policy, markdown_table, summarize, write_results
    from baselines.study.outputs import OutputFolder

    _check_sizes(a.parser, a.scenario, 1, _duration_overrides(a.duration))
    policy = _load_policy(a.parser, a.policy, load_policy)
    config = {"policy": a.policy, "scenarios": a.scenario, "episodes": a.episodes, "seed": a.seed, "duration": a.duration,
              "faults": a.faults}
    with OutputFolder(a.out, command=a.command_line, config=config) as folder:
        records = []
        for scen in a.scenario:
            recs, _ = evaluate(policy, scen, a.episodes, a.seed, faults=a.faults, **_duration_overrides(a.duration))
            records.extend(recs)
        summary = summarize(records)
        write_results(folder, records, summary)
    print(markdown_table(summary))
    print(f"\nrecords: {Path(a.out) / 'records.json'}")
    return 0


def _load_policy(p: argparse.ArgumentParser, spec: str, load: Callable[[str], Any]) -> Any:
    """``load(spec)``, or a usage error naming what could not be loaded: a directory without a
    model, a bad import path, or a model directory with a corrupt file (the one that fails to read)."""
    try:
        return load(spec)
    except (FileNotFoundError, ControllerSpecError) as exc:  # e.g. a directory without a model
        p.error(str(exc))
    except ImportError:  # stable-baselines3 missing: the caller says so (compare skips the policy)
        raise
    except Exception as exc:  # a file of a model directory that does not read back
        if not Path(spec).is_dir():
            raise
        p.error(f"cannot load the policy in {spec}: {_unreadable_file(Path(spec))} is unreadable "
                f"({type(exc).__name__}: {exc})")


def _unreadable_file(path: Path) -> Path:
    """Which file of a model directory (:mod:`baselines.rl.train`'s names) fails to read back: its
    config (JSON) or normalization statistics (pickle) if either does, else the model archive."""
    try:
        json.loads((path / training.CONFIG_FILE).read_text())
    except Exception:
        return path / training.CONFIG_FILE
    try:
        with open(path / training.VECNORM_FILE, "rb") as fh:
            pickle.load(fh)  # a file of the user's own training run, as RLPolicy itself reads it
    except Exception:
        return path / training.VECNORM_FILE
    return path / training.MODEL_FILE


def _add_compare(sub: Any) -> None:
    p = sub.add_parser("compare", help="table and plots of every policy against every paper scenario",
                       description="Every policy against every paper scenario: table and plots.")
    p.add_argument("--episodes", type=_positive_int, default=1, help="seeds per (policy, scenario) (default: %(default)s)")
    p.add_argument("--seed", type=_seed, default=0, help="first seed (default: %(default)s)")
    p.add_argument("--out", required=True, type=_out_dir, help="output directory")
    p.add_argument("--policies", nargs="+", default=list(comparing.POLICIES), type=_policy_spec,
                   help=f"any of {' '.join(policy_names())}, a model directory or {_CLASS_SPEC} "
                        f"(default: {' '.join(comparing.POLICIES)})")
    p.add_argument("--scenarios", nargs="+", default=list(comparing.SCENARIOS), choices=_PRESETS,
                   help=f"presets (default: {' '.join(comparing.SCENARIOS)})")
    p.add_argument("--duration", type=_positive_float, default=None,
                   help=f"shorten every episode [s] (default: the scenario's, {_durations(comparing.SCENARIOS)})")
    _add_faults_argument(p)
    p.set_defaults(run=_run_compare, parser=p)


def _run_compare(a: argparse.Namespace) -> int:
    # compare holds the traces of every episode of every policy of a scenario at once
    _check_sizes(a.parser, a.scenarios, a.episodes * len(a.policies), _duration_overrides(a.duration))
    from baselines.study.evaluate import load_policy

    for spec in a.policies:  # a model directory is read before any run, so that a corrupt file is a usage error
        if Path(spec).is_dir():
            try:
                _load_policy(a.parser, spec, load_policy)
            except ImportError:
                pass  # compare skips it with a message
    out = Path(a.out)
    _, _, table = comparing.compare(tuple(a.policies), tuple(a.scenarios), a.episodes, a.seed, out=out,
                                    command=a.command_line, faults=a.faults, **_duration_overrides(a.duration))
    print(table)
    print(f"\ntable, records and plots in {out}")
    return 0


def _add_diagnose(sub: Any) -> None:
    diagnosing.add_parser(sub, seed=_seed, duration=_positive_float, out_dir=_out_dir, controller=_controller_spec)


def _add_noise_map(sub: Any) -> None:
    noise_map.add_subcommand(sub, _out_dir, _positive_float, _positive_int)


def _add_campaign(sub: Any) -> None:
    campaigning.add_subcommand(sub, out_dir=_out_dir, count=_positive_int)


def _add_render(sub: Any) -> None:
    from baselines.render_cmd import add_render

    add_render(sub, _policy_spec, _seed, _positive_float, _PRESETS, _CLASS_SPEC, policy_names())


_SUBCOMMANDS: tuple[Callable[[Any], None], ...] = (_add_reproduce, _add_train, _add_evaluate, _add_compare, _add_diagnose,
                                                   _add_noise_map, _add_campaign, _add_render)


def build_parser() -> argparse.ArgumentParser:
    """The ``coopmanip`` parser with its subcommands (their defaults read from the configuration)."""
    parser = argparse.ArgumentParser(prog="coopmanip",
                                     description="Cooperative manipulation: the paper's study, RL training and evaluation.")
    sub = parser.add_subparsers(dest="command",
                                metavar="{reproduce,train,evaluate,compare,diagnose,noise-map,campaign,render}")
    for add in _SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``coopmanip ARGV`` (default: the process's arguments); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv:
        parser.print_help()
        return 0
    a = parser.parse_args(argv)
    a.argv = argv[1:]  # the subcommand's arguments as given (a training run records them)
    a.command_line = ["coopmanip", *argv]  # what an output folder's manifest records
    previous = signal.signal(signal.SIGTERM, _terminate) if threading.current_thread() is threading.main_thread() else None
    try:
        return int(a.run(a) or 0)
    except ConfigError as exc:  # a setting a scenario refuses (e.g. --env-set), found once the run is set up
        sub: argparse.ArgumentParser = a.parser
        sub.error(str(exc))
    except KeyboardInterrupt as exc:  # an output folder has said on stderr what it holds
        print(f"coopmanip {argv[0]}: {'terminated' if isinstance(exc, Terminated) else 'interrupted'}", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is so that output folders are marked partial as for Ctrl-C."""


def _terminate(signum: int, frame: Any) -> None:
    raise Terminated(f"signal {signum}")


if __name__ == "__main__":
    raise SystemExit(main())
