"""A user's own controller, given as ``package.module:ClassName``, goes through every study tool.

The controller is a plain-Python computed-torque :class:`~controllers.base.ScriptedPolicy` in a
module written to a temporary folder (no compiled law: it runs on the public-API loop). The study
tools must run exactly that controller (records equal to :func:`controllers.runner.simulate_api`
on the class), name it by its ``name`` attribute or its class name, and refuse a bad import path
while parsing (usage line, exit status 2).
"""

from __future__ import annotations

import importlib
import json
import math
import sys
import textwrap

import pytest

from baselines import cli
from baselines.study.policies import load_policy
from controllers.registry import ControllerSpecError
from controllers.runner import ApiLoopWarning, simulate_api

#: the user's module: computed torque with the prior's inertia (Newton-Euler about P, inertial
#: frame), the team wrench shared equally and moved to each agent's nominal grasp point
USER_MODULE = textwrap.dedent('''
    import numpy as np

    from controllers.base import ScriptedPolicy
    from coopmanip_env.compiled.plant import tracking_errors
    from coopmanip_env.dynamics import inertia_matrix
    from coopmanip_env.observation import OBS


    class MyCtrl(ScriptedPolicy):
        """F = m a + alpha x c + w x (w x c), T = c x a + J alpha + w x J w for the desired accelerations
        a = a_ref - k_p p~ - k_d v~, alpha = alpha_ref - k_p sigma~ - k_d w~ (c = R h, J = R J_P R^T)."""

        k_p, k_d = 1.0, 2.0

        def reset(self, observations, infos=None):
            th = self.prior.theta
            self.m, self.h, self.J = th[0], th[1:4], inertia_matrix(th)  # mass, m r_b, inertia about P (P axes)

        def __call__(self, observations):
            f = OBS.unpack(observations[self.agents[0]])
            pe, se, ve, we = tracking_errors(f["p"], f["R"], f["v"], f["w"], f["p_ref"], f["R_ref"], f["v_ref"], f["w_ref"])
            a = f["a_ref"] - self.k_p * pe - self.k_d * ve
            al = f["alpha_ref"] - self.k_p * se - self.k_d * we
            R, w = f["R"], f["w"]
            c, J = R @ self.h, R @ self.J @ R.T
            F = self.m * a + np.cross(al, c) + np.cross(w, np.cross(w, c))
            T = np.cross(c, a) + J @ al + np.cross(w, J @ w)
            n = len(self.agents)
            return {name: np.concatenate([F / n, T / n - np.cross(R @ self.prior.grasp[i], F / n)])
                    for i, name in enumerate(self.agents)}


    class NamedCtrl(MyCtrl):
        name = "computed-torque"


    class NotAPolicy:
        pass
''')

DURATION = 2.0
_METRICS = ("position_error_mm", "orientation_error", "fuel_force", "fuel_torque", "max_position_error_mm")


@pytest.fixture
def mymod(tmp_path, monkeypatch):
    """The user's module ``mymod``, importable from ``tmp_path`` (a fresh import for each test)."""
    (tmp_path / "mymod.py").write_text(USER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("mymod", None)
    yield importlib.import_module("mymod")
    sys.modules.pop("mymod", None)


def _reference(cls: type) -> dict:
    """The record of the class's own run through the public API (seed 0, the tests' duration)."""
    return simulate_api("paper-1", cls, 0, duration=DURATION).record()


def _same_run(record: dict, reference: dict, name: str) -> None:
    assert record["controller"] == name and record["steps"] == round(DURATION / 0.01) and not record["diverged"]
    assert all(math.isfinite(record[m]) for m in _METRICS), record
    assert record["fuel_force"] > 0.0  # it commanded wrenches: not the zero policy
    assert {k: record[k] for k in reference if k != "controller"} == {k: v for k, v in reference.items() if k != "controller"}


def test_evaluate_runs_the_user_class_by_import_path(mymod, tmp_path, capsys):
    out = tmp_path / "eval"
    with pytest.warns(ApiLoopWarning, match="MyCtrl"):  # no compiled law: the public-API loop, said once
        rc = cli.main(["evaluate", "--policy", "mymod:MyCtrl", "--scenario", "paper-1", "--duration", str(DURATION),
                       "--episodes", "1", "--out", str(out)])
    assert rc == 0 and "| MyCtrl | 0.01 | paper-1 |" in capsys.readouterr().out
    (record,) = json.loads((out / "records.json").read_text())
    assert record["policy"] == "MyCtrl" and record["success"] is True
    _same_run(record, _reference(mymod.MyCtrl), "MyCtrl")
    (summary,) = json.loads((out / "summary.json").read_text())
    assert summary["policy"] == summary["controller"] == "MyCtrl" and summary["n"] == 1


def test_reproduce_runs_user_classes_named_by_their_name_or_class(mymod, tmp_path):
    out = tmp_path / "repro"
    rc = cli.main(["reproduce", "--scenario", "paper-1", "--controller", "mymod:MyCtrl", "mymod:NamedCtrl",
                   "--duration", str(DURATION), "--no-progress", "--out", str(out)])
    assert rc == 0
    plain, named = json.loads((out / "results.json").read_text())
    _same_run(plain, _reference(mymod.MyCtrl), "MyCtrl")
    _same_run(named, _reference(mymod.NamedCtrl), "computed-torque")
    table = (out / "table.txt").read_text()
    assert "MyCtrl" in table and "computed-torque" in table and (out / "tracking_errors.png").exists()


def test_compare_runs_the_user_class_beside_the_built_in_policies(mymod, tmp_path, capsys):
    out = tmp_path / "cmp"
    rc = cli.main(["compare", "--policies", "zero", "mymod:MyCtrl", "--scenarios", "paper-1", "--duration", str(DURATION),
                   "--episodes", "1", "--out", str(out)])
    assert rc == 0 and "| MyCtrl | 0.01 | paper-1 |" in capsys.readouterr().out
    zero, mine = json.loads((out / "records.json").read_text())
    assert zero["policy"] == "zero" and mine["policy"] == "MyCtrl"
    _same_run(mine, _reference(mymod.MyCtrl), "MyCtrl")
    assert "| MyCtrl |" in (out / "table.md").read_text() and (out / "tracking_paper-1.png").exists()


BAD_SPECS = (("mymod:Nope", "has no 'Nope'"), ("mymod:NotAPolicy", "not a ScriptedPolicy subclass"),
             ("no_such_module_xyz:MyCtrl", "cannot import module 'no_such_module_xyz'"))
COMMANDS = {
    "evaluate": lambda spec, out: ["evaluate", "--policy", spec, "--out", out],
    "reproduce": lambda spec, out: ["reproduce", "--controller", spec, "--out", out],
    "compare": lambda spec, out: ["compare", "--policies", "zero", spec, "--out", out],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize(("spec", "why"), BAD_SPECS)
def test_a_bad_import_path_is_a_usage_error(mymod, tmp_path, capsys, command, spec, why):
    with pytest.raises(SystemExit) as exc:
        cli.main(COMMANDS[command](spec, str(tmp_path / "out")))
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith(f"usage: coopmanip {command}") and why in err, err
    assert "Traceback" not in err and not (tmp_path / "out").exists()  # refused before anything ran


def test_load_policy_gives_the_class_or_a_controller_spec_error(mymod):
    assert load_policy("mymod:MyCtrl") is mymod.MyCtrl
    for spec, why in BAD_SPECS:
        with pytest.raises(ControllerSpecError, match=why):
            load_policy(spec)
