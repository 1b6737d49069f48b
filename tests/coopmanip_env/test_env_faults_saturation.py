"""Faults and saturation as the environment applies them (docs/mathematics.md, sections 3.2 and 7.2).

The references are built outside the environment: the efficiencies of docs/mathematics.md section 7.2, per-axis
clipping typed in with numpy, and the plant advanced by hand with ``dynamics.integrate`` in the
pieces a mid-period fault calls for.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip_env import coopmanip_v0
from coopmanip_env.compiled.dynamics import com_form, integrate
from coopmanip_env.scenario import FaultEvent

LAM_2 = np.full(6, 0.3)
LAM_4 = np.array([0.3, 0.5, 1.0, 0.3, 0.5, 1.0])
U = np.array([[0.4, -0.3, 0.2, 0.05, -0.02, 0.03], [-0.2, 0.5, -0.1, 0.01, 0.04, -0.03],
              [0.3, 0.1, -0.4, -0.02, 0.03, 0.01], [-0.1, -0.2, 0.3, 0.02, -0.01, -0.04]])


def _acts(env, u):
    return {a: u[i].copy() for i, a in enumerate(env.possible_agents)}


@pytest.fixture(scope="module")
def paper2_around_fault():
    """paper-2 (no noise needed here) run with a constant command up to just past 85 s."""
    env = coopmanip_v0.parallel_env("paper-2", duration=85.05, sensor_noise_std=0.0, max_position_error=1e3)
    env.reset(seed=0)
    rec = []
    acts = _acts(env, U)
    while env.agents:
        _, _, _, _, infos = env.step(acts)
        rec.append(infos)
    return env, rec


def test_fault_changes_the_delivered_wrench_from_the_step_starting_at_85_s(paper2_around_fault):
    env, rec = paper2_around_fault
    dt = env.config.dt
    names = env.possible_agents
    k_fault = round(85.0 / dt)  # the step that starts at 85 s (from t = 85.00 to 85.01)
    assert len(rec) == k_fault + 5
    t = np.array([infos["agent_0"]["t"] for infos in rec])
    np.testing.assert_allclose(t, (np.arange(len(rec)) + 1) * dt, rtol=1e-14)
    produced = np.array([[infos[a]["produced"] for a in names] for infos in rec])
    delivered = np.array([[infos[a]["delivered"] for a in names] for infos in rec])
    np.testing.assert_array_equal(produced, np.broadcast_to(U, produced.shape))  # no saturation in paper-2
    lam = np.ones_like(produced)
    lam[k_fault:, 1] = LAM_2
    lam[k_fault:, 3] = LAM_4
    np.testing.assert_array_equal(delivered, lam * produced)
    # the step just before 85 s is healthy for everyone; the next one is not
    assert np.array_equal(delivered[k_fault - 1, 1], U[1])
    assert not np.array_equal(delivered[k_fault, 1], U[1])
    assert rec[k_fault]["agent_0"]["t"] == pytest.approx(85.0 + dt)


def _grasp_state_after(env, x0, pieces):
    """Advance x0 by hand through (duration, delivered (N, 6), n_sub) pieces."""
    body = com_form(np.ascontiguousarray(env.config.theta))
    grasp = np.ascontiguousarray(env.config.grasp_array)
    x = x0.copy()
    for h, delivered, ns in pieces:
        x = integrate(x, h, ns, *body, grasp, np.ascontiguousarray(delivered))
    return x


@pytest.mark.parametrize("substeps", [1, 4])
def test_fault_between_control_instants_acts_inside_the_step(substeps):
    """Fault at t = 0.015 with dt = 0.01: the period [0.01, 0.02] is integrated as 5 ms healthy
    plus 5 ms faulty, and its reported wrenches are the time-weighted means of the two."""
    lam_f = np.array([0.2, 0.4, 0.6, 0.8, 0.5, 0.3])
    env = coopmanip_v0.parallel_env("paper-1", duration=1.0, sensor_noise_std=0.0, physics_substeps=substeps,
                                    faults=(FaultEvent(0.015, 2, tuple(lam_f)),))
    env.reset(seed=0)
    acts = _acts(env, U)
    _, _, _, _, inf0 = env.step(acts)
    np.testing.assert_array_equal(inf0["agent_2"]["delivered"], U[2])  # still healthy in [0, 0.01]
    x1 = env.state()
    _, _, _, _, inf1 = env.step(acts)
    x2 = env.state()
    healthy = U.copy()
    faulty = U.copy()
    faulty[2] = lam_f * U[2]
    ns = max(1, round(substeps / 2))
    t1, tf, t2 = 0.01, 0.015, 2 * 0.01
    expected = _grasp_state_after(env, x1, [(tf - t1, healthy, ns), (t2 - tf, faulty, ns)])
    np.testing.assert_allclose(x2, expected, rtol=0, atol=1e-15)
    # it is neither the healthy nor the faulty period, and the difference is far above rounding
    whole_healthy = _grasp_state_after(env, x1, [(0.01, healthy, substeps)])
    whole_faulty = _grasp_state_after(env, x1, [(0.01, faulty, substeps)])
    assert np.abs(x2 - whole_healthy).max() > 1e-9 and np.abs(x2 - whole_faulty).max() > 1e-9
    np.testing.assert_allclose(inf1["agent_2"]["delivered"], 0.5 * U[2] + 0.5 * lam_f * U[2], rtol=1e-12)
    np.testing.assert_array_equal(inf1["agent_0"]["delivered"], U[0])
    # from the next period on, agent 2 is faulty for the whole period
    _, _, _, _, inf2 = env.step(acts)
    np.testing.assert_array_equal(inf2["agent_2"]["delivered"], lam_f * U[2])
    x3 = env.state()
    np.testing.assert_allclose(x3, _grasp_state_after(env, x2, [(0.01, faulty, substeps)]), rtol=0, atol=1e-15)


def test_healthy_step_matches_a_hand_integration():
    env = coopmanip_v0.parallel_env("paper-1", duration=1.0, sensor_noise_std=0.0, physics_substeps=3)
    env.reset(seed=0)
    x0 = env.state()
    env.step(_acts(env, U))
    np.testing.assert_allclose(env.state(), _grasp_state_after(env, x0, [(0.01, U, 3)]), rtol=0, atol=1e-15)


def test_fault_at_time_zero_applies_from_the_first_step():
    env = coopmanip_v0.parallel_env("paper-1", duration=1.0, sensor_noise_std=0.0, faults=(FaultEvent(0.0, 1, 0.5),))
    env.reset(seed=0)
    _, _, _, _, infos = env.step(_acts(env, U))
    np.testing.assert_array_equal(infos["agent_1"]["delivered"], 0.5 * U[1])
    # and a reset restores the healthy actuators before re-applying the schedule
    env2 = coopmanip_v0.parallel_env("paper-1", duration=1.0, sensor_noise_std=0.0, faults=(FaultEvent(0.02, 1, 0.5),))
    for _ in range(2):
        env2.reset(seed=0)
        d = [env2.step(_acts(env2, U))[4]["agent_1"]["delivered"] for _ in range(3)]
        np.testing.assert_array_equal(d[0], U[1])
        np.testing.assert_array_equal(d[1], U[1])
        np.testing.assert_array_equal(d[2], 0.5 * U[1])


# ----------------------------------------------------------------------------------------
# saturation
# ----------------------------------------------------------------------------------------
LIM = 0.5
EDGE = np.array([
    [0.3, LIM, 0.7, -np.nextafter(LIM, 0.0), -LIM, -2.0],
    [np.nextafter(LIM, 1.0), -np.nextafter(LIM, 1.0), 1e6, 0.0, 0.49, -0.51],
    [-0.1, 0.2, -0.3, 0.6, -0.6, np.nextafter(LIM, 0.0)],
    [5.0, -5.0, 0.5, -0.5, 0.25, -0.25],
])


def test_paper3_saturation_clips_per_axis_exactly_at_half():
    env = coopmanip_v0.parallel_env("paper-3", duration=1.0, sensor_noise_std=0.0)
    env.reset(seed=0)
    x0 = env.state()
    _, _, _, _, infos = env.step(_acts(env, EDGE))
    ref = np.clip(EDGE, -LIM, LIM)
    for i, a in enumerate(env.possible_agents):
        inf = infos[a]
        np.testing.assert_array_equal(inf["commanded"], EDGE[i])
        np.testing.assert_array_equal(inf["produced"], ref[i])
        np.testing.assert_array_equal(inf["delivered"], ref[i])  # healthy before 85 s
        np.testing.assert_array_equal(inf["dead_zone"], EDGE[i] - ref[i])
        assert np.all(np.abs(inf["produced"]) <= LIM)
    # the plant received the clipped wrench
    np.testing.assert_allclose(env.state(), _grasp_state_after(env, x0, [(0.01, ref, 1)]), rtol=0, atol=1e-15)


def test_command_saturation_then_efficiency_after_a_fault():
    """paper-3 (command saturation, eq. 4): delivered = lambda * clip(u)."""
    env = coopmanip_v0.parallel_env("paper-3", duration=1.0, sensor_noise_std=0.0,
                                    faults=(FaultEvent(0.0, 1, 0.3), FaultEvent(0.0, 3, tuple(LAM_4))))
    env.reset(seed=0)
    _, _, _, _, infos = env.step(_acts(env, EDGE))
    lam = np.array([np.ones(6), LAM_2, np.ones(6), LAM_4])
    for i, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(infos[a]["produced"], np.clip(EDGE[i], -LIM, LIM))
        np.testing.assert_array_equal(infos[a]["delivered"], lam[i] * np.clip(EDGE[i], -LIM, LIM))


def test_delivered_saturation_mode():
    """"delivered": delivered = clip(lambda u) and produced = delivered / lambda (dead zone
    u - produced): a faulty agent may command beyond the limit without saturating."""
    u = np.array([[1.0, 2.0, -1.0, -2.0, 0.1, 10.0]] * 4)
    env = coopmanip_v0.parallel_env("paper-3", duration=1.0, sensor_noise_std=0.0, saturation_mode="delivered",
                                    faults=(FaultEvent(0.0, 1, 0.3),))
    env.reset(seed=0)
    x0 = env.state()
    _, _, _, _, infos = env.step(_acts(env, u))
    lam1 = 0.3
    d1 = np.clip(lam1 * u[1], -LIM, LIM)
    np.testing.assert_array_equal(infos["agent_1"]["delivered"], d1)
    np.testing.assert_allclose(infos["agent_1"]["delivered"], [0.3, 0.5, -0.3, -0.5, 0.03, 0.5], rtol=1e-15)
    np.testing.assert_allclose(infos["agent_1"]["produced"], d1 / lam1, rtol=1e-15)
    np.testing.assert_allclose(infos["agent_1"]["dead_zone"], u[1] - d1 / lam1, rtol=0, atol=1e-15)
    assert infos["agent_1"]["dead_zone"][0] == 0.0  # 0.3 < 0.5: not saturated at all
    # a healthy agent saturates as in the command reading
    np.testing.assert_array_equal(infos["agent_0"]["delivered"], np.clip(u[0], -LIM, LIM))
    # the command reading of the same input differs
    env_c = coopmanip_v0.parallel_env("paper-3", duration=1.0, sensor_noise_std=0.0, faults=(FaultEvent(0.0, 1, 0.3),))
    env_c.reset(seed=0)
    inf_c = env_c.step(_acts(env_c, u))[4]
    np.testing.assert_allclose(inf_c["agent_1"]["delivered"], 0.3 * np.clip(u[1], -LIM, LIM), rtol=1e-15)
    assert not np.allclose(inf_c["agent_1"]["delivered"], infos["agent_1"]["delivered"])
    delivered = np.stack([infos[a]["delivered"] for a in env.possible_agents])
    np.testing.assert_allclose(env.state(), _grasp_state_after(env, x0, [(0.01, delivered, 1)]), rtol=0, atol=1e-15)


def test_normalized_actions_are_clipped_and_scaled():
    env = coopmanip_v0.parallel_env("paper-1", duration=1.0, sensor_noise_std=0.0, action_mode="normalized",
                                    action_scale=(2.0, 0.5))
    env.reset(seed=0)
    u = np.array([[0.5, -1.0, 1.5, 0.2, -3.0, 1.0]] * 4)
    infos = env.step(_acts(env, u))[4]
    np.testing.assert_allclose(infos["agent_0"]["commanded"], [1.0, -2.0, 2.0, 0.1, -0.5, 0.5], rtol=1e-15)
    np.testing.assert_allclose(infos["agent_0"]["delivered"], [1.0, -2.0, 2.0, 0.1, -0.5, 0.5], rtol=1e-15)
