"""Measurements and the observation layout (coopmanip_env.observation, plant.sense).

Noise statistics are checked on the body at rest (zero input), so the true state is constant
and the measurement error is the noise itself; the attitude error is read with scipy's
``Rotation.as_rotvec`` (independent of the code under test).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coopmanip_env import OBS, OBS_DIM, coopmanip_v0
from coopmanip_env.observation import ObservationLayout

EXPECTED_FIELDS = [("t", 1), ("p", 3), ("R", 9), ("v", 3), ("w", 3), ("p_ref", 3), ("R_ref", 9), ("v_ref", 3),
                   ("w_ref", 3), ("a_ref", 3), ("alpha_ref", 3), ("u", 6)]


def _R_true(x):
    return Rotation.from_quat(x[3:7], scalar_first=True).as_matrix()


# ----------------------------------------------------------------------------------------
# layout
# ----------------------------------------------------------------------------------------
def test_obs_slices_cover_the_vector_exactly_once():
    assert isinstance(OBS, ObservationLayout)
    covered = np.zeros(OBS_DIM, dtype=int)
    for sl in OBS.slices.values():
        assert sl.step in (None, 1)
        covered[sl] += 1
    np.testing.assert_array_equal(covered, 1)
    assert [(k, s.stop - s.start) for k, s in OBS.slices.items()] == EXPECTED_FIELDS
    assert OBS_DIM == OBS.size == 49
    starts = [s.start for s in OBS.slices.values()]
    assert starts[0] == 0 and starts == sorted(starts)


def test_obs_get_and_unpack():
    obs = np.arange(OBS_DIM, dtype=float)
    assert OBS.get(obs, "t") == 0.0 and isinstance(OBS.get(obs, "t"), float)
    np.testing.assert_array_equal(OBS.get(obs, "p"), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(OBS.get(obs, "R"), np.arange(4.0, 13.0).reshape(3, 3))  # row-major
    np.testing.assert_array_equal(OBS.get(obs, "u"), np.arange(43.0, 49.0))
    batch = np.stack([obs, obs + 100])
    assert OBS.get(batch, "R").shape == (2, 3, 3)
    np.testing.assert_array_equal(OBS.get(batch, "t"), [0.0, 100.0])
    np.testing.assert_array_equal(OBS.get(batch, "v")[1], [113.0, 114.0, 115.0])
    d = OBS.unpack(obs)
    assert list(d) == [f for f, _ in EXPECTED_FIELDS]
    with pytest.raises(KeyError):
        OBS.get(obs, "q")


# ----------------------------------------------------------------------------------------
# exact measurements without noise
# ----------------------------------------------------------------------------------------
def test_zero_noise_measures_the_true_state_and_the_reference():
    env = coopmanip_v0.parallel_env("paper-1", duration=3.0, sensor_noise_std=0.0,
                                    initial_pose_offset=(0.1, -0.05, 0.02, 0.1, 0.0, -0.2),
                                    initial_twist=(0.01, 0, 0, 0, 0.02, 0))
    traj = env.config.trajectory
    dt = env.config.dt
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    rows, states = [], []
    for _ in range(150):
        rows.append(np.stack([obs[a] for a in env.possible_agents]))
        states.append(env.state())
        obs = env.step({a: rng.normal(size=6) for a in env.possible_agents})[0]
    o = np.array(rows)  # (K, N, OBS_DIM)
    x = np.array(states)
    refs = [traj.evaluate(k * dt) for k in range(len(x))]
    np.testing.assert_allclose(OBS.get(o, "t"), np.arange(len(x))[:, None] * dt * np.ones((1, 4)), rtol=0, atol=1e-12)
    for i in range(4):
        oi = o[:, i]
        np.testing.assert_array_equal(OBS.get(oi, "p"), x[:, 0:3])
        np.testing.assert_allclose(OBS.get(oi, "R"), Rotation.from_quat(x[:, 3:7], scalar_first=True).as_matrix(), atol=1e-15)
        np.testing.assert_array_equal(OBS.get(oi, "v"), x[:, 7:10])
        np.testing.assert_array_equal(OBS.get(oi, "w"), x[:, 10:13])
        for name, field in (("p_ref", "p"), ("R_ref", "R"), ("v_ref", "v"), ("w_ref", "w"), ("a_ref", "a"),
                            ("alpha_ref", "alpha")):
            np.testing.assert_allclose(OBS.get(oi, name), np.array([getattr(r, field) for r in refs]), atol=1e-12, err_msg=name)
    assert np.abs(x[-1, 7:13]).max() > 1e-3  # the body moved: the comparison is not at a fixed point


def test_initial_state_is_the_reference_plus_the_offset():
    off = np.array([0.1, -0.05, 0.02, 0.1, 0.0, -0.2])
    env = coopmanip_v0.parallel_env("paper-1", duration=1.0, sensor_noise_std=0.0, initial_pose_offset=tuple(off))
    env.reset(seed=0)
    x = env.state()
    ref = env.config.trajectory.evaluate(0.0)
    np.testing.assert_allclose(x[0:3], ref.p + off[:3], atol=1e-15)
    np.testing.assert_allclose(Rotation.from_matrix(_R_true(x) @ ref.R.T).as_rotvec(), off[3:], atol=1e-12)


# ----------------------------------------------------------------------------------------
# noise statistics
# ----------------------------------------------------------------------------------------
STD = (1e-3, 2e-3, 3e-3, 4e-3)  # distinct per channel: a swap of channels is detected


@pytest.fixture(scope="module")
def noisy_samples():
    # at rest while the reference moves away: widen the position bound so the run is not ended
    env = coopmanip_v0.parallel_env("paper-1", duration=40.0, sensor_noise_std=STD, max_position_error=1e3)
    obs, _ = env.reset(seed=11)
    zero = {a: np.zeros(6) for a in env.possible_agents}
    x = env.state()
    names = env.possible_agents
    rows = []
    same_for_all = True
    while env.agents:
        assert np.array_equal(env.state(), x)  # at rest: the true state does not move
        rows.append(obs["agent_0"])
        same_for_all &= all(np.array_equal(obs[a], obs["agent_0"]) for a in names)
        obs = env.step(zero)[0]
    o = np.array(rows)
    Rm = OBS.get(o, "R")
    err = {
        "p": OBS.get(o, "p") - x[0:3],
        "att": Rotation.from_matrix(Rm @ _R_true(x).T).as_rotvec(),
        "v": OBS.get(o, "v") - x[7:10],
        "w": OBS.get(o, "w") - x[10:13],
    }
    ortho = np.abs(Rm @ np.swapaxes(Rm, 1, 2) - np.eye(3)).max()
    return err, ortho, np.linalg.det(Rm), same_for_all


@pytest.mark.parametrize("channel, std", [("p", STD[0]), ("att", STD[1]), ("v", STD[2]), ("w", STD[3])])
def test_noise_std_per_channel(noisy_samples, channel, std):
    err = noisy_samples[0][channel]
    n = err.size
    assert n >= 12000
    # mean zero within 5 standard errors; std within 5 % (the standard error is ~0.7 %)
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=5 * std / np.sqrt(err.shape[0]))
    emp = err.std()
    assert emp == pytest.approx(std, rel=0.05), f"{channel}: std {emp:.3e}, expected {std:.1e}"
    # white: consecutive samples are uncorrelated
    for j in range(3):
        e = err[:, j]
        rho = np.corrcoef(e[1:], e[:-1])[0, 1]
        assert abs(rho) < 0.05


def test_attitude_measurement_is_a_rotation_with_the_right_error_angle(noisy_samples):
    err, ortho, det, _ = noisy_samples
    assert ortho < 1e-12
    np.testing.assert_allclose(det, 1.0, atol=1e-12)
    angle = np.linalg.norm(err["att"], axis=1)
    # the rotation vector has independent N(0, std^2) components: |.| is chi with 3 dof
    s = STD[1]
    assert np.sqrt(np.mean(angle**2)) == pytest.approx(np.sqrt(3) * s, rel=0.05)
    assert np.mean(angle) == pytest.approx(2 * np.sqrt(2 / np.pi) * s, rel=0.05)


def test_every_agent_receives_the_same_measurement(noisy_samples):
    assert noisy_samples[3]


def test_noise_does_not_touch_the_plant():
    """Two runs with different noise levels and the same actions: identical true states."""
    states = []
    for std in (0.0, 1e-2):
        env = coopmanip_v0.parallel_env("paper-1", duration=1.0, sensor_noise_std=std)
        env.reset(seed=0)
        rng = np.random.default_rng(1)
        while env.agents:
            env.step({a: rng.normal(size=6) for a in env.possible_agents})
        states.append(env.state())
    np.testing.assert_array_equal(states[0], states[1])


# ----------------------------------------------------------------------------------------
# the u field
# ----------------------------------------------------------------------------------------
def test_u_field_is_the_produced_wrench_of_the_previous_step():
    env = coopmanip_v0.parallel_env("paper-3", duration=1.0, faults=((__import__("coopmanip_env").FaultEvent(0.0, 1, 0.3)),))
    obs, _ = env.reset(seed=0)
    for a in env.possible_agents:
        np.testing.assert_array_equal(OBS.get(obs[a], "u"), 0.0)  # nothing produced before the first step
    rng = np.random.default_rng(2)
    for _ in range(20):
        acts = {a: rng.normal(scale=0.8, size=6) for a in env.possible_agents}
        obs, _, _, _, infos = env.step(acts)
        for a in env.possible_agents:
            u = OBS.get(obs[a], "u")
            np.testing.assert_array_equal(u, np.clip(acts[a], -0.5, 0.5))  # saturated command ...
            np.testing.assert_array_equal(u, infos[a]["produced"])
        # ... before the efficiency: agent_1 delivers 0.3 u but observes u
        np.testing.assert_array_equal(infos["agent_1"]["delivered"], 0.3 * OBS.get(obs["agent_1"], "u"))
