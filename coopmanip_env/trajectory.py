"""Reference trajectories (SPEC 7).

A trajectory is any object with ``evaluate(t) -> Reference`` giving the reference pose of the
measurement point P and its first two derivatives. The built-in one is :class:`Lemniscate`,
the paper's eight-shaped path of the cube's geometric centre with the object turning about the
inertial z axis; its :meth:`~Lemniscate.evaluate` is the readable closed form, and the compiled
kernel :func:`coopmanip_env.compiled.trajectories.reference_into` evaluates the same formulas.

Compiled code reads a trajectory as one packed vector (:func:`pack_trajectory`): a built-in
one as its kind code and parameters (the closed form is evaluated in the kernel); any other as
a table of its ``evaluate`` at the control instants t = k dt, k = 0..n_steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from coopmanip_env.compiled.trajectories import (
    KIND_LEMNISCATE,
    KIND_TABLE,
    LEMNISCATE,
    REF_DIM,
    TABLE,
)

_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


class TrajectoryError(ValueError):
    """A trajectory's parameters, or what its ``evaluate`` returned, are not usable."""


class Reference(NamedTuple):
    """Reference for P at one instant; every vector in inertial coordinates.

    p (3,) [m], R (3, 3) rotation P -> I, v (3,) [m/s], w (3,) [rad/s] (spatial angular
    velocity, ``[w]x = dR/dt R^T``), a (3,) = dv/dt [m/s^2], alpha (3,) = dw/dt [rad/s^2].
    """

    p: np.ndarray
    R: np.ndarray
    v: np.ndarray
    w: np.ndarray
    a: np.ndarray
    alpha: np.ndarray


@runtime_checkable
class Trajectory(Protocol):
    """What the environment needs of a user trajectory."""

    def evaluate(self, t: float) -> Reference:  # pragma: no cover - protocol
        ...


# ----------------------------------------------------------------------------------------
# Shared pieces of the built-in closed forms (Python side)
# ----------------------------------------------------------------------------------------
def _smooth_phase(t: float, omega: float, t_ramp: float) -> tuple[float, float, float]:
    """Phase phi(t), phi(0) = 0, whose rate rises from 0 to omega over t_ramp along the quintic
    smoothstep s(x) = 10x^3 - 15x^4 + 6x^5 (so phi, its rate and its acceleration are
    continuous); before t = 0 the phase holds at 0. Returns (phi, dphi/dt, d^2phi/dt^2)."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t_ramp <= 0.0 or t >= t_ramp:
        # integral of the ramp's rate is omega * t_ramp / 2
        return omega * (t - 0.5 * t_ramp), omega, 0.0
    x = t / t_ramp
    phi = omega * t_ramp * (2.5 * x**4 - 3.0 * x**5 + x**6)
    rate = omega * (10.0 * x**3 - 15.0 * x**4 + 6.0 * x**5)
    acc = omega / t_ramp * (30.0 * x**2 - 60.0 * x**3 + 30.0 * x**4)
    return phi, rate, acc


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _reference_of_P(c: np.ndarray, vc: np.ndarray, ac: np.ndarray, R: np.ndarray, w: np.ndarray, alpha: np.ndarray,
                    centre_offset: np.ndarray) -> Reference:
    """The reference of P from the geometric centre's motion (c, dc/dt, d^2c/dt^2) and the
    attitude (R, w, alpha): P = c - d with the body-fixed d = R r_gc, so
    v = dc/dt - w x d and a = d^2c/dt^2 - alpha x d - w x (w x d)."""
    d = R @ centre_offset
    wd = np.cross(w, d)
    return Reference(c - d, R, vc - wd, w, ac - np.cross(alpha, d) - np.cross(w, wd), alpha)


def _check_positive(owner: str, name: str, val: Any) -> None:
    if not np.isfinite(val) or val <= 0:
        raise TrajectoryError(f"{owner}.{name} must be a positive finite number, got {val!r}")


def _check_finite(owner: str, name: str, val: Any) -> None:
    if not np.isfinite(val):
        raise TrajectoryError(f"{owner}.{name} must be finite, got {val!r}")


def _check_vector3(owner: str, name: str, val: Any) -> None:
    try:
        arr = np.asarray(val, dtype=float)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise TrajectoryError(f"{owner}.{name} must have 3 finite entries, got {val!r}")


def _check_rotation(owner: str, name: str, val: Any) -> None:
    try:
        R = np.asarray(val, dtype=float)
    except (TypeError, ValueError):
        R = np.zeros(0)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) \
            or np.linalg.det(R) < 0:
        raise TrajectoryError(f"{owner}.{name} must be a 3x3 rotation matrix, got {val!r}")


# ----------------------------------------------------------------------------------------
# Built-in trajectories
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Lemniscate:
    """Eight-shaped path of the cube's geometric centre, with the object turning about z.

    The geometric centre follows ``path_centre + [a sin phi, (a/2) sin 2phi, b sin phi]`` (a
    lemniscate of Gerono in the plane, b = ``height``) while the attitude is
    ``Rz(turns * phi) R0``; the phase phi rises from 0 with a rate that ramps smoothly to
    2 pi / period. The reference is that of P: ``p = c - R centre_offset``.

    Parameters
    ----------
    size : half-width ``a`` of the eight along x [m] (the y half-width is a/2).
    period : time of one lap of the eight at cruise speed [s].
    turns : full turns of the object about the inertial z axis per lap (paper: 3).
    ramp_time : the phase rate rises smoothly from 0 to 2 pi / period over this time [s], so the
        reference starts at rest (position, velocity and acceleration continuous).
    height : amplitude of an optional out-of-plane motion along z [m] (0: planar).
    path_centre : the eight's centre (where the geometric centre starts) in inertial
        coordinates [m].
    centre_offset : the cube's geometric centre seen from P, in P coordinates [m]
        (for P at the centre of the top face of a cube of side s: ``(0, 0, -s/2)``).
    R0 : attitude of P at phase 0 (rotation P -> I).
    """

    size: float = 1.0
    period: float = 100.0
    turns: float = 3.0
    ramp_time: float = 10.0
    height: float = 0.0
    path_centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    centre_offset: tuple[float, float, float] = (0.0, 0.0, -0.5)
    R0: tuple[tuple[float, float, float], ...] = field(default=_IDENTITY)

    #: Kind code of the packed vector (:func:`pack_trajectory`).
    KIND = KIND_LEMNISCATE

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for name in ("size", "period"):
            _check_positive(owner, name, getattr(self, name))
        if not np.isfinite(self.ramp_time) or self.ramp_time < 0:
            raise TrajectoryError(f"{owner}.ramp_time must be a finite number >= 0, got {self.ramp_time!r}")
        for name in ("turns", "height"):
            _check_finite(owner, name, getattr(self, name))
        _check_rotation(owner, "R0", self.R0)
        for name in ("path_centre", "centre_offset"):
            _check_vector3(owner, name, getattr(self, name))
        object.__setattr__(self, "_packed", self._pack())

    def _pack(self) -> np.ndarray:
        p = LEMNISCATE.zeros()
        LEMNISCATE.view(p, "size")[:] = self.size
        LEMNISCATE.view(p, "omega")[:] = 2.0 * np.pi / self.period
        LEMNISCATE.view(p, "turns")[:] = self.turns
        LEMNISCATE.view(p, "ramp_time")[:] = self.ramp_time
        LEMNISCATE.view(p, "height")[:] = self.height
        LEMNISCATE.view(p, "path_centre")[:] = self.path_centre
        LEMNISCATE.view(p, "centre_offset")[:] = self.centre_offset
        LEMNISCATE.view(p, "R0")[:] = self.R0
        return p

    @property
    def packed(self) -> np.ndarray:
        """The parameter vector (:data:`~coopmanip_env.compiled.trajectories.LEMNISCATE`) the
        compiled :func:`~coopmanip_env.compiled.trajectories.lemniscate_into` reads."""
        return self._packed  # type: ignore[attr-defined]

    def evaluate(self, t: float) -> Reference:
        """The reference of P at time t [s] (closed form; the kernel evaluates the same)."""
        phi, phid, phidd = _smooth_phase(float(t), 2.0 * np.pi / self.period, self.ramp_time)
        a, b = self.size, self.height
        shape = np.array([a * np.sin(phi), 0.5 * a * np.sin(2.0 * phi), b * np.sin(phi)])
        d_shape = np.array([a * np.cos(phi), a * np.cos(2.0 * phi), b * np.cos(phi)])  # d/dphi
        dd_shape = np.array([-a * np.sin(phi), -2.0 * a * np.sin(2.0 * phi), -b * np.sin(phi)])  # d^2/dphi^2
        c = np.asarray(self.path_centre, dtype=float) + shape
        vc = d_shape * phid
        ac = dd_shape * phid**2 + d_shape * phidd
        z = np.array([0.0, 0.0, 1.0])
        R = _rot_z(self.turns * phi) @ np.asarray(self.R0, dtype=float)
        return _reference_of_P(c, vc, ac, R, self.turns * phid * z, self.turns * phidd * z,
                               np.asarray(self.centre_offset, dtype=float))

    def scaled(self, factor: float) -> "Lemniscate":
        """The same path with ``size`` (and ``height``) multiplied by ``factor`` (demand scans)."""
        return replace(self, size=self.size * factor, height=self.height * factor)


#: The trajectories whose closed form the compiled kernel evaluates (others are tabulated).
BUILT_IN = (Lemniscate,)


# ----------------------------------------------------------------------------------------
# Packing for compiled code
# ----------------------------------------------------------------------------------------
_SHAPES = (("p", (3,)), ("R", (3, 3)), ("v", (3,)), ("w", (3,)), ("a", (3,)), ("alpha", (3,)))


def packed_reference(trajectory: Any, t: float) -> np.ndarray:
    """``trajectory.evaluate(t)`` as a packed (REF_DIM,) reference ``[p, R (row-major), v, w, a,
    alpha]``, checked: a :class:`TrajectoryError` names the trajectory's class, the time and the
    offending field if a field has the wrong shape or is not finite."""
    owner = type(trajectory).__name__
    ref = trajectory.evaluate(t)
    try:
        fields = tuple(ref)
    except TypeError:
        raise TrajectoryError(f"{owner}.evaluate({t!r}) returned {type(ref).__name__}, expected a Reference "
                              f"(p, R, v, w, a, alpha)") from None
    if len(fields) != len(_SHAPES):
        raise TrajectoryError(f"{owner}.evaluate({t!r}) returned {len(fields)} fields, expected 6 (p, R, v, w, a, alpha)")
    out = np.empty(REF_DIM)
    o = 0
    for (name, shape), val in zip(_SHAPES, fields):
        try:
            arr = np.asarray(val, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TrajectoryError(f"{owner}.evaluate({t!r}) returned {name} that is not a real array: {exc}") from None
        if arr.shape != shape:
            raise TrajectoryError(f"{owner}.evaluate({t!r}) returned {name} with shape {arr.shape}, expected {shape}")
        if not np.all(np.isfinite(arr)):
            raise TrajectoryError(f"{owner}.evaluate({t!r}) returned a non-finite {name}: {arr.tolist()}")
        out[o : o + arr.size] = arr.ravel()
        o += arr.size
    return out


def reference_table(trajectory: Any, dt: float, n_steps: int) -> np.ndarray:
    """(n_steps + 1, REF_DIM): row k is ``trajectory.evaluate(k * dt)`` packed (the control
    instants, computed as the environment computes its clock, so a table-driven run is that of
    the Python trajectory bit for bit)."""
    rows = np.empty((n_steps + 1, REF_DIM))
    for k in range(n_steps + 1):
        rows[k] = packed_reference(trajectory, k * dt)
    return rows


def pack_trajectory(trajectory: Any, dt: float, n_steps: int) -> np.ndarray:
    """The packed trajectory vector that :func:`coopmanip_env.compiled.trajectories.reference_into`
    reads, for a run of ``n_steps`` control steps of ``dt`` seconds (float64, 1-D, a new array).

    - A built-in trajectory (:data:`BUILT_IN`): ``[KIND, *packed]``, its closed form (no table;
      ``dt`` and ``n_steps`` are only checked).
    - Anything else with ``evaluate(t) -> Reference``: ``[KIND_TABLE, n_rows, dt, rows...]``
      (:data:`~coopmanip_env.compiled.trajectories.TABLE`), row k = ``evaluate(k * dt)`` for
      k = 0..n_steps (``n_steps + 1`` rows of REF_DIM).

    Raises :class:`TrajectoryError` for a bad ``dt``/``n_steps``, an object without a callable
    ``evaluate``, or an ``evaluate`` result of the wrong shape or with non-finite values (the
    message names the trajectory's class, the time and the field).
    """
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating, np.integer)) or not np.isfinite(dt) or dt <= 0:
        raise TrajectoryError(f"pack_trajectory: dt must be a positive finite number of seconds, got {dt!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
        raise TrajectoryError(f"pack_trajectory: n_steps must be an integer >= 0, got {n_steps!r}")
    dt = float(dt)
    n_steps = int(n_steps)
    if type(trajectory) in BUILT_IN:  # exactly: a subclass may override evaluate
        return np.concatenate([[float(trajectory.KIND)], trajectory.packed])
    if isinstance(trajectory, type) or not callable(getattr(trajectory, "evaluate", None)):
        raise TrajectoryError(f"pack_trajectory: {type(trajectory).__name__} has no callable evaluate(t) -> Reference")
    rows = reference_table(trajectory, dt, n_steps)
    params = TABLE.zeros(n_steps + 1)
    TABLE.view(params, "n_rows")[:] = n_steps + 1
    TABLE.view(params, "dt")[:] = dt
    params[TABLE.fixed_size :] = rows.ravel()
    return np.concatenate([[float(KIND_TABLE)], params])
