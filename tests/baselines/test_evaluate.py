"""Evaluation harness: record keys, determinism, the shipped policy, compare, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import cli
from baselines.rl.policy import RLPolicy
from baselines.study.compare import compare
from baselines.study.evaluate import RECORD_KEYS, evaluate, summarize
from baselines.study.policies import SHIPPED_POLICY, ZeroPolicy, controller_names, load_policy, policy_names
from controllers.runner import CONTROLLERS, RunResult, simulate

_METRICS = ("position_error_mm", "orientation_error", "orientation_error_1e3", "fuel_force", "fuel_torque",
            "max_position_error_mm", "duration")
RUNRESULT_KEYS = set(RunResult("s", "c", 0, dict.fromkeys(_METRICS, 0.0), False, None, 0).record())


def test_zero_policy_record_has_the_documented_keys(tmp_path):
    records, _ = evaluate("zero", "paper-1", episodes=2, duration=2.0)
    assert len(records) == 2 and [r["seed"] for r in records] == [0, 1]
    for r in records:
        assert set(RECORD_KEYS) <= set(r) and RUNRESULT_KEYS <= set(r)
        assert r["policy"] == "zero" and r["controller"] == "zero" and r["period"] == 0.01
        assert r["success"] is True and r["diverged"] is False and r["steps"] == 200
        assert r["fuel_force"] == 0.0 and r["fuel_torque"] == 0.0
    json.dumps(records)  # JSON-friendly
    (s,) = summarize(records)
    assert s["n"] == 2 and s["success_rate"] == 1.0
    vals = np.array([r["position_error_mm"] for r in records])
    assert s["position_error_mm_mean"] == vals.mean() and s["position_error_mm_std"] == vals.std(ddof=1)
    assert s["position_error_mm_ci_low"] <= s["position_error_mm_mean"] <= s["position_error_mm_ci_high"]


def test_scripted_evaluation_is_deterministic():
    a, _ = evaluate("indirect", "paper-1", episodes=1, seed0=4, duration=2.0)
    b, _ = evaluate("indirect", "paper-1", episodes=1, seed0=4, duration=2.0)
    assert a == b


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_registered_controller_evaluates_in_the_compiled_loop(name):
    (r,), (res,) = evaluate(name, "paper-1", episodes=1, duration=2.0, keep_traces=True)
    assert r["controller"] == r["policy"] == name and r["success"]
    ref = simulate("paper-1", name, seed=0, duration=2.0)
    assert {k: r[k] for k in ref.record()} == ref.record()
    assert np.array_equal(res.traces["position_error"], ref.traces["position_error"])


def test_the_policy_registry_is_the_controllers_plus_zero_and_rl(tmp_path):
    assert controller_names() == tuple(CONTROLLERS)
    assert policy_names() == tuple(CONTROLLERS) + ("zero", "rl")
    assert load_policy("zero") is ZeroPolicy and load_policy("direct-noproj") == "direct-noproj"
    with pytest.raises(FileNotFoundError, match=r"unknown policy 'indirekt'.*indirect"):
        load_policy("indirekt")
    with pytest.raises(FileNotFoundError, match="model directory"):
        load_policy(str(tmp_path))  # a directory, but no model in it


shipped = pytest.mark.skipif(not (SHIPPED_POLICY / "model.zip").exists(), reason="no shipped policy")


@shipped
def test_shipped_policy_is_small_and_documented():
    files = list(SHIPPED_POLICY.iterdir())
    assert sum(f.stat().st_size for f in files) < 5e6
    cfg = json.loads((SHIPPED_POLICY / "config.json").read_text())
    assert cfg["period"] == cfg["env"]["overrides"]["dt"] and cfg["command"].startswith("coopmanip train")
    assert (SHIPPED_POLICY / "training_curve.png").exists()


@shipped
def test_shipped_policy_beats_zero_on_a_short_paper_1_run_deterministically():
    rl = load_policy("rl")
    assert isinstance(rl, RLPolicy)
    (a,), _ = evaluate(rl, "paper-1", episodes=1, seed0=0, duration=40.0)
    (b,), _ = evaluate(rl, "paper-1", episodes=1, seed0=0, duration=40.0)
    (z,), _ = evaluate("zero", "paper-1", episodes=1, seed0=0, duration=40.0)
    assert a == b  # deterministic for a fixed seed
    assert a["success"]
    assert a["position_error_mm"] < 0.05 * z["position_error_mm"]  # zero: the object stays put, ~1 m off
    assert a["position_error_mm"] < 50.0  # tracks the reference (cm level)
    assert a["period"] == rl.period and a["steps"] == round(40.0 / rl.period)


@shipped
def test_compare_writes_table_and_plots(tmp_path):
    records, summary, table = compare(("zero", "rl"), ("paper-1", "paper-2"), episodes=1, out=tmp_path, duration=3.0)
    assert len(records) == 4 and len(summary) == 4
    assert "| zero | 0.01 | paper-1 |" in table and "| rl |" in table
    for f in ("table.md", "records.json", "summary.json", "tracking_paper-1.png", "tracking_paper-2.png"):
        assert (tmp_path / f).exists()


def test_cli_evaluate_zero(tmp_path, capsys):
    rc = cli.main(["evaluate", "--policy", "zero", "--scenario", "paper-3", "--episodes", "1", "--duration", "1",
                   "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "| zero | 0.01 | paper-3 |" in out
    records = json.loads((tmp_path / "records.json").read_text())
    assert records[0]["scenario"] == "paper-3" and records[0]["period"] == 0.01


def test_cli_lists_the_commands(capsys):
    assert cli.main([]) == 0
    out = capsys.readouterr().out
    for cmd in ("reproduce", "train", "evaluate", "compare"):
        assert cmd in out


def test_cli_refuses_an_unknown_policy(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["evaluate", "--policy", "indirekt", "--out", str(tmp_path)])
    assert "unknown policy" in capsys.readouterr().err
