"""Evaluation harness: record keys, determinism, the shipped policy, compare, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import cli  # noqa: E402
from baselines.compare import compare  # noqa: E402
from baselines.evaluate import RECORD_KEYS, SHIPPED_POLICY, RLPolicy, evaluate, load_policy, summarize  # noqa: E402
from controllers.runner import RunResult

RUNRESULT_KEYS = set(RunResult("s", "c", 0, {k: 0.0 for k in ("position_error_mm", "orientation_error", "orientation_error_1e3", "fuel_force", "fuel_torque", "max_position_error_mm", "duration")}, False, None, 0).record())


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
    assert s["n"] == 2 and s["success_rate"] == 1.0 and "position_error_mm_std" in s


def test_scripted_evaluation_is_deterministic():
    a, _ = evaluate("indirect", "paper-1", episodes=1, seed0=4, duration=2.0)
    b, _ = evaluate("indirect", "paper-1", episodes=1, seed0=4, duration=2.0)
    assert a == b


@pytest.mark.parametrize("name", ["nominal", "direct"])
def test_colleagues_controllers_evaluate(name):
    pytest.importorskip(f"controllers.{name}")
    (r,), _ = evaluate(name, "paper-1", episodes=1, duration=2.0)
    assert r["controller"] == name and r["success"]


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
    rc = cli.main(["evaluate", "--policy", "zero", "--scenario", "paper-3", "--episodes", "1", "--duration", "1", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "| zero | 0.01 | paper-3 |" in out
    records = json.loads((tmp_path / "records.json").read_text())
    assert records[0]["scenario"] == "paper-3" and records[0]["period"] == 0.01


def test_cli_lists_the_rl_commands(capsys):
    assert cli.main([]) == 0
    out = capsys.readouterr().out
    for cmd in ("train", "evaluate", "compare"):
        assert cmd in out
