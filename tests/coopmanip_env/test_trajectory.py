"""Reference trajectory (coopmanip_env.trajectory): closed forms against finite differences and
the geometry of the eight (lemniscate of Gerono y^2 = x^2 (1 - x^2 / a^2))."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coopmanip_env.trajectory import Lemniscate, Reference, Trajectory

TRAJ = Lemniscate(size=2.0, period=100.0, turns=3.0, ramp_time=10.0, height=0.3, path_centre=(0.5, -1.0, 2.0),
                  R0=tuple(map(tuple, Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix())))
FAST = Lemniscate(size=1.5, period=12.0, turns=3.0, ramp_time=4.0, height=0.2)


def vee(S):
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2.0


def _times(traj):
    tr = traj.ramp_time
    return [0.3, 0.5 * tr, tr - 1e-3, tr, tr + 1e-3, 1.3 * tr, 0.37 * traj.period + tr, 2.2 * traj.period]


@pytest.mark.parametrize("traj", [TRAJ, FAST], ids=["paper-like", "fast"])
def test_derivatives_match_central_differences(traj):
    h = 1e-4
    for t in _times(traj):
        r = traj.evaluate(t)
        rp, rm = traj.evaluate(t + h), traj.evaluate(t - h)
        scale_v = max(1.0, np.linalg.norm(r.v))
        np.testing.assert_allclose(r.v, (rp.p - rm.p) / (2 * h), atol=1e-7 * scale_v, err_msg=f"v at t={t}")
        np.testing.assert_allclose(r.a, (rp.v - rm.v) / (2 * h), atol=1e-7, err_msg=f"a at t={t}")
        np.testing.assert_allclose(r.alpha, (rp.w - rm.w) / (2 * h), atol=1e-7, err_msg=f"alpha at t={t}")
        # d/dt R = [w]x R (spatial angular velocity): [w]x = Rdot R^T
        Rdot = (rp.R - rm.R) / (2 * h)
        S = Rdot @ r.R.T
        np.testing.assert_allclose(S + S.T, 0.0, atol=1e-7)
        np.testing.assert_allclose(vee(S), r.w, atol=1e-7, err_msg=f"w at t={t}")
        # the body-frame reading R^T Rdot would differ (R0 is not about z)
        if np.linalg.norm(r.w) > 0.1 and traj is TRAJ:
            assert not np.allclose(vee(r.R.T @ Rdot), r.w, atol=1e-4)


def test_reference_is_continuous_through_the_end_of_the_ramp():
    tr = TRAJ.ramp_time
    for eps in (1e-7, 1e-9):
        a, b = TRAJ.evaluate(tr - eps), TRAJ.evaluate(tr + eps)
        for name in Reference._fields:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-6, err_msg=name)


def test_starts_at_rest():
    for traj in (TRAJ, FAST, Lemniscate()):
        r0 = traj.evaluate(0.0)
        for name in ("v", "w", "a", "alpha"):
            np.testing.assert_array_equal(getattr(r0, name), 0.0)
        np.testing.assert_allclose(r0.R, np.asarray(traj.R0), atol=1e-15)
        rneg = traj.evaluate(-1.0)  # before t = 0 it holds the start
        np.testing.assert_array_equal(rneg.p, r0.p)
        r_small = traj.evaluate(1e-3)
        assert np.linalg.norm(r_small.v) < 1e-6


def test_reference_types_and_shapes():
    r = TRAJ.evaluate(3.0)
    assert isinstance(r, Reference)
    assert isinstance(TRAJ, Trajectory)
    for name, shape in zip(Reference._fields, ((3,), (3, 3), (3,), (3,), (3,), (3,))):
        assert getattr(r, name).shape == shape
    np.testing.assert_allclose(r.R @ r.R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(r.R) == pytest.approx(1.0)


def test_geometric_centre_traces_the_eight():
    a = TRAJ.size
    c0 = np.asarray(TRAJ.path_centre)
    co = np.asarray(TRAJ.centre_offset)
    ts = np.linspace(TRAJ.ramp_time, TRAJ.ramp_time + TRAJ.period, 2001)
    centres = np.array([(lambda r: r.p + r.R @ co)(TRAJ.evaluate(t)) for t in ts]) - c0
    x, y, z = centres.T
    np.testing.assert_allclose(y**2, x**2 * (1 - x**2 / a**2), atol=1e-12)  # Gerono's lemniscate
    np.testing.assert_allclose(z, TRAJ.height / a * x, atol=1e-12)  # out-of-plane part rides along x
    assert x.max() == pytest.approx(a, rel=1e-5) and x.min() == pytest.approx(-a, rel=1e-5)
    assert y.max() == pytest.approx(a / 2, rel=1e-4) and y.min() == pytest.approx(-a / 2, rel=1e-4)
    # an eight: the path crosses x = 0 twice per lap, both times at the centre
    crossings = np.nonzero(np.diff(np.sign(x)))[0]
    assert len(crossings) == 2
    np.testing.assert_allclose(centres[crossings, 1], 0.0, atol=1e-2)
    # periodic after the ramp
    for t in (12.0, 37.5):
        r1, r2 = TRAJ.evaluate(t), TRAJ.evaluate(t + TRAJ.period)
        np.testing.assert_allclose(r1.p + r1.R @ co, r2.p + r2.R @ co, atol=1e-10)
        np.testing.assert_allclose(r1.v, r2.v, atol=1e-12)
        np.testing.assert_allclose(r1.a, r2.a, atol=1e-12)


def test_P_is_offset_from_the_geometric_centre_by_the_body_vector():
    co = np.asarray(TRAJ.centre_offset)
    for t in (0.0, 20.0, 55.0):
        r = TRAJ.evaluate(t)
        centre = r.p + r.R @ co
        # the centre's velocity is the eight's: v_c = v + w x (R co)
        h = 1e-5
        rp, rm = TRAJ.evaluate(t + h), TRAJ.evaluate(t - h)
        vc_fd = ((rp.p + rp.R @ co) - (rm.p + rm.R @ co)) / (2 * h)
        np.testing.assert_allclose(r.v + np.cross(r.w, r.R @ co), vc_fd, atol=1e-8)
        assert np.linalg.norm(centre - r.p) == pytest.approx(np.linalg.norm(co))


@pytest.mark.parametrize("turns", [3.0, 1.0, -2.0])
def test_turns_per_lap(turns):
    traj = Lemniscate(size=2.0, period=100.0, turns=turns, ramp_time=10.0)
    t0 = traj.ramp_time + 3.0
    ts = np.linspace(t0, t0 + traj.period, 4001)
    yaw = np.unwrap([np.arctan2(traj.evaluate(t).R[1, 0], traj.evaluate(t).R[0, 0]) for t in ts])
    assert (yaw[-1] - yaw[0]) / (2 * np.pi) == pytest.approx(turns, abs=1e-9)
    # the rotation is about the inertial z axis, at the constant cruise rate
    r = traj.evaluate(t0)
    np.testing.assert_allclose(r.w, [0.0, 0.0, turns * 2 * np.pi / traj.period], atol=1e-15)
    np.testing.assert_allclose(traj.evaluate(t0).R, traj.evaluate(t0 + traj.period).R, atol=1e-10)


def test_paper_preset_makes_three_turns():
    from coopmanip_env.scenario import make_scenario

    traj = make_scenario("paper-1").trajectory
    assert traj.turns == 3.0
    r = traj.evaluate(50.0)
    assert r.w[2] == pytest.approx(3 * 2 * np.pi / traj.period)


def test_scaled():
    s = TRAJ.scaled(0.5)
    assert s.size == TRAJ.size * 0.5 and s.height == TRAJ.height * 0.5 and s.period == TRAJ.period
    r, rs = TRAJ.evaluate(33.0), s.evaluate(33.0)
    co = np.asarray(TRAJ.centre_offset)
    c0 = np.asarray(TRAJ.path_centre)
    np.testing.assert_allclose(rs.p + rs.R @ co - c0, 0.5 * (r.p + r.R @ co - c0), atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"size": 0.0}, "size"),
        ({"size": -1.0}, "size"),
        ({"size": float("nan")}, "size"),
        ({"period": 0.0}, "period"),
        ({"period": float("inf")}, "period"),
        ({"ramp_time": -1.0}, "ramp_time"),
        ({"turns": float("nan")}, "turns"),
        ({"height": float("inf")}, "height"),
        ({"R0": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0))}, "R0"),  # a reflection
        ({"R0": ((2.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))}, "R0"),
        ({"R0": ((1.0, 0.0), (0.0, 1.0))}, "R0"),
        ({"path_centre": (0.0, 0.0)}, "path_centre"),
        ({"centre_offset": (0.0, 0.0, 0.0, 1.0)}, "centre_offset"),
    ],
)
def test_validation_errors_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Lemniscate(**kwargs)


def test_no_ramp_is_allowed():
    traj = Lemniscate(ramp_time=0.0)
    r = traj.evaluate(1e-6)  # at cruise speed right away (t <= 0 holds the start at rest)
    omega = 2 * np.pi / traj.period
    np.testing.assert_allclose(r.w, [0.0, 0.0, traj.turns * omega], atol=1e-15)
    assert np.linalg.norm(r.v) > 0.5 * traj.size * omega
