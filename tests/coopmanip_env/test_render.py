"""Renderer (coopmanip_env.render): frame format, determinism, robustness, lifetime."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from coopmanip_env.compiled.rotations import quat_to_rot
from coopmanip_env.render import Renderer
from coopmanip_env.trajectory import Lemniscate

SIDE = 1.0
TRAJ = Lemniscate(period=40.0, ramp_time=0.0)
CO = np.asarray(TRAJ.centre_offset)


def _path(K=120):
    out = []
    for t in np.linspace(0.0, TRAJ.period, K):
        r = TRAJ.evaluate(t)
        out.append(r.p + r.R @ CO)
    return np.array(out)


PATH = _path()


def _grasps(N):
    """N grasp points on the side faces' centres (P coordinates), cycling through the four."""
    faces = np.array([[0.5, 0.0, -0.5], [0.0, 0.5, -0.5], [-0.5, 0.0, -0.5], [0.0, -0.5, -0.5]])
    return np.array([faces[i % 4] + [0.0, 0.0, 0.2 * (i // 4)] for i in range(N)])


def _state(t, N, seed=0):
    r = TRAJ.evaluate(t)
    rng = np.random.default_rng(seed)
    delivered = np.zeros((N, 6))
    delivered[:, 0:3] = rng.uniform(-0.6, 0.6, (N, 3))
    delivered[:, 3:6] = rng.uniform(-0.2, 0.2, (N, 3))
    return r.p, r.R, delivered, r.p + r.R @ CO


@pytest.fixture(scope="module")
def rend4():
    rend = Renderer(SIDE, CO, _grasps(4), PATH)
    yield rend
    rend.close()


@pytest.mark.parametrize("N", [1, 4, 6])
def test_frame_shape_and_dtype(N):
    rend = Renderer(SIDE, CO, _grasps(N), PATH, width=320, height=240)
    try:
        p, R, d, ref = _state(3.0, N)
        frame = rend.draw(3.0, p, R, d, ref)
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
        assert frame.std() > 10  # not a blank image
        out = rend.render(3.0, p, R, d, ref)
        np.testing.assert_array_equal(out, frame)
    finally:
        rend.close()


def test_odd_frame_size_is_exact():
    rend = Renderer(SIDE, CO, _grasps(2), PATH, width=333, height=211, dpi=77)
    p, R, d, ref = _state(1.0, 2)
    assert rend.draw(1.0, p, R, d, ref).shape == (211, 333, 3)
    rend.close()


def test_default_size_and_identical_calls_give_identical_bytes(rend4):
    p, R, d, ref = _state(5.0, 4)
    a = rend4.draw(5.0, p, R, d, ref)
    assert a.shape == (480, 640, 3)
    b = rend4.draw(5.0, p.copy(), R.copy(), d.copy(), ref.copy())
    assert a.tobytes() == b.tobytes()
    # a frame in between does not leave traces (the background is restored every frame)
    rend4.draw(9.0, *_state(9.0, 4, seed=3))
    assert rend4.draw(5.0, p, R, d, ref).tobytes() == a.tobytes()
    # and a fresh renderer draws the same bytes
    other = Renderer(SIDE, CO, _grasps(4), PATH)
    assert other.draw(5.0, p, R, d, ref).tobytes() == a.tobytes()
    other.close()


def test_different_poses_forces_and_times_give_different_frames(rend4):
    p, R, d, ref = _state(5.0, 4)
    base = rend4.draw(5.0, p, R, d, ref)
    moved = rend4.draw(5.0, p + [0.3, 0.0, 0.0], R, d, ref)
    turned = rend4.draw(5.0, p, quat_to_rot(np.array([np.cos(0.3), 0.0, 0.0, np.sin(0.3)])) @ R, d, ref)
    pushed = rend4.draw(5.0, p, R, 2.0 * d, ref)
    later = rend4.draw(6.0, p, R, d, ref)
    frames = [base, moved, turned, pushed, later]
    for i in range(len(frames)):
        for j in range(i + 1, len(frames)):
            assert not np.array_equal(frames[i], frames[j]), (i, j)


def test_without_reference_marker(rend4):
    p, R, d, ref = _state(2.0, 4)
    with_ref = rend4.draw(2.0, p, R, d, ref)
    without = rend4.draw(2.0, p, R, d, None)
    assert without.shape == (480, 640, 3)
    assert not np.array_equal(with_ref, without)


def test_non_finite_state_and_huge_force_do_not_raise(rend4):
    p, R, d, ref = _state(2.0, 4)
    nan_frame = rend4.draw(2.0, np.full(3, np.nan), R, d, ref)
    assert nan_frame.shape == (480, 640, 3)
    huge = d.copy()
    huge[0, 0:3] = [1e9, 0.0, 0.0]
    assert rend4.draw(2.0, p, R, huge, ref).shape == (480, 640, 3)
    zero = rend4.draw(2.0, p, R, np.zeros((4, 6)), ref)
    assert zero.shape == (480, 640, 3)


def test_bad_inputs_raise_value_error(rend4):
    p, R, d, ref = _state(2.0, 4)
    with pytest.raises(ValueError, match="delivered"):
        rend4.draw(0.0, p, R, d[:3])
    with pytest.raises(ValueError, match="R"):
        rend4.draw(0.0, p, R[:2], d)
    with pytest.raises(ValueError, match="p_ref_centre"):
        rend4.draw(0.0, p, R, d, ref[:2])
    with pytest.raises(ValueError, match="render_mode"):
        Renderer(SIDE, CO, _grasps(4), PATH, render_mode="ansi")
    with pytest.raises(ValueError, match="grasp_points"):
        Renderer(SIDE, CO, np.zeros((0, 3)), PATH)
    with pytest.raises(ValueError, match="ref_path"):
        Renderer(SIDE, CO, _grasps(4), PATH[:, :2])
    with pytest.raises(ValueError, match="side"):
        Renderer(0.0, CO, _grasps(4), PATH)


def test_close_twice_is_safe_and_draw_after_close_rebuilds():
    rend = Renderer(SIDE, CO, _grasps(4), PATH, width=200, height=150)
    rend.close()  # before any figure exists
    p, R, d, ref = _state(1.0, 4)
    a = rend.draw(1.0, p, R, d, ref)
    rend.close()
    rend.close()
    assert rend.draw(1.0, p, R, d, ref).tobytes() == a.tobytes()
    rend.close()


def test_pickle_drops_the_figure():
    rend = Renderer(SIDE, CO, _grasps(4), PATH, width=200, height=150)
    p, R, d, ref = _state(1.0, 4)
    a = rend.draw(1.0, p, R, d, ref)
    clone = pickle.loads(pickle.dumps(rend))
    assert clone._fig is None and clone._ax is None
    assert len(pickle.dumps(rend)) < 100_000  # no figure inside
    assert clone.draw(1.0, p, R, d, ref).tobytes() == a.tobytes()
    rend.close()
    clone.close()


def test_human_mode_headless_returns_none():
    pytest.importorskip("matplotlib.pyplot")
    import matplotlib

    if matplotlib.get_backend().lower() != "agg":
        pytest.skip("a GUI backend is active; the window test is for headless runs")
    with pytest.raises(ValueError, match="pause"):
        Renderer(SIDE, CO, _grasps(4), PATH, render_mode="human", pause=0.0)
    rend = Renderer(SIDE, CO, _grasps(4), PATH, width=200, height=150, render_mode="human")
    p, R, d, ref = _state(1.0, 4)
    assert rend.render(1.0, p, R, d, ref) is None
    assert rend.render(1.1, p, R, d, ref) is None
    assert rend.draw(1.1, p, R, d, ref).shape == (150, 200, 3)
    rend.close()
    rend.close()
