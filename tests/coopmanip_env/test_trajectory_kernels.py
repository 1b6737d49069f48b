"""Compiled trajectory kernels (coopmanip_env.compiled.trajectories) and their packing
(coopmanip_env.trajectory.pack_trajectory): derivatives of every kind, the table path included,
against differences of p and R; the kernels against the readable Python closed forms; the table
exact at the control instants; errors of pack_trajectory naming the class, time and field."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_trajectory import ALL, assert_derivatives_match_differences, sample_times

from coopmanip_env.compiled import plant
from coopmanip_env.compiled.trajectories import (
    KIND_CIRCLE,
    KIND_LEMNISCATE,
    KIND_POINT_TO_POINT,
    KIND_TABLE,
    LAYOUTS,
    REF_DIM,
    REFERENCE,
    TABLE,
    lemniscate_eval,
    reference_eval,
)
from coopmanip_env.scenario import make_scenario
from coopmanip_env.trajectory import (
    Circle,
    Lemniscate,
    PointToPoint,
    Reference,
    TrajectoryError,
    pack_trajectory,
    packed_reference,
)

KINDS = {Lemniscate: KIND_LEMNISCATE, Circle: KIND_CIRCLE, PointToPoint: KIND_POINT_TO_POINT}


def unpack(ref: np.ndarray) -> Reference:
    return Reference(*(REFERENCE.view(ref, name) for name in Reference._fields))


def kernel_at(traj_vec: np.ndarray):
    """t -> the kernel's reference of a closed-form kind (k is not read)."""
    return lambda t: unpack(reference_eval(0, t, traj_vec))


class Helix:
    """A user's plain-Python trajectory with hand-derived derivatives: p on a rising helix,
    R(t) = Rz(om t) Ry(be t), so w = om z + be Rz(om t) y and alpha = om be z x (Rz(om t) y)."""

    r, om, climb, be = 0.7, 0.9, 0.2, 0.4

    def evaluate(self, t):
        r, om, c, be = self.r, self.om, self.climb, self.be
        ct, st = np.cos(om * t), np.sin(om * t)
        Rz = np.array([[ct, -st, 0.0], [st, ct, 0.0], [0.0, 0.0, 1.0]])
        R = Rz @ Rotation.from_rotvec([0.0, be * t, 0.0]).as_matrix()
        y_rot = Rz @ np.array([0.0, 1.0, 0.0])
        z = np.array([0.0, 0.0, 1.0])
        return Reference(
            np.array([r * ct, r * st, c * t]), R, np.array([-r * om * st, r * om * ct, c]), om * z + be * y_rot,
            np.array([-r * om**2 * ct, -r * om**2 * st, 0.0]), om * be * np.cross(z, y_rot),
        )


class Recorder:
    """Records the times it is evaluated at."""

    def __init__(self):
        self.times = []

    def evaluate(self, t):
        self.times.append(t)
        return Reference(np.array([t, 0.0, 0.0]), np.eye(3), np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3))


class CompiledLemniscate:
    """A user's own compiled kernel: a trajectory whose evaluate is a compiled function."""

    def __init__(self, lem: Lemniscate):
        self.params = lem.packed

    def evaluate(self, t):
        return Reference(*lemniscate_eval(t, self.params))


# ----------------------------------------------------------------------------------------
# Layouts and packing
# ----------------------------------------------------------------------------------------
def test_reference_packing_is_the_plants():
    """The packing the plant documents: p (3), R (9, row-major), v, w, a, alpha (3 each)."""
    assert REF_DIM == plant.REF_DIM == 24
    ref = np.arange(REF_DIM, dtype=float)
    documented = {"p": ref[0:3], "R": ref[3:12].reshape(3, 3), "v": ref[12:15], "w": ref[15:18], "a": ref[18:21],
                  "alpha": ref[21:24]}
    assert REFERENCE.names == list(Reference._fields) == list(documented)
    for name, want in documented.items():
        np.testing.assert_array_equal(REFERENCE.view(ref, name), want, err_msg=name)


@pytest.mark.parametrize("name", list(ALL))
def test_builtins_pack_to_their_closed_form(name):
    traj = ALL[name]
    kind = KINDS[type(traj)]
    assert traj.KIND == kind
    for n_steps in (0, 10, 100_000):  # no table: the length does not depend on the horizon
        vec = pack_trajectory(traj, 0.01, n_steps)
        assert vec.dtype == np.float64 and vec.ndim == 1
        assert vec.shape == (1 + LAYOUTS[kind].size(),)
        assert vec[0] == kind
        np.testing.assert_array_equal(vec[1:], traj.packed)


def test_table_layout():
    dt, n = 0.02, 7
    vec = pack_trajectory(Helix(), dt, n)
    params = vec[1:]
    assert vec[0] == KIND_TABLE and vec.shape == (1 + TABLE.size(n + 1),)
    assert TABLE.view(params, "n_rows")[0] == n + 1 and TABLE.view(params, "dt")[0] == dt
    for k in range(n + 1):
        np.testing.assert_array_equal(TABLE.view(params, "row", agent=k), packed_reference(Helix(), k * dt))


def test_subclasses_of_builtins_are_tabulated():
    class Shifted(Lemniscate):
        def evaluate(self, t):
            r = super().evaluate(t)
            return r._replace(p=r.p + 1.0)

    vec = pack_trajectory(Shifted(), 0.1, 3)
    assert vec[0] == KIND_TABLE
    np.testing.assert_array_equal(unpack(reference_eval(2, 0.2, vec)).p, Shifted().evaluate(2 * 0.1).p)


# ----------------------------------------------------------------------------------------
# Kernels: first principles and agreement with the Python closed forms
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(ALL))
def test_kernel_derivatives_match_differences(name):
    traj = ALL[name]
    at = kernel_at(pack_trajectory(traj, 0.01, 0))
    for t in sample_times(traj):
        assert_derivatives_match_differences(at, t, name)


@pytest.mark.parametrize("name", list(ALL))
def test_kernel_agrees_with_python_evaluate(name):
    traj = ALL[name]
    vec = pack_trajectory(traj, 0.01, 0)
    times = sorted(set(sample_times(traj)) | {-3.0, 0.0, 1e-9} | set(np.linspace(0.0, 300.0, 101)))
    for t in times:
        got = reference_eval(0, t, vec)
        want = np.concatenate([np.ravel(x) for x in traj.evaluate(t)])
        scale = max(1.0, float(np.abs(want).max()))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * scale, err_msg=f"{name} at t={t}")


def test_starts_at_rest_in_the_kernel():
    for name, traj in ALL.items():
        r = unpack(reference_eval(0, 0.0, pack_trajectory(traj, 0.01, 0)))
        for field in ("v", "w", "a", "alpha"):
            np.testing.assert_array_equal(getattr(r, field), 0.0, err_msg=f"{name}: {field}")


def test_point_to_point_endpoints_exact_in_the_kernel():
    for traj in (ALL["move"], ALL["move-big"]):
        vec = pack_trajectory(traj, 0.01, 0)
        co = np.asarray(traj.centre_offset)
        u = np.asarray(traj.axis) / np.linalg.norm(traj.axis)
        before = unpack(reference_eval(0, traj.start_time, vec))
        after = unpack(reference_eval(0, traj.start_time + traj.duration, vec))
        np.testing.assert_array_equal(before.R, np.asarray(traj.R0))
        np.testing.assert_allclose(before.p + before.R @ co, traj.start, atol=1e-15)
        np.testing.assert_allclose(after.p + after.R @ co, traj.end, atol=1e-15)
        np.testing.assert_allclose(after.R, Rotation.from_rotvec(traj.angle * u).as_matrix() @ np.asarray(traj.R0), atol=1e-15)
        for field in ("v", "w", "a", "alpha"):
            np.testing.assert_array_equal(getattr(after, field), 0.0, err_msg=field)


def test_lemniscate_kind_is_the_lemniscate_kernel_bit_for_bit():
    for traj in (make_scenario("paper-1").trajectory, ALL["lemniscate"]):
        vec = pack_trajectory(traj, 0.01, 26000)
        for k in range(0, 26001, 97):
            t = k * 0.01
            want = np.concatenate([np.ravel(x) for x in lemniscate_eval(t, traj.packed)])
            np.testing.assert_array_equal(reference_eval(k, t, vec), want, err_msg=f"t={t}")


# ----------------------------------------------------------------------------------------
# The table path
# ----------------------------------------------------------------------------------------
def test_table_path_derivatives_match_differences():
    """Central differences over neighbouring rows of a fine table (spacing dt)."""
    dt, n = 1e-3, 400
    vec = pack_trajectory(Helix(), dt, n)

    def row(k: int):
        return unpack(reference_eval(k, k * dt, vec))

    for k in (1, 57, 200, n - 1):
        r, rp, rm = row(k), row(k + 1), row(k - 1)
        np.testing.assert_allclose(r.v, (rp.p - rm.p) / (2 * dt), atol=1e-6)
        S = (rp.R - rm.R) / (2 * dt) @ r.R.T
        np.testing.assert_allclose(S + S.T, 0.0, atol=1e-6)
        np.testing.assert_allclose(r.w, [S[2, 1], S[0, 2], S[1, 0]], atol=1e-6)
        np.testing.assert_allclose(r.a, (rp.v - rm.v) / (2 * dt), atol=1e-6)
        np.testing.assert_allclose(r.a, (rp.p - 2 * r.p + rm.p) / dt**2, atol=1e-5)
        np.testing.assert_allclose(r.alpha, (rp.w - rm.w) / (2 * dt), atol=1e-6)


def test_table_rows_are_exact_at_the_environments_control_instants():
    dt, n = 0.01, 300
    rec = Recorder()
    vec = pack_trajectory(rec, dt, n)
    # evaluated exactly at the environment's clock: reset at 0.0, step k reaches (k + 1) * dt
    assert rec.times == [0.0] + [(k + 1) * dt for k in range(n)]
    for k, t in enumerate(rec.times):
        want = packed_reference(Recorder(), t)
        np.testing.assert_array_equal(reference_eval(k, t, vec), want)
        np.testing.assert_array_equal(reference_eval(k, -123.0, vec), want)  # the table reads k, not t


def test_table_of_a_compiled_user_kernel_is_the_closed_form_bit_for_bit():
    lem = make_scenario("paper-1").trajectory
    dt, n = 0.01, 2000
    table = pack_trajectory(CompiledLemniscate(lem), dt, n)
    closed = pack_trajectory(lem, dt, n)
    assert table[0] == KIND_TABLE and closed[0] == KIND_LEMNISCATE
    for k in range(n + 1):
        t = k * dt
        np.testing.assert_array_equal(reference_eval(k, t, table), reference_eval(k, t, closed), err_msg=f"k={k}")


def test_beyond_the_table_and_unknown_kinds_write_nan():
    vec = pack_trajectory(Helix(), 0.1, 5)
    for k in (-1, 6, 10**6):
        assert np.all(np.isnan(reference_eval(k, k * 0.1, vec)))
    assert np.all(np.isfinite(reference_eval(5, 0.5, vec)))
    for bad in (np.zeros(30), np.concatenate([[99.0], ALL["circle"].packed]), np.concatenate([[-1.0], np.zeros(20)])):
        assert np.all(np.isnan(reference_eval(0, 1.0, bad)))


# ----------------------------------------------------------------------------------------
# pack_trajectory errors
# ----------------------------------------------------------------------------------------
class _Bad:
    """evaluate(t) returns a wrong field from t >= t_bad on."""

    def __init__(self, field, value, t_bad=0.05):
        self.field, self.value, self.t_bad = field, value, t_bad

    def evaluate(self, t):
        ref = Helix().evaluate(t)
        return ref._replace(**{self.field: self.value}) if t >= self.t_bad else ref


@pytest.mark.parametrize(
    "field, value, why",
    [
        ("R", np.eye(3).ravel(), r"shape \(9,\), expected \(3, 3\)"),
        ("p", np.zeros(4), r"shape \(4,\)"),
        ("v", np.array([0.0, np.nan, 0.0]), "non-finite v"),
        ("alpha", np.array([np.inf, 0.0, 0.0]), "non-finite alpha"),
        ("w", "abc", "w that is not a real array"),
    ],
)
def test_bad_evaluate_results_name_the_class_time_and_field(field, value, why):
    with pytest.raises(TrajectoryError, match=rf"_Bad\.evaluate\(0\.05\) returned .*{why}"):
        pack_trajectory(_Bad(field, value), 0.01, 100)


def test_other_bad_inputs_of_pack_trajectory():
    class Short:
        def evaluate(self, t):
            return (np.zeros(3), np.eye(3))

    class NotATuple:
        def evaluate(self, t):
            return 3.0

    with pytest.raises(TrajectoryError, match=r"Short\.evaluate\(0\.0\) returned 2 fields"):
        pack_trajectory(Short(), 0.01, 3)
    with pytest.raises(TrajectoryError, match=r"NotATuple\.evaluate\(0\.0\) returned float"):
        pack_trajectory(NotATuple(), 0.01, 3)
    for obj in (object(), Helix, None):
        with pytest.raises(TrajectoryError, match="evaluate"):
            pack_trajectory(obj, 0.01, 3)
    for dt in (0.0, -0.01, float("nan"), float("inf"), "0.01", True):
        with pytest.raises(TrajectoryError, match="dt"):
            pack_trajectory(Helix(), dt, 3)
    for n_steps in (-1, 2.5, True, "3"):
        with pytest.raises(TrajectoryError, match="n_steps"):
            pack_trajectory(ALL["circle"], 0.01, n_steps)
    assert issubclass(TrajectoryError, ValueError)


# ----------------------------------------------------------------------------------------
# The kernels as plain Python (range-checked views) give the compiled results
# ----------------------------------------------------------------------------------------
_PLAIN = r"""
import json, numpy as np
from coopmanip_env.compiled.trajectories import reference_eval
vecs = json.loads(input())
print(json.dumps([[reference_eval(k, t, np.array(v)).tolist() for k, t in cases] for v, cases in vecs]))
"""


def test_kernels_in_plain_python_give_the_compiled_results():
    cases = [(k, k * 0.25) for k in range(0, 41, 3)]
    vecs = [pack_trajectory(traj, 0.25, 40) for traj in ALL.values()] + [pack_trajectory(Helix(), 0.25, 40)]
    payload = json.dumps([[v.tolist(), cases] for v in vecs])
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", _PLAIN], input=payload, env=env, check=True, capture_output=True,
                         text=True, timeout=600)
    plain = json.loads(out.stdout)
    for v, rows in zip(vecs, plain, strict=True):
        for (k, t), row in zip(cases, rows, strict=True):
            np.testing.assert_allclose(row, reference_eval(k, t, v), rtol=0, atol=1e-13, err_msg=f"kind {v[0]} k={k}")
