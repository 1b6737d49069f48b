"""``evaluate`` reports the episode return and can draw held-out faults per seed."""

import numpy as np
import pytest

from baselines.study.evaluate import heldout_faults, run_episode
from baselines.study.policies import ZeroPolicy
from coopmanip_env import CoopManipEnv


def test_episode_return_is_the_sum_of_the_env_rewards():
    kw = {"duration": 5.0}
    rec, _ = run_episode(ZeroPolicy, "paper-1", 3, **kw)
    env = CoopManipEnv("paper-1", **kw)
    env.reset(seed=3)
    total = 0.0
    while env.agents:
        _, r, *_ = env.step({a: np.zeros(6) for a in env.agents})
        total += r["agent_0"]
    assert rec["episode_return"] == pytest.approx(total, rel=1e-12)


def test_episode_return_charges_the_effort_of_a_controller():
    kw = {"duration": 5.0}
    rec, res = run_episode("nominal", "paper-1", 0, **kw)
    env = CoopManipEnv("paper-1", **kw)
    w_p, w_o, w_u = env.config.reward_weights
    s_p, s_o = env.config.reward_scales
    tr = res.traces
    tracking_only = -np.sum(w_p * tr["position_error"] / s_p + w_o * tr["orientation_error"] / s_o)
    effort = np.sum(tr["produced"] ** 2, axis=2).mean(axis=1).sum()  # action_scale (1, 1) in the raw preset
    assert effort > 0
    assert rec["episode_return"] == pytest.approx(tracking_only - w_u * effort, rel=1e-9)


def test_heldout_faults_vary_with_the_seed_and_are_outside_training():
    draws = [heldout_faults(4, 260.0, s) for s in range(20)]
    assert draws[0] == heldout_faults(4, 260.0, 0)  # deterministic
    assert len({d[0].time for d in draws}) == 20 and len({(d[0].agent, d[1].agent) for d in draws}) > 2
    for d in draws:
        assert len(d) == 2 and d[0].agent != d[1].agent and d[0].time == d[1].time
        assert 0.3 * 260 <= d[0].time <= 0.7 * 260
        assert all(0.2 <= e <= 0.6 for f in d for e in f.efficiency)


def test_evaluate_records_the_faults_it_ran():
    rec0, _ = run_episode(ZeroPolicy, "paper-2", 0, faults="heldout", duration=20.0)
    rec1, _ = run_episode(ZeroPolicy, "paper-2", 1, faults="heldout", duration=20.0)
    assert rec0["faults"] != rec1["faults"] and len(rec0["faults"]) == 2
    plain, _ = run_episode(ZeroPolicy, "paper-2", 0, duration=20.0)
    assert plain["faults"][0][0] == 85.0  # the scenario's own schedule
    with pytest.raises(ValueError, match="faults must be one of"):
        run_episode(ZeroPolicy, "paper-2", 0, faults="random")


def test_compare_draws_the_same_heldout_faults_for_every_policy(tmp_path, capsys):
    import json

    from baselines.cli import main

    out = tmp_path / "cmp"
    assert main(["compare", "--policies", "nominal", "zero", "--scenarios", "paper-1", "--episodes", "2", "--duration", "20",
                 "--faults", "heldout", "--out", str(out)]) == 0
    records = json.loads((out / "records.json").read_text())
    cfg_n, duration = 4, 20.0
    for rec in records:
        expected = heldout_faults(cfg_n, duration, rec["seed"])
        assert [f[0] for f in rec["faults"]] == [f.time for f in expected]
        assert [f[1] for f in rec["faults"]] == [f.agent for f in expected]
    by_seed = {}
    for rec in records:
        by_seed.setdefault(rec["seed"], []).append(rec["faults"])
    assert len(by_seed) == 2 and all(a == b for a, b in by_seed.values())  # nominal's draw is zero's
    assert by_seed[0] != by_seed[1]
    assert json.loads((out / "manifest.json").read_text())["config"]["faults"] == "heldout"
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--faults", "some", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and "--faults" in capsys.readouterr().err
