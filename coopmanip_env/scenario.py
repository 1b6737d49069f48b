"""Scenario configuration: everything a run depends on, frozen and validated (SPEC 7).

The paper leaves many parameters open (object inertia, centre of mass, grasp points, trajectory
size and period, run length, time step). They are chosen here, in :func:`_paper_base`, and
nowhere else; the README's configuration reference lists them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Sequence, Union

import numpy as np

from coopmanip_env.actuation import SATURATION_MODES
from coopmanip_env.dynamics import is_physically_consistent, pseudo_inertia, theta_from_physical
from coopmanip_env.trajectory import Lemniscate, Trajectory


class ConfigError(ValueError):
    """Invalid scenario configuration; the message names the field and what was expected."""


@dataclass(frozen=True)
class FaultEvent:
    """At ``time`` [s], agent ``agent`` (0-based index) gets the efficiencies ``efficiency``.

    ``efficiency`` is the new lambda_i: a scalar (same on all six axes) or six values in (0, 1]
    ordered [f_x, f_y, f_z, t_x, t_y, t_z]. The change is applied exactly at ``time``.
    """

    time: float
    agent: int
    efficiency: Union[float, Sequence[float]]

    def __post_init__(self) -> None:
        if isinstance(self.time, (bool, np.bool_)) or not (
            isinstance(self.time, (int, float, np.integer, np.floating)) and np.isfinite(self.time) and self.time >= 0
        ):
            raise ConfigError(f"FaultEvent.time must be a finite time >= 0 s, got {self.time!r}")
        object.__setattr__(self, "time", float(self.time))
        if isinstance(self.agent, (bool, np.bool_)) or not isinstance(self.agent, (int, np.integer)) or self.agent < 0:
            raise ConfigError(f"FaultEvent.agent must be a 0-based agent index >= 0, got {self.agent!r}")
        lam = np.broadcast_to(np.asarray(self.efficiency, dtype=float), (6,)) if np.ndim(self.efficiency) == 0 else np.asarray(self.efficiency, dtype=float)
        if lam.shape != (6,) or not np.all(np.isfinite(lam)) or np.any(lam <= 0) or np.any(lam > 1):
            raise ConfigError(
                f"FaultEvent.efficiency of agent {self.agent} at t={self.time} must be a scalar or 6 values in (0, 1], got {self.efficiency!r}"
            )
        object.__setattr__(self, "efficiency", tuple(float(v) for v in lam))


def grasp_points_on_faces(n_agents: int, side: float = 1.0, centre_offset: Sequence[float] = (0.0, 0.0, -0.5)) -> np.ndarray:
    """Place ``n_agents`` grasp points on the faces of a cube (P coordinates, m), shape (N, 3).

    Agents go first to the centres of the four side faces in the order +x, +y, -x, -y (so agents
    1 and 3, and 2 and 4, face each other), then to the bottom and the top face; beyond six they
    are spread over the side faces at alternating heights. The top face holds P itself.
    """
    if not isinstance(n_agents, (int, np.integer)) or n_agents < 1:
        raise ConfigError(f"n_agents must be an integer >= 1, got {n_agents!r}")
    c = np.asarray(centre_offset, dtype=float)
    hs = 0.5 * side
    normals = [(1, 0, 0), (0, 1, 0), (-1, 0, 0), (0, -1, 0), (0, 0, -1), (0, 0, 1)]
    pts = []
    for k in range(n_agents):
        if k < 6:
            pts.append(c + hs * np.asarray(normals[k], dtype=float))
        else:
            j = k - 6
            nrm = np.asarray(normals[j % 4], dtype=float)
            tangent = np.cross((0.0, 0.0, 1.0), nrm)
            level = (j // 4) + 1
            sign = 1.0 if level % 2 else -1.0
            frac = min(0.4, 0.1 * ((level + 1) // 2))
            pts.append(c + hs * nrm + side * (sign * frac) * np.array([0.0, 0.0, 1.0]) + side * 0.1 * ((j // 8) % 3) * tangent)
    return np.array(pts)


def _tangential_directions(normals: np.ndarray) -> np.ndarray:
    """Fixed unit directions, each orthogonal to its row of ``normals`` (seeded, so every run agrees)."""
    rng = np.random.default_rng(20240601)
    out = np.zeros_like(normals)
    for i, nrm in enumerate(normals):
        d = rng.standard_normal(3)
        nn = np.linalg.norm(nrm)
        if nn > 0:
            d -= (d @ nrm) / nn**2 * nrm
        out[i] = d / np.linalg.norm(d)
    return out


def cube_inertia(mass: float, side: float) -> np.ndarray:
    """Inertia of a homogeneous cube about its centre [kg m^2]: m s^2 / 6 on each axis."""
    return np.eye(3) * mass * side * side / 6.0


def _as_limits(value: Any, n: int, name: str) -> np.ndarray:
    """None -> inf; scalar -> all; (3,) -> per axis, every agent; (N,) -> per agent (N != 3);
    (N, 3) -> per agent, per axis. Three values always mean three axes (with N = 3 agents, give
    per-agent limits as an (N, 3) array)."""
    if value is None:
        return np.full((n, 3), np.inf)
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full((n, 3), float(arr))
    elif arr.shape == (3,):
        arr = np.tile(arr, (n, 1))
    elif arr.shape == (n,):
        arr = np.repeat(arr[:, None], 3, axis=1)
    elif arr.shape != (n, 3):
        raise ConfigError(f"{name} must be None, a scalar, 3 per-axis values, N={n} per-agent values or an ({n}, 3) array; got shape {arr.shape}")
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ConfigError(f"{name} must be positive (use None or inf for no saturation), got {value!r}")
    return arr


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything a run depends on. Frozen; validated at construction (raises :class:`ConfigError`).

    Units: SI (kg, m, s, N, N m, rad). Frames: SPEC 1 (P at the centre of the top face, z out).
    """

    name: str = "custom"
    # --- object --------------------------------------------------------------------------
    side: float = 1.0
    """Cube side [m] (used for the default grasp points and rendering)."""
    mass: float = 100.0
    """Object mass [kg]."""
    com_offset: tuple[float, float, float] = (0.0, 0.0, -0.5)
    """Centre of mass seen from P, P coordinates [m] (r_b)."""
    inertia_com: tuple[tuple[float, float, float], ...] = ((100 / 6, 0, 0), (0, 100 / 6, 0), (0, 0, 100 / 6))
    """Inertia about the centre of mass, P axes [kg m^2]."""
    # --- agents --------------------------------------------------------------------------
    n_agents: int = 4
    grasp_points: tuple[tuple[float, float, float], ...] | None = None
    """(N, 3) grasp points r_i, P coordinates [m]; None: :func:`grasp_points_on_faces`."""
    grasp_error: float = 0.0
    """With ``grasp_points=None``: the true grasps lie off the face centres by this distance [m],
    along a fixed (seeded) direction in each face, so that nobody knows them exactly."""
    force_limit: Any = None
    """Per-axis force limit [N]: None (no saturation), scalar, (3,), (N,) or (N, 3)."""
    torque_limit: Any = None
    """Per-axis torque limit [N m], same forms as force_limit."""
    saturation_mode: str = "command"
    """``"command"``: Lambda sat(u) (paper eq. 4); ``"delivered"``: sat(Lambda u)."""
    initial_efficiency: Any = None
    """(N, 6) lambda_i at t = 0 in (0, 1]; None: all ones (healthy)."""
    faults: tuple[FaultEvent, ...] = ()
    """Loss-of-effectiveness events, applied exactly at their times."""
    # --- sensing -------------------------------------------------------------------------
    sensor_noise_std: Any = 1e-3
    """Std of zero-mean Gaussian noise on (p [m], attitude [rad], v [m/s], w [rad/s]): scalar or 4 values."""
    # --- reference and initial state -----------------------------------------------------
    trajectory: Any = field(default_factory=Lemniscate)
    """Reference: any object with ``evaluate(t) -> Reference`` (default :class:`Lemniscate`)."""
    initial_pose_offset: tuple[float, ...] = (0.0,) * 6
    """Initial offset from the reference at t=0: position [m] (3) then rotation vector [rad] (3)."""
    initial_twist: tuple[float, ...] = (0.0,) * 6
    """Initial velocity v [m/s] and angular velocity w [rad/s] of P (inertial)."""
    initial_pose_noise_std: float = 0.0
    """Std of a random extra initial offset drawn at reset (position [m] and rotation [rad])."""
    # --- timing --------------------------------------------------------------------------
    dt: float = 0.01
    """Control period [s]: one env.step."""
    physics_substeps: int = 1
    """RK4 sub-steps per control step (physics step = dt / physics_substeps)."""
    duration: float = 200.0
    """Episode length [s]; reaching it is a truncation."""
    # --- agent interface -----------------------------------------------------------------
    action_mode: str = "raw"
    """``"raw"``: actions are wrenches [N, N m]; ``"normalized"``: in [-1, 1], times action_scale."""
    action_scale: tuple[float, float] = (1.0, 1.0)
    """Force [N] and torque [N m] of a normalized action of 1 (normalized mode only)."""
    # --- reward and termination ----------------------------------------------------------
    reward_weights: tuple[float, float, float] = (1.0, 1.0, 0.01)
    """Weights of |p~|/position_scale, |sigma~|/orientation_scale and the effort term."""
    reward_scales: tuple[float, float] = (0.1, 0.1)
    """position_scale [m] and orientation_scale [-] of the reward."""
    max_position_error: float = 1.0
    """Termination when |p~| exceeds this [m] (the object is lost)."""
    max_speed: float = 20.0
    """Termination when |v| [m/s] or |w| [rad/s] exceeds this."""

    # ---------------------------------------------------------------------------------------
    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, (int, float, np.floating, np.integer)) or not np.isfinite(val) or val <= 0:
                raise ConfigError(f"{name} must be a positive finite number, got {val!r}")

        for name in ("side", "mass", "dt", "duration", "max_position_error", "max_speed"):
            positive(name)
        if isinstance(self.n_agents, bool) or not isinstance(self.n_agents, (int, np.integer)) or self.n_agents < 1:
            raise ConfigError(f"n_agents must be an integer >= 1, got {self.n_agents!r}")
        if isinstance(self.physics_substeps, bool) or not isinstance(self.physics_substeps, (int, np.integer)) or self.physics_substeps < 1:
            raise ConfigError(f"physics_substeps must be an integer >= 1, got {self.physics_substeps!r}")
        if self.duration < self.dt:
            raise ConfigError(f"duration ({self.duration} s) must be at least one control period dt ({self.dt} s)")
        com = np.asarray(self.com_offset, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise ConfigError(f"com_offset must be 3 finite values [m], got {self.com_offset!r}")
        Ic = np.asarray(self.inertia_com, dtype=float)
        if Ic.shape != (3, 3) or not np.all(np.isfinite(Ic)) or not np.allclose(Ic, Ic.T):
            raise ConfigError(f"inertia_com must be a symmetric 3x3 matrix [kg m^2], got {self.inertia_com!r}")
        theta = theta_from_physical(float(self.mass), com, Ic)
        if not is_physically_consistent(theta):
            eig = np.linalg.eigvalsh(pseudo_inertia(theta)).min()
            raise ConfigError(
                f"inertial parameters are not physically consistent: J(theta) must be positive definite "
                f"(smallest eigenvalue {eig:.3g}); check mass, com_offset and inertia_com (triangle inequalities)"
            )
        n = int(self.n_agents)
        if not (isinstance(self.grasp_error, (int, float, np.integer, np.floating)) and np.isfinite(self.grasp_error) and 0 <= self.grasp_error < 0.5 * self.side):
            raise ConfigError(f"grasp_error must lie in [0, side/2) m, got {self.grasp_error!r}")
        if self.grasp_points is None:
            grasp = grasp_points_on_faces(n, self.side, self._geometric_centre())
            if self.grasp_error > 0:
                grasp = grasp + self.grasp_error * _tangential_directions(grasp - self._geometric_centre())
        else:
            grasp = np.asarray(self.grasp_points, dtype=float)
            if grasp.ndim != 2 or grasp.shape[1] != 3:
                raise ConfigError(f"grasp_points must be an (N, 3) array [m], got shape {grasp.shape}")
            if grasp.shape[0] != n:
                raise ConfigError(f"grasp_points has {grasp.shape[0]} rows but n_agents is {n}: one grasp point per agent expected")
            if not np.all(np.isfinite(grasp)):
                raise ConfigError("grasp_points must be finite")
        limits = np.hstack([_as_limits(self.force_limit, n, "force_limit"), _as_limits(self.torque_limit, n, "torque_limit")])
        if self.saturation_mode not in SATURATION_MODES:
            raise ConfigError(f"saturation_mode must be one of {sorted(SATURATION_MODES)}, got {self.saturation_mode!r}")
        if self.initial_efficiency is None:
            lam0 = np.ones((n, 6))
        else:
            lam0 = np.asarray(self.initial_efficiency, dtype=float)
            if lam0.ndim == 0 or lam0.shape == (6,):
                lam0 = np.broadcast_to(lam0, (n, 6)).copy()
            if lam0.shape != (n, 6):
                raise ConfigError(f"initial_efficiency must have shape ({n}, 6), got {lam0.shape}")
            bad = np.argwhere(~((lam0 > 0) & (lam0 <= 1)))
            if bad.size:
                i = int(bad[0, 0])
                raise ConfigError(f"initial_efficiency of agent_{i} must lie in (0, 1], got {lam0[i].tolist()}")
        faults = tuple(self.faults)
        for ev in faults:
            if not isinstance(ev, FaultEvent):
                raise ConfigError(f"faults must be FaultEvent instances, got {ev!r}")
            if ev.agent >= n:
                raise ConfigError(f"fault at t={ev.time} names agent {ev.agent} (agent_{ev.agent}) but there are only {n} agents (agent_0..agent_{n-1})")
        faults = tuple(sorted(faults, key=lambda e: e.time))
        noise = np.asarray(self.sensor_noise_std, dtype=float)
        if noise.ndim == 0:
            noise = np.full(4, float(noise))
        if noise.shape != (4,) or not np.all(np.isfinite(noise)) or np.any(noise < 0):
            raise ConfigError(f"sensor_noise_std must be a scalar or 4 values >= 0 (p, attitude, v, w), got {self.sensor_noise_std!r}")
        for name, size in (("initial_pose_offset", 6), ("initial_twist", 6)):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (size,) or not np.all(np.isfinite(arr)):
                raise ConfigError(f"{name} must be {size} finite values, got {getattr(self, name)!r}")
        if not np.isfinite(self.initial_pose_noise_std) or self.initial_pose_noise_std < 0:
            raise ConfigError(f"initial_pose_noise_std must be >= 0, got {self.initial_pose_noise_std!r}")
        if not callable(getattr(self.trajectory, "evaluate", None)):
            raise ConfigError(f"trajectory must have an evaluate(t) method returning a Reference, got {self.trajectory!r}")
        if self.action_mode not in ("raw", "normalized"):
            raise ConfigError(f"action_mode must be 'raw' or 'normalized', got {self.action_mode!r}")
        scale = np.asarray(self.action_scale, dtype=float)
        if scale.shape != (2,) or np.any(~np.isfinite(scale)) or np.any(scale <= 0):
            raise ConfigError(f"action_scale must be two positive values (force N, torque N m), got {self.action_scale!r}")
        rw = np.asarray(self.reward_weights, dtype=float)
        if rw.shape != (3,) or np.any(~np.isfinite(rw)) or np.any(rw < 0):
            raise ConfigError(f"reward_weights must be three values >= 0, got {self.reward_weights!r}")
        rs = np.asarray(self.reward_scales, dtype=float)
        if rs.shape != (2,) or np.any(~np.isfinite(rs)) or np.any(rs <= 0):
            raise ConfigError(f"reward_scales must be two positive values, got {self.reward_scales!r}")
        # derived arrays, read-only, computed once
        for key, arr in (("theta", theta), ("grasp_array", grasp), ("limits", limits), ("efficiency0", lam0), ("noise_std", noise)):
            arr = np.array(arr, dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, "_" + key, arr)
        object.__setattr__(self, "faults", faults)

    # ---------------------------------------------------------------------------------------
    def _geometric_centre(self) -> np.ndarray:
        return np.array([0.0, 0.0, -0.5 * self.side])

    @property
    def theta(self) -> np.ndarray:
        """True inertial parameters (10,) in the SPEC's order (the simulator's secret)."""
        return self._theta  # type: ignore[attr-defined]

    @property
    def grasp_array(self) -> np.ndarray:
        """True grasp points (N, 3), P coordinates [m]."""
        return self._grasp_array  # type: ignore[attr-defined]

    @property
    def limits(self) -> np.ndarray:
        """Per-agent, per-axis saturation limits (N, 6) [N, N m]; inf where unsaturated."""
        return self._limits  # type: ignore[attr-defined]

    @property
    def efficiency0(self) -> np.ndarray:
        """lambda_i at t = 0, (N, 6)."""
        return self._efficiency0  # type: ignore[attr-defined]

    @property
    def noise_std(self) -> np.ndarray:
        """(4,) noise std on p, attitude, v, w."""
        return self._noise_std  # type: ignore[attr-defined]

    @property
    def n_steps(self) -> int:
        """Number of control steps in an episode (duration / dt, rounded)."""
        return int(round(self.duration / self.dt))

    @property
    def agent_names(self) -> list[str]:
        return [f"agent_{i}" for i in range(self.n_agents)]

    def replace(self, **overrides: Any) -> "ScenarioConfig":
        """A copy with fields replaced by name; an unknown name is a :class:`ConfigError`."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ConfigError(f"unknown scenario field(s) {unknown}; valid fields: {sorted(names)}")
        return dataclasses.replace(self, **overrides)


# -----------------------------------------------------------------------------------------
# The paper's scenarios (SPEC 7). Every value the paper leaves open is chosen here.
# -----------------------------------------------------------------------------------------
PAPER_FAULT_TIME = 85.0


def _paper_base(name: str) -> ScenarioConfig:
    """The paper's setup with every parameter it leaves open chosen here (SPEC 7).

    - Object: 1 m cube of 100 kg (space-robot scale), centre of mass 2-3 cm off the geometric
      centre, inertia a homogeneous cube's plus a small asymmetric part (so no principal axis
      is aligned with P's axes); 4 agents at the centres of the side faces (+x, +y, -x, -y), each
      3 cm off the centre in a fixed direction (``grasp_error``): nobody knows the exact grasps.
    - Reference: lemniscate of half-width 2 m, 100 s per lap, 3 object turns per lap, 20 s
      smooth start from rest; control period 10 ms, RK4 at the same step.
    - Calibration, on scenario 1 only: the size is the largest for which the healthy team's
      per-axis force stays below 85 % of scenario 3's 0.5 N limit (peak 0.42 N with the
      indirect controller, noise off), so that, as the paper says, the limits only bind after
      the fault; the run length (260 s) then makes scenario 1's force fuel match the paper's
      (about 118 N^2 s). Scenarios 2 and 3 change only what the paper says they change.
    """
    mass = 100.0
    side = 1.0
    return ScenarioConfig(
        name=name,
        side=side,
        mass=mass,
        # centre of mass slightly off the geometric centre (0, 0, -0.5): unknown to the controllers
        com_offset=(0.02, -0.015, -0.48),
        inertia_com=tuple(map(tuple, cube_inertia(mass, side) + np.array([[0.3, 0.1, 0.0], [0.1, -0.2, 0.05], [0.0, 0.05, 0.4]]))),
        n_agents=4,
        grasp_points=None,
        grasp_error=0.03,
        sensor_noise_std=1e-3,
        trajectory=Lemniscate(size=2.0, period=100.0, turns=3.0, ramp_time=20.0, centre_offset=(0.0, 0.0, -0.5 * side)),
        dt=0.01,
        physics_substeps=1,
        duration=260.0,
    )


def _paper_faults() -> tuple[FaultEvent, ...]:
    # paper agents 2 and 4 are agent_1 and agent_3 here (0-based)
    return (
        FaultEvent(PAPER_FAULT_TIME, 1, 0.3),
        FaultEvent(PAPER_FAULT_TIME, 3, (0.3, 0.5, 1.0, 0.3, 0.5, 1.0)),
    )


def _paper_1() -> ScenarioConfig:
    return _paper_base("paper-1")


def _paper_2() -> ScenarioConfig:
    return dataclasses.replace(_paper_base("paper-2"), faults=_paper_faults())


def _paper_3() -> ScenarioConfig:
    return dataclasses.replace(_paper_base("paper-3"), faults=_paper_faults(), force_limit=0.5, torque_limit=0.5)


PRESETS = {"paper-1": _paper_1, "paper-2": _paper_2, "paper-3": _paper_3}


def make_scenario(scenario: Union[str, ScenarioConfig] = "paper-1", **overrides: Any) -> ScenarioConfig:
    """A preset by name (``"paper-1"``, ``"paper-2"``, ``"paper-3"``) or a config, with overrides by field name."""
    if isinstance(scenario, ScenarioConfig):
        base = scenario
    elif isinstance(scenario, str):
        if scenario not in PRESETS:
            raise ConfigError(f"unknown scenario {scenario!r}; presets: {sorted(PRESETS)}")
        base = PRESETS[scenario]()
    else:
        raise ConfigError(f"scenario must be a preset name or a ScenarioConfig, got {type(scenario).__name__}")
    return base.replace(**overrides) if overrides else base
