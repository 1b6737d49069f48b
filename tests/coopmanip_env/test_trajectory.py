"""Reference trajectories (coopmanip_env.trajectory), the readable Python closed forms: derivatives
against finite differences of p and R, start at rest, continuity, and the geometry of each path
(the eight is Gerono's lemniscate y^2 = x^2 (1 - x^2 / a^2); the circle; the straight minimum-jerk
move with its rotation about a fixed axis). The compiled kernels are tested in
test_trajectory_kernels.py."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coopmanip_env.trajectory import (
    Circle,
    Lemniscate,
    PointToPoint,
    Reference,
    Trajectory,
    TrajectoryError,
)

TRAJ = Lemniscate(size=2.0, period=100.0, turns=3.0, ramp_time=10.0, height=0.3, path_centre=(0.5, -1.0, 2.0),
                  R0=tuple(map(tuple, Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix())))
FAST = Lemniscate(size=1.5, period=12.0, turns=3.0, ramp_time=4.0, height=0.2)


R0_TILTED = tuple(map(tuple, Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()))
CIRC = Circle(radius=1.5, period=20.0, turns=1.0, ramp_time=5.0, start_angle=0.4, path_centre=(1.0, 2.0, 3.0),
              centre_offset=(0.1, 0.2, -0.5), R0=R0_TILTED)
CIRC_FLAT = Circle(radius=0.8, period=15.0, turns=0.0, ramp_time=3.0)
MOVE = PointToPoint(start=(0.0, 0.0, 1.0), end=(1.0, -2.0, 1.5), duration=8.0, start_time=2.0, axis=(1.0, 1.0, 1.0),
                    angle=2.0, centre_offset=(0.1, 0.2, -0.5), R0=R0_TILTED)
MOVE_BIG = PointToPoint(start=(0.5, 0.5, 0.0), end=(-1.0, 0.0, 0.0), duration=5.0, axis=(0.0, 2.0, 0.0), angle=4.0)

#: Every built-in kind, with parameters that exercise each term (tilted R0, offset centre).
ALL = {"lemniscate": TRAJ, "lemniscate-fast": FAST, "circle": CIRC, "circle-flat": CIRC_FLAT, "move": MOVE,
       "move-big": MOVE_BIG}


def vee(S):
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2.0


def special_times(traj):
    """Where a trajectory switches formula: its start, the end of the ramp, the move's ends."""
    if isinstance(traj, PointToPoint):
        return [traj.start_time, traj.start_time + traj.duration]
    return [0.0, traj.ramp_time]


def sample_times(traj):
    """Times across each regime: before, inside and after every switch; on the switch itself where
    the reference is smooth enough for central differences (the ramp's end: the phase is C^3 there;
    the minimum-jerk move's ends are not sampled: its jerk jumps, so a difference of v straddling
    them is only O(h) accurate; their continuity is tested separately)."""
    if isinstance(traj, PointToPoint):
        t0, T = traj.start_time, traj.duration
        return [t0 - 0.5, t0 + 1e-3, t0 + 0.13 * T, t0 + 0.5 * T, t0 + 0.77 * T, t0 + T - 1e-3, t0 + T + 1e-3, t0 + 1.5 * T]
    tr = traj.ramp_time
    return [0.3, 0.5 * tr, tr - 1e-3, tr, tr + 1e-3, 1.3 * tr, 0.37 * traj.period + tr, 2.2 * traj.period]


def assert_derivatives_match_differences(ref_at, t, label, h=1e-4):
    """v = dp/dt, [w]x = dR/dt R^T, a = dv/dt = d^2p/dt^2, alpha = dw/dt, by central differences
    of ``ref_at(t) -> (p, R, v, w, a, alpha)`` (tolerances: the O(h^2) truncation and round-off)."""
    r, rp, rm = ref_at(t), ref_at(t + h), ref_at(t - h)
    scale = max(1.0, float(np.abs(r[0]).max()))
    np.testing.assert_allclose(r[2], (rp[0] - rm[0]) / (2 * h), atol=1e-7 * scale, err_msg=f"v at t={t} ({label})")
    Rdot = (rp[1] - rm[1]) / (2 * h)
    S = Rdot @ r[1].T
    np.testing.assert_allclose(S + S.T, 0.0, atol=1e-7, err_msg=f"dR/dt R^T skew at t={t} ({label})")
    np.testing.assert_allclose(r[3], vee(S), atol=1e-7, err_msg=f"w at t={t} ({label})")
    np.testing.assert_allclose(r[4], (rp[2] - rm[2]) / (2 * h), atol=1e-7, err_msg=f"a at t={t} ({label})")
    np.testing.assert_allclose(r[5], (rp[3] - rm[3]) / (2 * h), atol=1e-7, err_msg=f"alpha at t={t} ({label})")
    h2 = 1e-3  # second difference of p: a without going through v
    rp2, rm2 = ref_at(t + h2), ref_at(t - h2)
    np.testing.assert_allclose(r[4], (rp2[0] - 2 * r[0] + rm2[0]) / h2**2, atol=1e-6 * scale,
                               err_msg=f"a vs d2p/dt2 at t={t} ({label})")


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
    for name, shape in zip(Reference._fields, ((3,), (3, 3), (3,), (3,), (3,), (3,)), strict=True):
        assert getattr(r, name).shape == shape
    np.testing.assert_allclose(r.R @ r.R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(r.R) == pytest.approx(1.0)


def test_geometric_centre_traces_the_eight():
    a = TRAJ.size
    c0 = np.asarray(TRAJ.path_centre)
    co = np.asarray(TRAJ.centre_offset)
    ts = np.linspace(TRAJ.ramp_time, TRAJ.ramp_time + TRAJ.period, 2001)
    centres = np.array([r.p + r.R @ co for r in map(TRAJ.evaluate, ts)]) - c0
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


# ----------------------------------------------------------------------------------------
# Every built-in: first principles
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(ALL))
def test_every_builtin_derivatives_match_differences(name):
    traj = ALL[name]
    for t in sample_times(traj):
        assert_derivatives_match_differences(traj.evaluate, t, name)


@pytest.mark.parametrize("name", list(ALL))
def test_every_builtin_starts_at_rest_and_is_continuous(name):
    traj = ALL[name]
    r0 = traj.evaluate(0.0)
    for field in ("v", "w", "a", "alpha"):
        np.testing.assert_array_equal(getattr(r0, field), 0.0, err_msg=field)
    np.testing.assert_allclose(r0.R, np.asarray(traj.R0), atol=1e-15)
    before = traj.evaluate(-5.0)  # held at the start before t = 0
    for field in Reference._fields:
        np.testing.assert_array_equal(getattr(before, field), getattr(r0, field), err_msg=field)
    # every field continuous through every switch of formula (jumps would be O(1), not O(eps))
    for ts in special_times(traj):
        for eps in (1e-7, 1e-9):
            a, b = traj.evaluate(ts - eps), traj.evaluate(ts + eps)
            for field in Reference._fields:
                np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-5, err_msg=f"{field} at {ts}")
    # smooth start: the speed grows like t^3 (rate ramp) or t^2 (minimum jerk), not like t (a
    # linear growth over the shortest ramp here would give a ratio of ~3e-4 at 1 ms)
    t_small = special_times(traj)[0] + 1e-3
    top_speed = max(np.linalg.norm(traj.evaluate(t).v) for t in sample_times(traj))
    assert np.linalg.norm(traj.evaluate(t_small).v) < 1e-5 * top_speed


@pytest.mark.parametrize("name", list(ALL))
def test_every_builtin_returns_a_proper_reference(name):
    traj = ALL[name]
    assert isinstance(traj, Trajectory)
    for t in sample_times(traj):
        r = traj.evaluate(t)
        assert isinstance(r, Reference)
        for field, shape in zip(Reference._fields, ((3,), (3, 3), (3,), (3,), (3,), (3,)), strict=True):
            assert getattr(r, field).shape == shape and getattr(r, field).dtype == np.float64
        np.testing.assert_allclose(r.R @ r.R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(r.R) == pytest.approx(1.0)


@pytest.mark.parametrize("name", list(ALL))
def test_builtins_behave_like_values(name):
    import copy
    import pickle

    traj = ALL[name]
    for other in (pickle.loads(pickle.dumps(traj)), copy.deepcopy(traj)):
        assert other == traj and hash(other) == hash(traj)
        np.testing.assert_array_equal(other.packed, traj.packed)
        for t in sample_times(traj):
            for x, y in zip(other.evaluate(t), traj.evaluate(t), strict=True):
                np.testing.assert_array_equal(x, y)
    with pytest.raises(AttributeError):
        traj.period = 1.0  # frozen


def _centre(traj, r):
    return r.p + r.R @ np.asarray(traj.centre_offset)


# ----------------------------------------------------------------------------------------
# Circle
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("traj", [CIRC, CIRC_FLAT], ids=["turning", "flat"])
def test_circle_geometry(traj):
    c0 = np.asarray(traj.path_centre)
    omega = 2 * np.pi / traj.period
    start = _centre(traj, traj.evaluate(0.0))
    th0 = traj.start_angle
    np.testing.assert_allclose(start, c0 + traj.radius * np.array([np.cos(th0), np.sin(th0), 0.0]), atol=1e-14)
    for t in np.linspace(0.0, traj.ramp_time + 2 * traj.period, 157):
        r = traj.evaluate(t)
        rel = _centre(traj, r) - c0
        assert np.hypot(rel[0], rel[1]) == pytest.approx(traj.radius, rel=1e-13)
        assert rel[2] == pytest.approx(0.0, abs=1e-14)
    t = traj.ramp_time + 0.3 * traj.period
    r = traj.evaluate(t)
    rel = _centre(traj, r) - c0
    vc = r.v + np.cross(r.w, r.R @ np.asarray(traj.centre_offset))  # the centre's velocity
    # counter-clockwise about +z at the cruise speed radius * omega, tangent to the circle
    assert np.cross(rel, vc)[2] == pytest.approx(traj.radius**2 * omega, rel=1e-12)
    assert np.dot(rel, vc) == pytest.approx(0.0, abs=1e-12)
    # periodic after the ramp, and the object's yaw advances by `turns` full turns per lap
    r2 = traj.evaluate(t + traj.period)
    np.testing.assert_allclose(_centre(traj, r2), _centre(traj, r), atol=1e-12)
    np.testing.assert_allclose(r2.R, Rotation.from_rotvec([0, 0, 2 * np.pi * traj.turns]).as_matrix() @ r.R, atol=1e-12)
    np.testing.assert_allclose(r.w, [0.0, 0.0, traj.turns * omega], atol=1e-15)


def test_circle_with_one_turn_per_lap_keeps_its_heading_to_the_travel_direction():
    traj = Circle(radius=2.0, period=30.0, turns=1.0, ramp_time=6.0, centre_offset=(0.0, 0.0, -0.5))
    for t in (2.0, 6.0, 17.0, 40.0):
        r = traj.evaluate(t)
        rel = _centre(traj, r) - np.asarray(traj.path_centre)
        radial_in_body = r.R.T @ (rel / np.linalg.norm(rel))
        np.testing.assert_allclose(radial_in_body, [1.0, 0.0, 0.0], atol=1e-12)


def test_circle_scaled():
    s = CIRC.scaled(0.5)
    assert s.radius == 0.5 * CIRC.radius and s.period == CIRC.period
    c0 = np.asarray(CIRC.path_centre)
    np.testing.assert_allclose(_centre(s, s.evaluate(7.0)) - c0, 0.5 * (_centre(CIRC, CIRC.evaluate(7.0)) - c0), atol=1e-14)


# ----------------------------------------------------------------------------------------
# PointToPoint
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("traj", [MOVE, MOVE_BIG], ids=["tilted", "big-angle"])
def test_point_to_point_rests_at_its_end_poses(traj):
    u = np.asarray(traj.axis) / np.linalg.norm(traj.axis)
    R0 = np.asarray(traj.R0)
    R_end = Rotation.from_rotvec(traj.angle * u).as_matrix() @ R0
    t_end = traj.start_time + traj.duration
    for t in (traj.start_time - 1.0, traj.start_time):
        r = traj.evaluate(t)
        np.testing.assert_allclose(_centre(traj, r), traj.start, atol=1e-15)
        np.testing.assert_array_equal(r.R, R0)
    for t in (t_end, t_end + 1e-9, t_end + 100.0):
        r = traj.evaluate(t)
        np.testing.assert_allclose(_centre(traj, r), traj.end, atol=1e-15)
        np.testing.assert_allclose(r.R, R_end, atol=1e-15)
        for field in ("v", "w", "a", "alpha"):
            np.testing.assert_array_equal(getattr(r, field), 0.0, err_msg=field)


@pytest.mark.parametrize("traj", [MOVE, MOVE_BIG], ids=["tilted", "big-angle"])
def test_point_to_point_is_a_minimum_jerk_straight_line_about_a_fixed_axis(traj):
    start, end = np.asarray(traj.start), np.asarray(traj.end)
    e = end - start
    u = np.asarray(traj.axis) / np.linalg.norm(traj.axis)
    R0 = np.asarray(traj.R0)
    t0, T = traj.start_time, traj.duration
    prev = -1.0
    for x in np.linspace(0.0, 1.0, 41):
        r = traj.evaluate(t0 + x * T)
        rel = _centre(traj, r) - start
        s_expected = 10 * x**3 - 15 * x**4 + 6 * x**5  # the minimum-jerk progress
        np.testing.assert_allclose(rel, s_expected * e, atol=1e-14)  # on the line, at the right place
        assert s_expected >= prev  # monotone progress
        prev = s_expected
        # the attitude is R0 turned about the fixed axis by s * angle
        np.testing.assert_allclose(r.R @ R0.T, Rotation.from_rotvec(s_expected * traj.angle * u).as_matrix(), atol=1e-14)
        w_dir = np.cross(r.w, u)
        np.testing.assert_allclose(w_dir, 0.0, atol=1e-15)  # w along the axis
    # the minimum-jerk peak speed 15/8 |e| / T, at mid-move
    r = traj.evaluate(t0 + 0.5 * T)
    vc = r.v + np.cross(r.w, r.R @ np.asarray(traj.centre_offset))
    np.testing.assert_allclose(vc, 1.875 * e / T, rtol=1e-13)
    np.testing.assert_allclose(r.w, 1.875 * traj.angle / T * u, rtol=1e-13)


def test_point_to_point_scaled():
    s = MOVE.scaled(0.5)
    np.testing.assert_allclose(np.asarray(s.end) - s.start, 0.5 * (np.asarray(MOVE.end) - MOVE.start), atol=1e-15)
    assert s.angle == 0.5 * MOVE.angle and s.duration == MOVE.duration


# ----------------------------------------------------------------------------------------
# Validation
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "cls, kwargs, field",
    [
        (Circle, {"radius": 0.0}, "radius"),
        (Circle, {"radius": float("nan")}, "radius"),
        (Circle, {"period": -1.0}, "period"),
        (Circle, {"ramp_time": -0.1}, "ramp_time"),
        (Circle, {"ramp_time": float("inf")}, "ramp_time"),
        (Circle, {"turns": float("inf")}, "turns"),
        (Circle, {"start_angle": float("nan")}, "start_angle"),
        (Circle, {"path_centre": (0.0, 1.0)}, "path_centre"),
        (Circle, {"path_centre": (0.0, 1.0, float("nan"))}, "path_centre"),
        (Circle, {"centre_offset": "abc"}, "centre_offset"),
        (Circle, {"R0": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0))}, "R0"),
        (PointToPoint, {"duration": 0.0}, "duration"),
        (PointToPoint, {"duration": float("inf")}, "duration"),
        (PointToPoint, {"start_time": -1.0}, "start_time"),
        (PointToPoint, {"start": (0.0, 0.0)}, "start"),
        (PointToPoint, {"end": (0.0, float("inf"), 0.0)}, "end"),
        (PointToPoint, {"axis": (0.0, 0.0, 0.0)}, "axis"),
        (PointToPoint, {"axis": (0.0, 0.0)}, "axis"),
        (PointToPoint, {"angle": float("nan")}, "angle"),
        (PointToPoint, {"centre_offset": (0.0,)}, "centre_offset"),
        (PointToPoint, {"R0": ((2.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))}, "R0"),
        (Lemniscate, {"path_centre": (0.0, float("nan"), 0.0)}, "path_centre"),
    ],
)
def test_validation_errors_of_every_builtin_name_the_class_and_field(cls, kwargs, field):
    with pytest.raises(TrajectoryError, match=rf"{cls.__name__}\.{field}\b"):
        cls(**kwargs)
    assert issubclass(TrajectoryError, ValueError)
