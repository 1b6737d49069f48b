"""simulate_batch (many seeds in one compiled call) against simulate, seed by seed."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.runner import simulate, simulate_batch
from coopmanip_env.scenario import FaultEvent

FAULTS = (FaultEvent(2.0, 1, 0.3), FaultEvent(2.0, 3, (0.3, 0.5, 1.0, 0.3, 0.5, 1.0)))
TRACES = ("t", "position_error", "orientation_error", "commanded", "produced", "delivered", "theta_hat")


def _same(a, b):
    assert a.steps == b.steps and a.diverged == b.diverged and a.reason == b.reason and a.code == b.code
    assert a.controller_alarm == b.controller_alarm and a.seed == b.seed
    for key in TRACES:
        assert np.array_equal(a.traces[key], b.traces[key]), key
    ra, rb = a.record(), b.record()
    assert ra.keys() == rb.keys()
    for key in ra:  # NaN metrics when no step was taken
        assert ra[key] == rb[key] or (ra[key] != ra[key] and rb[key] != rb[key]), key


@pytest.mark.parametrize("controller", ["indirect", "direct", "direct-noproj", "nominal"])
def test_batch_equals_simulate_seed_by_seed(controller):
    kw = dict(duration=4.0, faults=FAULTS)
    seeds = [3, 0, 7]
    batch = simulate_batch("paper-3", controller, seeds=seeds, **kw)
    assert [r.seed for r in batch] == seeds
    for res, seed in zip(batch, seeds, strict=True):
        _same(res, simulate("paper-3", controller, seed=seed, **kw))
    assert not np.array_equal(batch[0].traces["position_error"], batch[1].traces["position_error"])


def test_batch_reports_divergence_per_run():
    # one run diverges at the first command (no step), the others run: each as simulate reports it
    kw = dict(duration=1.0, initial_twist=(0, 0, 0, 0, 0, 1e160))
    batch = simulate_batch("paper-1", "indirect", seeds=[0, 1], **kw)
    for res, seed in zip(batch, (0, 1), strict=True):
        _same(res, simulate("paper-1", "indirect", seed=seed, **kw))
        assert res.diverged and res.steps == 0
    assert simulate_batch("paper-1", "indirect", seeds=[]) == []


@pytest.mark.slow
def test_parallel_batch_equals_serial():
    kw = dict(duration=2.0, faults=FAULTS)
    for a, b in zip(simulate_batch("paper-3", "direct", seeds=[1, 2, 3], **kw),
                    simulate_batch("paper-3", "direct", seeds=[1, 2, 3], parallel=True, **kw), strict=True):
        _same(a, b)


def test_controller_alarm_is_the_same_on_every_path():
    """An absurd adaptation gain: every agent's first update is rejected (the direct controller's
    alarm), in the compiled loop, the batch and the public-API loop alike."""
    from controllers.direct import DirectGains
    from controllers.runner import simulate_api

    kw = dict(gains=DirectGains(projection=False, gamma=1e12), duration=0.5, initial_twist=(0.5, 0, 0, 0, 0, 0.5))
    fast = simulate("paper-1", "direct-noproj", seed=0, **kw)
    assert fast.controller_alarm is not None and fast.controller_alarm.startswith("agent 0 at t = 0.010 s: ")
    assert fast.controller_alarm.endswith("adaptation frozen at the last accepted estimate")
    _same(simulate_batch("paper-1", "direct-noproj", seeds=[1, 0], **kw)[1], fast)
    _same(simulate_api("paper-1", "direct-noproj", seed=0, **kw), fast)


def test_batch_of_an_instance_runs_copies():
    from controllers.indirect import IndirectAdaptiveController
    from coopmanip_env.env import CoopManipEnv

    ctrl = IndirectAdaptiveController.from_env(CoopManipEnv("paper-2"))
    batch = simulate_batch("paper-2", ctrl, seeds=[4, 5], duration=1.0)
    assert ctrl.steps == 0  # never reset nor run: each seed ran a copy
    for res, seed in zip(batch, (4, 5), strict=True):
        _same(res, simulate("paper-2", "indirect", seed=seed, duration=1.0))
