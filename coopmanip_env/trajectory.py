"""Reference trajectories (SPEC 7).

A trajectory is any object with ``evaluate(t) -> Reference`` giving the reference pose of the
measurement point P and its first two derivatives in closed form. The default is
:class:`Lemniscate`, the paper's eight-shaped path of the cube's geometric centre with the object
turning about the inertial z axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from coopmanip_env.compiled.trajectories import (lemniscate_eval)


class Reference(NamedTuple):
    """Reference for P at one instant; every vector in inertial coordinates.

    p (3,) [m], R (3, 3) rotation P -> I, v (3,) [m/s], w (3,) [rad/s],
    a (3,) = dv/dt [m/s^2], alpha (3,) = dw/dt [rad/s^2].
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


@dataclass(frozen=True)
class Lemniscate:
    """Eight-shaped path of the cube's geometric centre, with the object turning about z.

    Parameters
    ----------
    size : half-width ``a`` of the eight along x [m] (the y half-width is a/2).
    period : time of one lap of the eight at cruise speed [s].
    turns : full turns of the object about the inertial z axis per lap (paper: 3).
    ramp_time : the phase rate rises smoothly from 0 to 2 pi / period over this time [s], so the
        reference starts at rest (position, velocity and acceleration continuous).
    height : amplitude of an optional out-of-plane motion along z [m] (0: planar).
    center : the eight's centre in inertial coordinates [m].
    centre_offset : the cube's geometric centre seen from P, in P coordinates [m]
        (for P at the centre of the top face of a cube of side s: ``(0, 0, -s/2)``).
    R0 : attitude of P at phase 0.
    """

    size: float = 1.0
    period: float = 100.0
    turns: float = 3.0
    ramp_time: float = 10.0
    height: float = 0.0
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    centre_offset: tuple[float, float, float] = (0.0, 0.0, -0.5)
    R0: tuple[tuple[float, float, float], ...] = field(default=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))

    def __post_init__(self) -> None:
        for name in ("size", "period"):
            val = getattr(self, name)
            if not np.isfinite(val) or val <= 0:
                raise ValueError(f"Lemniscate.{name} must be a positive finite number, got {val!r}")
        if not np.isfinite(self.ramp_time) or self.ramp_time < 0:
            raise ValueError(f"Lemniscate.ramp_time must be >= 0, got {self.ramp_time!r}")
        for name in ("turns", "height"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"Lemniscate.{name} must be finite, got {getattr(self, name)!r}")
        R0 = np.asarray(self.R0, dtype=float)
        if R0.shape != (3, 3) or not np.allclose(R0 @ R0.T, np.eye(3), atol=1e-9) or np.linalg.det(R0) < 0:
            raise ValueError(f"Lemniscate.R0 must be a 3x3 rotation matrix, got {self.R0!r}")
        for name in ("center", "centre_offset"):
            if np.asarray(getattr(self, name), dtype=float).shape != (3,):
                raise ValueError(f"Lemniscate.{name} must have 3 entries, got {getattr(self, name)!r}")
        object.__setattr__(self, "_packed", self._pack())

    def _pack(self) -> np.ndarray:
        return np.concatenate(
            [
                [self.size, 2.0 * np.pi / self.period, self.turns, self.ramp_time, self.height],
                np.asarray(self.center, dtype=float),
                np.asarray(self.centre_offset, dtype=float),
                np.asarray(self.R0, dtype=float).reshape(9),
            ]
        )

    @property
    def packed(self) -> np.ndarray:
        """The (20,) parameter vector the compiled :func:`lemniscate_eval` reads."""
        return self._packed  # type: ignore[attr-defined]

    def evaluate(self, t: float) -> Reference:
        return Reference(*lemniscate_eval(float(t), self._packed))  # type: ignore[attr-defined]

    def scaled(self, factor: float) -> "Lemniscate":
        """The same path with ``size`` (and ``height``) multiplied by ``factor`` (demand scans)."""
        from dataclasses import replace

        return replace(self, size=self.size * factor, height=self.height * factor)
