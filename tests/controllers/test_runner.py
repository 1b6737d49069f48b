"""The compiled closed-loop runner against the public API (controllers.runner).

``simulate`` runs the plant step and the controller kernels inside one numba loop;
``simulate_api`` is ``env.step(policy(obs))`` in Python. They must be the same run, bit for bit.

(Numba alone would not invalidate the cached ``_loop`` when a kernel it calls changes in another
file; ``coopmanip_env.compiled.jit`` keys the whole cache by a hash of the sources, so that cannot happen.)
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from controllers.indirect import IndirectAdaptiveController
from controllers.runner import RunResult, make_controller, simulate, simulate_api
from coopmanip_env.scenario import FaultEvent

FAULTS = (FaultEvent(5.0, 1, 0.3), FaultEvent(5.0, 3, (0.3, 0.5, 1.0, 0.3, 0.5, 1.0)))
COMMON_TRACES = ("t", "position_error", "orientation_error", "commanded", "delivered", "theta_hat")
STALE = "compiled loop and public API disagree"


def test_compiled_loop_is_bit_identical_to_the_public_api():
    """paper-3 shortened to 10 s with the faults at 5 s: noise on, saturation and faults active."""
    kw = dict(duration=10.0, faults=FAULTS)
    fast = simulate("paper-3", "indirect", seed=3, **kw)
    slow = simulate_api("paper-3", "indirect", seed=3, **kw)
    assert not fast.diverged and not slow.diverged and fast.steps == slow.steps == 1000
    # the run exercises what it should: noise, saturation before and after the fault, the fault
    t = fast.traces["t"]
    sat = np.any(fast.traces["commanded"] != fast.traces["produced"], axis=(1, 2))
    assert sat[t > 5.0].mean() > 0.05  # measured: 17% of the steps after the fault
    dlv, prd = fast.traces["delivered"], fast.traces["produced"]
    assert np.allclose(dlv[t > 5.01, 1], 0.3 * prd[t > 5.01, 1]) and np.allclose(dlv[t < 5.0, 1], prd[t < 5.0, 1])
    for key in COMMON_TRACES:
        a, b = np.asarray(fast.traces[key]), np.asarray(slow.traces[key])
        assert a.shape == b.shape, key
        assert np.array_equal(a, b), f"{key}: max difference {np.abs(a - b).max():.3g}; {STALE}"
    assert fast.metrics == slow.metrics, STALE
    assert fast.record() == slow.record()
    # and the seed matters (the noise is on): another seed, another run
    other = simulate("paper-3", "indirect", seed=4, **kw)
    assert not np.array_equal(other.traces["position_error"], fast.traces["position_error"])


def test_simulate_api_accepts_a_controller_instance():
    from coopmanip_env.env import CoopManipEnv

    env = CoopManipEnv("paper-1", duration=1.0)
    ctrl = IndirectAdaptiveController.from_env(env)
    res = simulate_api("paper-1", ctrl, seed=0, duration=1.0)
    ref = simulate("paper-1", "indirect", seed=0, duration=1.0)
    assert np.array_equal(res.traces["commanded"], ref.traces["commanded"])
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("no-such-controller", env)


@pytest.mark.parametrize(
    "overrides, steps, keyword",
    [
        # 30 m/s initial speed: beyond max_speed = 20 after the first step
        (dict(initial_twist=(30.0, 0, 0, 0, 0, 0)), 1, "max_speed"),
        # 5 cm off the reference with a 1 mm tolerance: lost at the first step
        (dict(initial_pose_offset=(0.05, 0, 0, 0, 0, 0), max_position_error=1e-3), 1, "max_position_error"),
        # a spin that sends the controller wild within a fraction of a second
        (dict(initial_twist=(5.0, 0, 0, 0, 0, 3.0), max_position_error=100.0), None, "max_speed"),
        # a state so large that the integration overflows
        (dict(initial_twist=(1e200, 0, 0, 0, 0, 0)), 1, "non-finite state"),
        # an angular velocity so large that the very first command overflows (no step is taken)
        (dict(initial_twist=(0, 0, 0, 0, 0, 1e160)), 0, "non-finite command"),
    ],
)
def test_divergence_is_reported_not_raised(overrides, steps, keyword):
    fast = simulate("paper-1", "indirect", seed=0, duration=3.0, **overrides)
    slow = simulate_api("paper-1", "indirect", seed=0, duration=3.0, **overrides)
    for res in (fast, slow):
        assert res.diverged is True
        assert isinstance(res.reason, str) and keyword in res.reason, res.reason
        assert 0 <= res.steps < 300
        rec = res.record()  # must work even when no step was taken
        assert rec["diverged"] is True and rec["reason"] == res.reason and rec["steps"] == res.steps
        json.dumps(rec)
    assert fast.steps == slow.steps
    if steps is not None:
        assert fast.steps == steps
    if fast.steps == 0:
        assert all(math.isnan(fast.record()[k]) for k in ("position_error_mm", "fuel_force"))
    else:
        assert fast.metrics == slow.metrics
        assert len(fast.traces["t"]) == fast.steps


REQUIRED_KEYS = {
    "scenario": str, "controller": str, "seed": int, "position_error_mm": float, "orientation_error": float,
    "orientation_error_1e3": float, "fuel_force": float, "fuel_torque": float, "max_position_error_mm": float,
    "diverged": bool, "duration": float, "steps": int,
}


def test_record_is_one_tidy_json_row():
    res = simulate("paper-2", "indirect", seed=5, duration=2.0)
    assert isinstance(res, RunResult)
    rec = res.record()
    assert REQUIRED_KEYS.keys() <= rec.keys() and "reason" in rec
    for key, typ in REQUIRED_KEYS.items():
        assert isinstance(rec[key], typ), (key, type(rec[key]))
    assert (rec["scenario"], rec["controller"], rec["seed"], rec["steps"]) == ("paper-2", "indirect", 5, 200)
    assert rec["diverged"] is False and rec["reason"] is None
    assert rec["duration"] == pytest.approx(2.0)
    assert rec["orientation_error_1e3"] == pytest.approx(1e3 * rec["orientation_error"])
    assert rec["position_error_mm"] == pytest.approx(1e3 * res.traces["position_error"].mean())
    assert rec["fuel_force"] == pytest.approx(0.01 * np.sum(res.traces["delivered"][:, :, :3] ** 2))
    assert rec["fuel_torque"] == pytest.approx(0.01 * np.sum(res.traces["delivered"][:, :, 3:] ** 2))
    assert json.loads(json.dumps(rec)) == rec
    # traces: one sample per step, the state after step k
    assert res.traces["t"][0] == pytest.approx(0.01) and res.traces["t"][-1] == pytest.approx(2.0)
    for key, shape in (("commanded", (200, 4, 6)), ("produced", (200, 4, 6)), ("delivered", (200, 4, 6)), ("theta_hat", (200, 4, 10))):
        assert res.traces[key].shape == shape
