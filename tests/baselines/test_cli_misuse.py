"""Every misuse of ``coopmanip`` ends with one usage line and exit status 2, no traceback, and
impossible sizes are refused before any work (nothing written to --out)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from baselines.cli import main
from baselines.rl import train as training
from baselines.study import reproduce as reproducing
from coopmanip_env.scenario import PRESETS, make_scenario

#: a run length of a few control steps, to keep the valid runs here fast
SHORT = "0.2"


def _misuse(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``coopmanip ARGV``; asserts exit status 2 with one usage line and no traceback; returns stderr."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert sum(line.startswith("usage:") for line in err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("sub", ["evaluate", "compare"])
@pytest.mark.parametrize("episodes", ["0", "-1", "x"])
def test_episodes_must_be_positive(sub: str, episodes: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pol = ["--policy", "indirect"] if sub == "evaluate" else ["--policies", "indirect"]
    out = tmp_path / "out"
    err = _misuse([sub, *pol, "--episodes", episodes, "--out", str(out)], capsys)
    assert "--episodes" in err
    assert not out.exists()


@pytest.mark.parametrize("sub", ["evaluate", "compare", "train"])
def test_seed_must_be_non_negative(sub: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    extra = ["--policy", "indirect"] if sub == "evaluate" else []
    err = _misuse([sub, *extra, "--seed", "-1", "--out", str(tmp_path / "o")], capsys)
    assert "--seed" in err


@pytest.mark.parametrize("bad", [["--set", "bogus_key=1"], ["--fields", "bogus"], ["--env-set", "bogus=1"],
                                 ["--timesteps", "0"], ["--substeps", "0"], ["--dt", "-1"]])
def test_train_bad_settings_refused_before_training(bad: list[str], tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "o"
    err = _misuse(["train", "--timesteps", "64", "--duration", "2", "--n-envs", "1", "--no-progress", "--out", str(out),
                   *bad], capsys)
    named = bad[1].split("=")[0] if bad[0] in ("--set", "--env-set", "--fields") else bad[0]
    assert named in err
    assert not (out / training.MODEL_FILE).exists()


def test_compare_unknown_policy(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _misuse(["compare", "--policies", "foo", "--out", str(tmp_path / "o")], capsys)
    assert "--policies" in err and "foo" in err


@pytest.mark.parametrize("sub", ["reproduce", "evaluate", "compare", "train"])
@pytest.mark.parametrize("duration", ["0", "-5", "nan", "inf", "abc"])
def test_duration_must_be_positive_and_finite(sub: str, duration: str, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    extra = {"evaluate": ["--policy", "indirect"], "reproduce": [], "compare": [], "train": []}[sub]
    err = _misuse([sub, *extra, "--duration", duration, "--out", str(tmp_path / "o")], capsys)
    assert "--duration" in err


def test_duration_shorter_than_a_control_period(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dt = make_scenario("paper-1").dt
    err = _misuse(["evaluate", "--policy", "indirect", "--duration", repr(dt / 10), "--out", str(tmp_path / "o")], capsys)
    assert "duration" in err
    assert not (tmp_path / "o").exists()


def test_impossible_duration_refused_before_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    err = _misuse(["reproduce", "--duration", "1e7", "--no-progress", "--out", str(out)], capsys)
    assert "MAX_TRACE_BYTES" in err and "--duration" in err
    assert not out.exists()
    _misuse(["compare", "--duration", "1e7", "--out", str(out)], capsys)
    _misuse(["evaluate", "--policy", "zero", "--duration", "1e8", "--out", str(out)], capsys)
    assert not out.exists()


def test_trace_estimate_covers_a_run() -> None:
    """The estimate is an upper bound of what the largest recorder (the indirect controller) keeps."""
    from controllers.runner import simulate

    res = simulate("paper-3", "indirect", seed=0, duration=float(SHORT))
    kept = sum(v.nbytes for v in res.traces.values())
    assert kept <= reproducing.trace_bytes("paper-3", duration=float(SHORT))
    with pytest.raises(reproducing.StudySizeError, match="MAX_TRACE_BYTES"):
        reproducing.check_trace_memory(["paper-1"], 1, duration=1e7)


@pytest.mark.parametrize("sub", ["reproduce", "evaluate", "compare", "train"])
def test_out_must_be_a_writable_directory(sub: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    extra = ["--policy", "indirect"] if sub == "evaluate" else []
    afile = tmp_path / "afile"
    afile.write_text("keep me\n")
    for out in (afile, afile / "x", Path("/etc/hostname/x")):
        err = _misuse([sub, *extra, "--out", str(out)], capsys)
        assert "--out" in err
    assert afile.read_text() == "keep me\n"


def test_train_unknown_scenario_lists_presets(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _misuse(["train", "--scenario", "paper-4", "--out", str(tmp_path / "o")], capsys)
    assert "paper-4" in err and all(name in err for name in PRESETS)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv", [["evaluate", "--policy", "indirect", "--scenario", "paper-4"],
                                  ["compare", "--scenarios", "paper-4"]])
def test_unknown_scenario_lists_presets(argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _misuse([*argv, "--out", str(tmp_path / "o")], capsys)
    assert all(name in err for name in PRESETS)


@pytest.mark.parametrize("command", ["evaluate", "compare"])
@pytest.mark.parametrize("corrupt", [training.VECNORM_FILE, training.CONFIG_FILE, training.MODEL_FILE])
def test_corrupt_model_directory_names_the_file(command: str, corrupt: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("stable_baselines3")
    from baselines.study.policies import SHIPPED_POLICY

    model = tmp_path / "model"
    model.mkdir()
    for name in (training.MODEL_FILE, training.CONFIG_FILE, training.VECNORM_FILE):
        (model / name).write_bytes((SHIPPED_POLICY / name).read_bytes())
    (model / corrupt).write_bytes(b"0 garbage\n")
    pol = ["--policy", str(model)] if command == "evaluate" else ["--policies", str(model), "--scenarios", "paper-1"]
    err = _misuse([command, *pol, "--duration", SHORT, "--out", str(tmp_path / "o")], capsys)
    assert str(model / corrupt) in err
    assert not (tmp_path / "o").exists()


def test_reproduce_nominal_on_paper3_completes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A controller without an adaptive estimate: no Fig. 2 (said so), every other output written."""
    out = tmp_path / "o"
    assert main(["reproduce", "--controller", "nominal", "--scenario", "paper-3", "--duration", SHORT,
                 "--no-progress", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "no Fig. 2" in printed
    records = json.loads((out / "results.json").read_text())
    assert [r["controller"] for r in records] == ["nominal"]
    for name in ("results.csv", "table.txt", "tracking_errors.png", "wrenches_paper-3_nominal.png"):
        assert (out / name).stat().st_size > 0, name
    assert not list(out.glob("fig2_*"))
