"""Layout of an agent's observation vector, defined once and used by everything that reads it.

| field     | size | meaning                                                        | units      |
|-----------|------|----------------------------------------------------------------|------------|
| t         | 1    | time since reset                                               | s          |
| p         | 3    | measured position of P (inertial)                              | m          |
| R         | 9    | measured attitude of P, rotation P -> I, row-major             | -          |
| v         | 3    | measured velocity of P (inertial)                              | m/s        |
| w         | 3    | measured angular velocity (inertial)                           | rad/s      |
| p_ref     | 3    | reference position of P                                        | m          |
| R_ref     | 9    | reference attitude, row-major                                  | -          |
| v_ref     | 3    | reference velocity                                             | m/s        |
| w_ref     | 3    | reference angular velocity (inertial)                          | rad/s      |
| a_ref     | 3    | reference acceleration dv_ref/dt                               | m/s^2      |
| alpha_ref | 3    | reference angular acceleration dw_ref/dt                       | rad/s^2    |
| u         | 6    | this agent's actuator output at the last step: saturated       | N, N m     |
|           |      | command before the (unknown) efficiency, [f; t] inertial       |            |

Use :data:`OBS` (``OBS.slices["p"]``, ``OBS.get(obs, "R")``) rather than indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_FIELDS = (
    ("t", 1),
    ("p", 3),
    ("R", 9),
    ("v", 3),
    ("w", 3),
    ("p_ref", 3),
    ("R_ref", 9),
    ("v_ref", 3),
    ("w_ref", 3),
    ("a_ref", 3),
    ("alpha_ref", 3),
    ("u", 6),
)
_SHAPES = {"R": (3, 3), "R_ref": (3, 3), "t": ()}


@dataclass(frozen=True)
class ObservationLayout:
    """Named slices into the flat observation."""

    slices: dict
    size: int

    def get(self, obs: np.ndarray, name: str) -> np.ndarray | float:
        """Field ``name`` of one observation (or of a batch ``(..., size)``), reshaped (R as 3x3)."""
        sl = self.slices[name]
        val = obs[..., sl]
        shape = _SHAPES.get(name)
        if shape is None:
            return val
        if shape == ():
            return val[..., 0] if val.ndim > 1 else float(val[0])
        return val.reshape(val.shape[:-1] + shape)

    def unpack(self, obs: np.ndarray) -> dict:
        """All fields of one observation as a dict."""
        return {name: self.get(obs, name) for name in self.slices}


def _make_layout() -> ObservationLayout:
    slices = {}
    start = 0
    for name, size in _FIELDS:
        slices[name] = slice(start, start + size)
        start += size
    return ObservationLayout(slices=slices, size=start)


OBS = _make_layout()
OBS_DIM = OBS.size
