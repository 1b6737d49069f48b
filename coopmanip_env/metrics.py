"""Run metrics (docs/mathematics.md#74-metrics), defined once, here.

Definitions (one control step of length ``dt`` per sample; sample ``k`` at time ``t[k]``):

- ``position_error_mm`` = mean over the samples of ``|p~|`` [mm] (``p~ = p - p_ref``, docs/mathematics.md section 4.1);
  ``max_position_error_mm`` its maximum.
- ``orientation_error`` = mean over the samples of ``|sigma~|`` (MRPs of ``R R_ref^T``,
  dimensionless); ``orientation_error_1e3`` is the same number times 1e3, the unit of the
  paper's table.
- ``fuel_force`` = ``sum_i  integral |f_i(t)|^2 dt`` [N^2 s], ``f_i`` the force part of agent
  i's *delivered* wrench (``Lambda_i sat_i(u_i_cmd)``, what the agent actually applied to the
  object, in inertial coordinates at its grasp point). ``fuel_torque`` likewise with the torque
  part ``t_i`` [N^2 m^2 s]. ``fuel_force_per_agent`` / ``fuel_torque_per_agent`` are the
  terms of these sums, in agent order.

The integral is the left Riemann sum ``sum_k |f_i[k]|^2 dt``: the environment holds each
wrench constant over its control step (zero-order hold), so for that piecewise-constant input
the sum is the exact integral, not an approximation. The means are the same sums divided by
the duration, i.e. sample means; ``duration`` = (number of samples used) x ``dt``.

``t_start`` excludes an initial transient: only samples with ``t[k] >= t_start`` are used
(compared with a tolerance of 1e-9 dt so that ``t = k * dt`` round-off does not drop a sample).
The samples must be spaced by ``dt`` (checked), so the fuel of a run recorded every step is
not silently mis-scaled by a wrong ``dt``.

Use :func:`compute_metrics` on arrays, or plug a :class:`MetricsRecorder` into a loop over a
PettingZoo parallel environment (``rec.record(infos)`` after each ``env.step``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["compute_metrics", "MetricsRecorder", "INFO_KEYS"]

#: Keys every agent's info dict carries (team-level entries repeated in every agent's info).
INFO_KEYS = ("t", "position_error", "orientation_error", "delivered", "commanded", "produced", "dead_zone")

_SPACING_RTOL = 1e-6


def _check_dt(dt: Any) -> float:
    try:
        dt_f = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}") from None
    if not np.isfinite(dt_f) or dt_f <= 0.0:
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    return dt_f


def compute_metrics(
    t: np.ndarray,
    position_error: np.ndarray,
    orientation_error: np.ndarray,
    delivered: np.ndarray,
    dt: float,
    t_start: float = 0.0,
) -> dict:
    """Metrics of one run (docs/mathematics.md section 7.4; the module docstring has the exact definitions).

    Parameters
    ----------
    t : (T,) sample times [s], increasing, spaced by ``dt``.
    position_error : (T,) ``|p~|`` [m].
    orientation_error : (T,) ``|sigma~|`` [-].
    delivered : (T, N, 6) delivered wrenches ``[f; t]`` of the N agents [N, N m].
    dt : control step [s]; each sample's wrench is held for ``dt``.
    t_start : only samples with ``t >= t_start`` count (default 0: the whole run).

    Returns
    -------
    dict with ``position_error_mm``, ``max_position_error_mm``, ``orientation_error``,
    ``orientation_error_1e3``, ``fuel_force`` [N^2 s], ``fuel_torque`` [N^2 m^2 s],
    ``fuel_force_per_agent``, ``fuel_torque_per_agent`` (lists of N floats), ``duration`` [s],
    ``n_samples``, ``n_agents``, ``dt``, ``t_start``. Non-finite data (a diverged run) give
    non-finite metrics; they do not raise.

    Raises
    ------
    ValueError on bad shapes, a non-positive ``dt``, samples not spaced by ``dt``, or no sample
    at or after ``t_start``.
    """
    dt_f = _check_dt(dt)
    t = np.asarray(t, dtype=float)
    pe = np.asarray(position_error, dtype=float)
    oe = np.asarray(orientation_error, dtype=float)
    d = np.asarray(delivered, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t must have shape (T,), got {t.shape}")
    T = t.shape[0]
    if pe.shape != (T,):
        raise ValueError(f"position_error must have shape (T,) = ({T},), got {pe.shape}")
    if oe.shape != (T,):
        raise ValueError(f"orientation_error must have shape (T,) = ({T},), got {oe.shape}")
    if d.ndim != 3 or d.shape[0] != T or d.shape[2] != 6 or d.shape[1] < 1:
        raise ValueError(f"delivered must have shape (T, N, 6) = ({T}, N>=1, 6), got {d.shape}")
    try:
        t0 = float(t_start)
    except (TypeError, ValueError):
        raise ValueError(f"t_start must be a number, got {t_start!r}") from None
    if np.isnan(t0):
        raise ValueError("t_start must not be NaN")
    if T == 0:
        raise ValueError("no samples: cannot compute metrics of an empty run")
    if not np.all(np.isfinite(t)):
        raise ValueError("t contains non-finite values")
    if T > 1:
        gaps = np.diff(t)
        bad = np.abs(gaps - dt_f) > _SPACING_RTOL * dt_f
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ValueError(
                f"samples must be spaced by dt = {dt_f:g} s (one per control step); "
                f"t[{k + 1}] - t[{k}] = {gaps[k]:g} s"
            )
    keep = t >= t0 - 1e-9 * dt_f
    n = int(np.count_nonzero(keep))
    if n == 0:
        raise ValueError(f"no sample at or after t_start = {t0:g} s (last sample at t = {t[-1]:g} s)")
    if n < T:
        pe, oe, d = pe[keep], oe[keep], d[keep]
    f2 = np.einsum("tnj,tnj->n", d[:, :, 0:3], d[:, :, 0:3])
    m2 = np.einsum("tnj,tnj->n", d[:, :, 3:6], d[:, :, 3:6])
    fuel_f = f2 * dt_f
    fuel_t = m2 * dt_f
    pos_mean = float(np.mean(pe))
    ori_mean = float(np.mean(oe))
    return {
        "position_error_mm": 1e3 * pos_mean,
        "max_position_error_mm": 1e3 * float(np.max(pe)),
        "orientation_error": ori_mean,
        "orientation_error_1e3": 1e3 * ori_mean,
        "fuel_force": float(np.sum(fuel_f)),
        "fuel_torque": float(np.sum(fuel_t)),
        "fuel_force_per_agent": [float(x) for x in fuel_f],
        "fuel_torque_per_agent": [float(x) for x in fuel_t],
        "duration": n * dt_f,
        "n_samples": n,
        "n_agents": int(d.shape[1]),
        "dt": dt_f,
        "t_start": t0,
    }


class MetricsRecorder:
    """Per-step recorder of what :func:`compute_metrics` needs, for the user's own loop.

    Example::

        rec = MetricsRecorder(env.dt)
        obs, infos = env.reset(seed=0)
        while env.agents:
            obs, rew, term, trunc, infos = env.step(actions)
            rec.record(infos)
        print(rec.metrics(t_start=0.0))

    :meth:`record` takes the PettingZoo infos dict ``{agent: info}`` of one ``env.step``; every
    info has the keys of :data:`INFO_KEYS`. The team-level entries (``t``,
    ``position_error``, ``orientation_error``) are read from the first agent's info; the agents'
    order is the dict's order and must stay the same (same names) for the whole run.
    :meth:`record_arrays` is the same for loops that hold arrays. Storage is preallocated and
    doubles when full, so one record costs O(1): about 3 us for N = 4 (``record_arrays``;
    ``record`` adds the conversion of the infos dict).
    ``commanded`` rows recorded without a commanded wrench are NaN.
    """

    def __init__(self, dt: float, capacity: int = 4096) -> None:
        self.dt = _check_dt(dt)
        self._cap0 = max(1, int(capacity))
        self.clear()

    # -- storage ------------------------------------------------------------------------------
    def clear(self) -> None:
        """Forget every sample (a new run); the agent set is fixed again by the next record."""
        self._n = 0
        self._N: int | None = None
        self._agents: tuple | None = None
        self._t = np.empty(0)
        self._pe = np.empty(0)
        self._oe = np.empty(0)
        self._del = np.empty((0, 0, 6))
        self._cmd = np.empty((0, 0, 6))

    def _allocate(self, N: int) -> None:
        cap = self._cap0
        self._N = N
        self._t = np.empty(cap)
        self._pe = np.empty(cap)
        self._oe = np.empty(cap)
        self._del = np.empty((cap, N, 6))
        self._cmd = np.full((cap, N, 6), np.nan)  # rows recorded without a command stay NaN

    def _grow(self) -> None:
        cap = 2 * self._t.shape[0]
        n = self._n
        for name in ("_t", "_pe", "_oe", "_del", "_cmd"):
            old = getattr(self, name)
            new = np.full((cap,) + old.shape[1:], np.nan) if name == "_cmd" else np.empty((cap,) + old.shape[1:])
            new[:n] = old[:n]
            setattr(self, name, new)

    def __len__(self) -> int:
        return self._n

    @property
    def n_agents(self) -> int | None:
        """Number of agents (None before the first record)."""
        return self._N

    @property
    def agents(self) -> tuple | None:
        """Agent names in recording order (None if only :meth:`record_arrays` was used)."""
        return self._agents

    # -- recording ----------------------------------------------------------------------------
    def record_arrays(
        self,
        t: float,
        position_error: float,
        orientation_error: float,
        delivered: np.ndarray,
        commanded: np.ndarray | None = None,
    ) -> None:
        """Record one control step: scalars t [s], |p~| [m], |sigma~|, and (N, 6) wrenches."""
        d = delivered if type(delivered) is np.ndarray else np.asarray(delivered, dtype=float)
        if self._N is None:
            if d.ndim != 2 or d.shape[1] != 6 or d.shape[0] < 1:
                raise ValueError(f"delivered must have shape (N, 6), got {d.shape}")
            self._allocate(d.shape[0])
        elif d.shape != (self._N, 6):
            raise ValueError(f"delivered must have shape ({self._N}, 6) like the first record, got {d.shape}")
        if commanded is not None:
            c = commanded if type(commanded) is np.ndarray else np.asarray(commanded, dtype=float)
            if c.shape != (self._N, 6):
                raise ValueError(f"commanded must have shape ({self._N}, 6), got {c.shape}")
        k = self._n
        if k == self._t.shape[0]:
            self._grow()
        self._t[k] = t
        self._pe[k] = position_error
        self._oe[k] = orientation_error
        self._del[k] = d
        if commanded is not None:
            self._cmd[k] = c
        self._n = k + 1

    def record(self, infos: Mapping[str, Mapping[str, Any]]) -> None:
        """Record one ``env.step`` from its PettingZoo infos dict ``{agent: info}``."""
        if not isinstance(infos, Mapping) or len(infos) == 0:
            raise ValueError("infos must be a non-empty dict {agent_name: info} from env.step")
        names = tuple(infos.keys())
        if self._agents is None:
            if self._N is not None and self._N != len(names):
                raise ValueError(f"infos has {len(names)} agents, earlier records had {self._N}")
        elif names != self._agents:
            raise ValueError(f"infos agents {names} differ from the first record's {self._agents}")
        infos_list = list(infos.values())
        first = infos_list[0]
        for key in ("t", "position_error", "orientation_error"):
            if key not in first:
                raise ValueError(f"info of agent {names[0]!r} lacks key {key!r} (is this a reset info?)")
        N = len(names)
        d = np.empty((N, 6))
        c = np.empty((N, 6))
        for i, (name, info) in enumerate(infos.items()):
            for key, out in (("delivered", d), ("commanded", c)):
                if key not in info:
                    raise ValueError(f"info of agent {name!r} lacks key {key!r}")
                val = np.asarray(info[key], dtype=float)
                if val.shape != (6,):
                    raise ValueError(f"info[{name!r}][{key!r}] must have shape (6,), got {val.shape}")
                out[i] = val
        self.record_arrays(float(first["t"]), float(first["position_error"]), float(first["orientation_error"]), d, c)
        if self._agents is None:
            self._agents = names

    # -- results ------------------------------------------------------------------------------
    def as_arrays(self) -> dict:
        """Copies of the recorded data: t (T,), position_error (T,), orientation_error (T,),
        delivered (T, N, 6), commanded (T, N, 6) (NaN where not recorded)."""
        n = self._n
        N = self._N if self._N is not None else 0
        if n == 0:
            return {
                "t": np.empty(0),
                "position_error": np.empty(0),
                "orientation_error": np.empty(0),
                "delivered": np.empty((0, N, 6)),
                "commanded": np.empty((0, N, 6)),
            }
        return {
            "t": self._t[:n].copy(),
            "position_error": self._pe[:n].copy(),
            "orientation_error": self._oe[:n].copy(),
            "delivered": self._del[:n].copy(),
            "commanded": self._cmd[:n].copy(),
        }

    def metrics(self, t_start: float = 0.0) -> dict:
        """:func:`compute_metrics` of the recorded samples."""
        if self._n == 0:
            raise ValueError("MetricsRecorder is empty: record at least one step first")
        n = self._n
        return compute_metrics(self._t[:n], self._pe[:n], self._oe[:n], self._del[:n], self.dt, t_start=t_start)
