"""The ``coopmanip`` parser: every README invocation parses, help states the configured defaults, light imports."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from baselines import cli, hyperparams
from baselines.rl import train as training
from baselines.study import compare, reproduce
from baselines.study.policies import controller_names
from coopmanip_env.scenario import make_scenario

README = Path(__file__).resolve().parents[2] / "README.md"
#: an importable ScriptedPolicy subclass, for the ``package.module:ClassName`` form
USER_CLASS = "controllers.nominal:NominalController"


def _help(*argv: str) -> str:
    parser = cli.build_parser()
    sub = parser.parse_args(list(argv)).parser  # the subcommand's parser
    return " ".join(sub.format_help().split())  # one line: argparse wraps at the terminal width


def test_every_invocation_in_the_readme_parses():
    text = re.sub(r"\\\n\s*", " ", README.read_text())  # shell line continuations: one command per line
    lines = [ln.split("#")[0].strip() for ln in text.splitlines()]
    commands = []
    for ln in lines:
        for m in re.finditer(r"(?:^|`|&& )(coopmanip (?:reproduce|train|evaluate|compare)[^`&]*)", ln):
            commands.append(m.group(1).strip())
    assert len(commands) >= 8, commands
    parser = cli.build_parser()
    for cmd in commands:
        argv = shlex.split(cmd)[1:]
        argv = [a.replace("|", " ").split()[0] if "|" in a else a for a in argv]  # "ppo|sac|td3": the first choice
        argv = ["paper-1" if a == "PATH" else ("1" if a in ("N", "K", "S") else ("/tmp/out" if a == "DIR" else a)) for a in argv]
        # the README's import paths name a user's module: a real ScriptedPolicy subclass stands for it
        argv = [USER_CLASS if re.fullmatch(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*", a) else a for a in argv]
        if argv[0] == "train" and "--out" not in argv:
            argv += ["--out", "/tmp/out"]
        if argv[0] in ("evaluate", "compare") and "--out" not in argv:
            argv += ["--out", "/tmp/out"]
        a = parser.parse_args(argv)
        assert a.command == argv[0], cmd


def test_reproduce_help_states_the_presets_run_length(monkeypatch):
    text = _help("reproduce")
    durations = {make_scenario(s).duration for s in reproduce.SCENARIOS}
    assert len(durations) == 1 and f"the preset's, {durations.pop():g} s" in text
    assert f"default: {reproduce.OUT}" in text and "default: " + " ".join(reproduce.CONTROLLERS) in text

    class Preset:
        duration = 123.0

    monkeypatch.setattr(cli, "make_scenario", lambda name: Preset())
    assert "the preset's, 123 s" in _help("reproduce")  # read from the configuration, not written in the help


def test_train_help_states_the_hyperparameters(monkeypatch):
    over = hyperparams.ENV["default"]["overrides"]
    text = _help("train", "--out", "x")
    assert f"default from baselines.hyperparams: {over['dt']:g} s" in text
    assert f"default from baselines.hyperparams: {over['duration']:g} s" in text
    assert f"default: {hyperparams.DEFAULT_TIMESTEPS}" in text and f"{training.PHYSICS_DT:g} s" in text
    monkeypatch.setitem(over, "dt", 0.37)
    monkeypatch.setitem(over, "duration", 77.0)
    monkeypatch.setattr(hyperparams, "DEFAULT_TIMESTEPS", 4321)
    text = _help("train", "--out", "x")
    assert "baselines.hyperparams: 0.37 s" in text and "baselines.hyperparams: 77 s" in text and "default: 4321" in text


def test_compare_and_evaluate_help_state_their_defaults():
    text = _help("compare", "--out", "x")
    assert "default: " + " ".join(compare.POLICIES) in text and "default: " + " ".join(compare.SCENARIOS) in text
    assert f"the scenario's, {make_scenario('paper-1').duration:g} s" in text
    text = _help("evaluate", "--policy", "zero", "--out", "x")
    for name in ("indirect", "direct-noproj", "nominal", "zero", "rl"):
        assert name in text


def test_study_help_lists_the_registered_names_and_the_import_path_form():
    for argv, option in ((("reproduce",), "--controller"), (("evaluate", "--policy", "zero", "--out", "x"), "--policy"),
                         (("compare", "--out", "x"), "--policies")):
        text = _help(*argv)
        assert all(name in text for name in controller_names()), (argv, text)
        assert "package.module:ClassName" in text, argv
        action = next(a for a in cli.build_parser().parse_args(list(argv)).parser._actions if option in a.option_strings)
        assert action.choices is None, option  # no choices: an import path must get through


def test_study_options_take_an_import_path_and_refuse_a_bad_one_while_parsing(capsys):
    parser = cli.build_parser()
    assert parser.parse_args(["reproduce", "--controller", "indirect", USER_CLASS]).controller == ["indirect", USER_CLASS]
    assert parser.parse_args(["evaluate", "--policy", USER_CLASS, "--out", "x"]).policy == USER_CLASS
    assert parser.parse_args(["compare", "--policies", "zero", USER_CLASS, "--out", "x"]).policies == ["zero", USER_CLASS]
    for argv, why in ((["reproduce", "--controller", "controllers.nominal:Nope"], "has no 'Nope'"),
                      (["reproduce", "--controller", "zero"], "unknown controller 'zero'"),
                      (["evaluate", "--policy", "no_such_module_xyz:C", "--out", "x"], "cannot import module"),
                      (["compare", "--policies", "numpy:ndarray", "--out", "x"], "not a ScriptedPolicy subclass")):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(argv)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.startswith("usage: coopmanip " + argv[0]) and why in err, (argv, err)


def test_bad_arguments_exit_with_usage(capsys):
    with pytest.raises(SystemExit):
        cli.main(["reproduce", "--seeds", "0"])
    assert "--seeds" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["nonsense"])


def test_building_the_parser_imports_neither_torch_nor_sb3():
    code = ("import sys; from baselines import cli; cli.build_parser().parse_args(['reproduce']); "
            "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.split() == ["False", "False"]
