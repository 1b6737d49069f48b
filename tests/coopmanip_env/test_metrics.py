"""Metrics of docs/mathematics.md#74-metrics (coopmanip_env.metrics) against hand computations."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip_env.metrics import INFO_KEYS, MetricsRecorder, compute_metrics

DT = 0.01
T_END = 10.0


def _run(N=4, T=1000, dt=DT, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(T) * dt
    pe = rng.uniform(0.0, 2e-3, T)
    oe = rng.uniform(0.0, 1e-3, T)
    delivered = rng.normal(size=(T, N, 6))
    commanded = delivered + rng.normal(scale=0.1, size=(T, N, 6))
    return t, pe, oe, delivered, commanded


def _infos(k, t, pe, oe, delivered, commanded, names):
    infos = {}
    for i, name in enumerate(names):
        infos[name] = {
            "t": t[k],
            "position_error": pe[k],
            "orientation_error": oe[k],
            "delivered": delivered[k, i].copy(),
            "commanded": commanded[k, i].copy(),
            "produced": commanded[k, i].copy(),
            "dead_zone": np.zeros(6),
        }
    return infos


def test_constant_force_fuel_is_force_squared_times_duration():
    T = round(T_END / DT)
    t = np.arange(T) * DT
    d = np.zeros((T, 4, 6))
    d[:, 0, 0] = 2.0  # agent 1: 2 N along x for 10 s -> 4 N^2 * 10 s = 40 N^2 s
    d[:, 1, 5] = 3.0  # agent 2: 3 N m about z for 10 s -> 90 N^2 m^2 s
    m = compute_metrics(t, np.zeros(T), np.zeros(T), d, DT)
    assert m["fuel_force"] == pytest.approx(40.0, rel=1e-12)
    assert m["fuel_force_per_agent"] == pytest.approx([40.0, 0.0, 0.0, 0.0], abs=1e-12)
    assert m["fuel_torque"] == pytest.approx(90.0, rel=1e-12)
    assert m["fuel_torque_per_agent"] == pytest.approx([0.0, 90.0, 0.0, 0.0], abs=1e-12)
    assert m["duration"] == pytest.approx(10.0)
    assert m["n_samples"] == T and m["n_agents"] == 4


def test_fuel_uses_the_norm_of_the_force_vector_per_agent():
    T = 100
    t = np.arange(T) * DT
    d = np.zeros((T, 2, 6))
    d[:, 0, 0:3] = [1.0, 2.0, 2.0]  # |f|^2 = 9
    d[:, 1, 0:3] = [0.0, 0.0, -1.0]  # |f|^2 = 1
    d[:, 1, 3:6] = [1.0, 1.0, 1.0]  # |t|^2 = 3
    m = compute_metrics(t, np.zeros(T), np.zeros(T), d, DT)
    assert m["fuel_force_per_agent"] == pytest.approx([9.0, 1.0])
    assert m["fuel_force"] == pytest.approx(10.0)
    assert m["fuel_torque_per_agent"] == pytest.approx([0.0, 3.0])


def test_left_riemann_sum_is_exact_for_piecewise_constant_wrench():
    # a force that changes at every step: the integral of the zero-order hold is sum f_k^2 dt
    T = 7
    dt = 0.5
    t = np.arange(T) * dt
    f = np.arange(1.0, T + 1.0)
    d = np.zeros((T, 1, 6))
    d[:, 0, 1] = f
    m = compute_metrics(t, np.zeros(T), np.zeros(T), d, dt)
    assert m["fuel_force"] == pytest.approx(float(np.sum(f**2)) * dt)


def test_error_means_and_units():
    T = 5
    t = np.arange(T) * DT
    pe = np.array([1.0, 2.0, 3.0, 4.0, 5.0]) * 1e-3  # m
    oe = np.array([0.5, 0.5, 1.0, 1.0, 2.0]) * 1e-3
    m = compute_metrics(t, pe, oe, np.zeros((T, 3, 6)), DT)
    assert m["position_error_mm"] == pytest.approx(3.0)
    assert m["max_position_error_mm"] == pytest.approx(5.0)
    assert m["orientation_error"] == pytest.approx(1.0e-3)
    assert m["orientation_error_1e3"] == pytest.approx(1.0)
    assert m["fuel_force"] == 0.0 and m["fuel_torque"] == 0.0


def test_t_start_excludes_the_transient():
    T = 1000
    t = np.arange(T) * DT
    pe = np.where(t < 5.0, 1.0, 1e-3)
    d = np.zeros((T, 2, 6))
    d[:, 0, 0] = np.where(t < 5.0, 100.0, 2.0)
    m = compute_metrics(t, pe, np.zeros(T), d, DT, t_start=5.0)
    assert m["n_samples"] == 500
    assert m["duration"] == pytest.approx(5.0)
    assert m["fuel_force"] == pytest.approx(4.0 * 5.0)
    assert m["position_error_mm"] == pytest.approx(1.0)
    assert m["max_position_error_mm"] == pytest.approx(1.0)
    # round-off in t = k * dt does not drop the first kept sample
    t_noisy = t.copy()
    t_noisy[500] = 5.0 - 1e-13
    assert compute_metrics(t_noisy, pe, np.zeros(T), d, DT, t_start=5.0)["n_samples"] == 500
    whole = compute_metrics(t, pe, np.zeros(T), d, DT)
    assert whole["fuel_force"] == pytest.approx(1e4 * 5.0 + 4.0 * 5.0)
    assert whole == compute_metrics(t, pe, np.zeros(T), d, DT, t_start=0.0)


def test_bad_inputs_raise_value_error():
    t, pe, oe, d, _ = _run(T=20)
    with pytest.raises(ValueError, match="t must"):
        compute_metrics(t[:, None], pe, oe, d, DT)
    with pytest.raises(ValueError, match="position_error"):
        compute_metrics(t, pe[:-1], oe, d, DT)
    with pytest.raises(ValueError, match="orientation_error"):
        compute_metrics(t, pe, oe[:, None], d, DT)
    with pytest.raises(ValueError, match="delivered"):
        compute_metrics(t, pe, oe, d[:, :, :3], DT)
    with pytest.raises(ValueError, match="delivered"):
        compute_metrics(t, pe, oe, d[:-1], DT)
    with pytest.raises(ValueError, match="delivered"):
        compute_metrics(t, pe, oe, d[:, 0], DT)
    for bad_dt in (0.0, -0.01, np.nan, "x"):
        with pytest.raises(ValueError, match="dt"):
            compute_metrics(t, pe, oe, d, bad_dt)
    with pytest.raises(ValueError, match="spaced"):
        compute_metrics(t, pe, oe, d, 2 * DT)  # every other step recorded with the wrong dt
    with pytest.raises(ValueError, match="t_start"):
        compute_metrics(t, pe, oe, d, DT, t_start=100.0)
    with pytest.raises(ValueError, match="empty"):
        compute_metrics(np.empty(0), np.empty(0), np.empty(0), np.empty((0, 4, 6)), DT)


def test_diverged_run_gives_non_finite_metrics_without_raising():
    t, pe, oe, d, _ = _run(T=20)
    pe[-1] = np.inf
    d[-1, 0, 0] = np.nan
    m = compute_metrics(t, pe, oe, d, DT)
    assert np.isinf(m["position_error_mm"])
    assert np.isnan(m["fuel_force"])


def test_recorder_through_infos_equals_array_path():
    N, T = 4, 300
    t, pe, oe, d, c = _run(N=N, T=T)
    names = [f"agent_{i}" for i in range(N)]
    rec_i = MetricsRecorder(DT, capacity=16)  # forces several growths
    rec_a = MetricsRecorder(DT)
    for k in range(T):
        rec_i.record(_infos(k, t, pe, oe, d, c, names))
        rec_a.record_arrays(t[k], pe[k], oe[k], d[k], c[k])
    assert len(rec_i) == len(rec_a) == T
    assert rec_i.agents == tuple(names) and rec_i.n_agents == N
    arr_i, arr_a = rec_i.as_arrays(), rec_a.as_arrays()
    assert set(arr_i) == {"t", "position_error", "orientation_error", "delivered", "commanded"}
    for key in arr_i:
        np.testing.assert_array_equal(arr_i[key], arr_a[key])
    np.testing.assert_array_equal(arr_i["delivered"], d)
    np.testing.assert_array_equal(arr_i["commanded"], c)
    direct = compute_metrics(t, pe, oe, d, DT, t_start=1.0)
    assert rec_i.metrics(t_start=1.0) == direct
    assert rec_a.metrics(t_start=1.0) == direct
    assert rec_i.metrics() == compute_metrics(t, pe, oe, d, DT)


def test_recorder_agent_order_is_the_dict_order():
    rec = MetricsRecorder(DT)
    infos = {}
    for i, name in enumerate(["b", "a"]):
        infos[name] = {k: 0.0 for k in ("t", "position_error", "orientation_error")}
        infos[name].update({k: np.full(6, float(i + 1)) for k in ("delivered", "commanded", "produced", "dead_zone")})
    rec.record(infos)
    arr = rec.as_arrays()
    np.testing.assert_array_equal(arr["delivered"][0, :, 0], [1.0, 2.0])
    assert rec.agents == ("b", "a")
    with pytest.raises(ValueError, match="differ"):
        rec.record({"a": infos["a"], "b": infos["b"]})


def test_recorder_commanded_is_nan_when_not_given_and_arrays_are_copies():
    rec = MetricsRecorder(DT, capacity=2)
    for k in range(5):
        rec.record_arrays(k * DT, 0.0, 0.0, np.ones((2, 6)), None if k % 2 else np.zeros((2, 6)))
    arr = rec.as_arrays()
    assert np.all(np.isnan(arr["commanded"][1::2])) and np.all(arr["commanded"][0::2] == 0.0)
    arr["delivered"][:] = 7.0
    assert np.all(rec.as_arrays()["delivered"] == 1.0)
    assert rec.metrics()["fuel_force"] == pytest.approx(5 * 2 * 3.0 * DT)
    rec.clear()
    assert len(rec) == 0 and rec.n_agents is None


def test_recorder_bad_inputs_raise_value_error():
    with pytest.raises(ValueError, match="dt"):
        MetricsRecorder(0.0)
    rec = MetricsRecorder(DT)
    with pytest.raises(ValueError, match="empty"):
        rec.metrics()
    assert rec.as_arrays()["t"].shape == (0,)
    with pytest.raises(ValueError, match=r"\(N, 6\)"):
        rec.record_arrays(0.0, 0.0, 0.0, np.zeros(6))
    rec.record_arrays(0.0, 0.0, 0.0, np.zeros((4, 6)))
    with pytest.raises(ValueError, match="delivered"):
        rec.record_arrays(DT, 0.0, 0.0, np.zeros((3, 6)))
    with pytest.raises(ValueError, match="commanded"):
        rec.record_arrays(DT, 0.0, 0.0, np.zeros((4, 6)), np.zeros((4, 3)))
    assert len(rec) == 1  # a rejected record leaves no row
    with pytest.raises(ValueError, match="infos"):
        rec.record({})
    t, pe, oe, d, c = _run(N=4, T=3)
    names = [f"agent_{i}" for i in range(4)]
    with pytest.raises(ValueError, match="3 agents"):
        rec.record(_infos(1, t, pe, oe, d[:, :3], c[:, :3], names[:3]))
    bad = _infos(1, t, pe, oe, d, c, names)
    del bad["agent_2"]["delivered"]
    with pytest.raises(ValueError, match="delivered"):
        rec.record(bad)
    reset_like = {name: {} for name in names}
    with pytest.raises(ValueError, match="reset"):
        rec.record(reset_like)
    bad = _infos(1, t, pe, oe, d, c, names)
    bad["agent_0"]["commanded"] = np.zeros(5)
    with pytest.raises(ValueError, match=r"\(6,\)"):
        rec.record(bad)
    assert len(rec) == 1
    assert set(INFO_KEYS) == set(_infos(0, t, pe, oe, d, c, names)["agent_0"])


def test_record_arrays_grows_past_its_capacity():
    # speed is measured in benchmarks/, not asserted here; this checks the growth path is lossless
    d = np.random.default_rng(1).normal(size=(4, 6))
    rec = MetricsRecorder(DT, capacity=4)
    for k in range(1, 11):
        rec.record_arrays(k * DT, 1e-3 * k, 1e-3, d * k, d)
    arr = rec.as_arrays()
    assert len(rec) == 10
    np.testing.assert_array_equal(arr["delivered"][9], d * 10)
    np.testing.assert_allclose(arr["position_error"], 1e-3 * np.arange(1, 11))
