"""The compiled-controller protocol: a team controller as two compiled functions over two vectors.

Like python-control's ``nlsys(updfcn, outfcn, params)`` for a discrete-time system, a
:class:`CompiledLaw` is

- ``state``: float64 1-D, the team's whole mutable state (estimates, the previous
  observations, scratch: everything a step writes);
- ``params``: float64 1-D, its constants (gains, bounds, prior knowledge, the period dt);
- ``update(state, params, obs, k) -> int``: advance ``state`` with the observations of control
  step k, ``obs`` (N, OBS_DIM) (they include the wrench each agent's actuator produced over the
  last period, the ``u`` field); k == 0 is the first call after ``reset``;
- ``command(state, params, obs, u_out) -> int``: ``u_out`` (N, 6) <- the commanded wrenches
  [N, N m] at the grasp points, inertial coordinates;
- ``state_layout``: a :class:`~coopmanip_env.compiled.layout.Layout` of ``state`` for this team.
  Its per-agent blocks (laid after its fixed blocks) are the agents' own states: the runner
  records them at every step (``traces["controller_state"]`` (T, N, A), and one trace per block
  name, e.g. ``traces["theta_hat"]`` (T, N, 10)); its fixed blocks are shared state and scratch;
- ``alarm_reasons``: ``{code: text}`` for the positive codes ``update``/``command`` may return
  (0: nothing to report).

Each control step is ``update`` then ``command``. Both are compiled with
:func:`coopmanip_env.compiled.jit.njit` and defined at module level (so that the runner's
generated loop can import them and be cached: :mod:`coopmanip_env.compiled.control.closed_loop`).

A :class:`~controllers.base.ScriptedPolicy` that can be compiled returns its law from
``compiled_law()``: ``state`` and ``params`` are the policy's *own* vectors (not copies), so a
compiled run advances the policy itself. :class:`CompiledPolicy` is the base class that does the
rest (``reset``, the Python step through the same compiled functions, copies and pickling): the
indirect, direct and nominal controllers and ``examples/compiled_controller.py`` are written on
it. After a compiled run the runner hands the policy its step count and first alarm
(:meth:`CompiledPolicy.continue_after`), so the Python object continues exactly where the
compiled run ended. A policy that implements only ``compiled_law()`` (not on this base) is run
the same way, but is not told about the run (its own step counter, if any, is not advanced).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, NamedTuple

import numpy as np

from controllers.base import Prior, ScriptedPolicy
from coopmanip_env.compiled.control.closed_loop import law_loop
from coopmanip_env.compiled.control.signals import observation_rows, stack_observations_into
from coopmanip_env.compiled.layout import Layout
from coopmanip_env.observation import OBS_DIM

__all__ = ["CompiledLaw", "CompiledPolicy", "LawError", "alarm_text", "check_law", "compiled_law_of", "fill_team_law_params"]


class LawError(ValueError):
    """A compiled law is malformed; the message names the field and what was expected."""


class CompiledLaw(NamedTuple):
    """A team controller as compiled functions over two vectors (see the module docstring)."""

    state: np.ndarray
    params: np.ndarray
    update: Any
    command: Any
    state_layout: Layout
    alarm_reasons: Mapping[int, str]

    def agent_states(self, n_agents: int) -> np.ndarray:
        """The agents' parts of the state, (N, A) view (row i: agent i's per-agent blocks)."""
        lay = self.state_layout
        return self.state[lay.fixed_size : lay.fixed_size + n_agents * lay.agent_size].reshape(n_agents, lay.agent_size)

    def alarm_text(self, code: int, t: float) -> str:
        """The wording of alarm ``code`` raised at time t [s]."""
        return alarm_text(self.alarm_reasons, code, t)


def alarm_text(reasons: Mapping[int, str], code: int, t: float) -> str:
    """The wording of a law's alarm ``code`` raised at time t [s] (``reasons``: its alarm_reasons)."""
    return f"at t = {t:.3f} s: {reasons.get(int(code), f'alarm {int(code)}')}"


def _vector(arr: Any, name: str) -> None:
    if not isinstance(arr, np.ndarray) or arr.dtype != np.float64 or arr.ndim != 1 or not arr.flags.c_contiguous:
        got = f"{type(arr).__name__} {getattr(arr, 'dtype', '')} shape {getattr(arr, 'shape', '?')}"
        raise LawError(f"CompiledLaw.{name} must be a C-contiguous float64 1-D array, got {got}")


def check_law(law: Any, n_agents: int) -> CompiledLaw:
    """``law`` if it is a well-formed :class:`CompiledLaw` for a team of ``n_agents``; else
    :class:`LawError` naming the field."""
    if not isinstance(law, CompiledLaw):
        raise LawError(f"compiled_law() must return a CompiledLaw or None, got {type(law).__name__}")
    _vector(law.state, "state")
    _vector(law.params, "params")
    for name in ("update", "command"):
        if not callable(getattr(law, name)):
            raise LawError(f"CompiledLaw.{name} must be a compiled function, got {getattr(law, name)!r}")
    lay = law.state_layout
    if not isinstance(lay, Layout):
        raise LawError(f"CompiledLaw.state_layout must be a Layout, got {type(lay).__name__}")
    if lay.size(n_agents) != law.state.shape[0]:
        raise LawError(f"CompiledLaw.state has {law.state.shape[0]} entries but its state_layout describes "
                       f"{lay.size(n_agents)} for {n_agents} agents")
    if not isinstance(law.alarm_reasons, Mapping) or any(
            not isinstance(c, (int, np.integer)) or c <= 0 or not isinstance(t, str) for c, t in law.alarm_reasons.items()):
        raise LawError("CompiledLaw.alarm_reasons must map positive int codes to str")
    return law


def compiled_law_of(policy: Any) -> CompiledLaw | None:
    """The policy's checked compiled law, or None if it has none (a plain-Python policy)."""
    get = getattr(policy, "compiled_law", None)
    law = get() if callable(get) else None
    return None if law is None else check_law(law, len(policy.agents))


def fill_team_law_params(layout: Layout, params: np.ndarray, dt: float, team: Sequence[Any]) -> None:
    """Write a :func:`~coopmanip_env.compiled.control.team_buffer.team_law_params` vector: the
    period ``dt`` [s], then each agent's ``gains``, ``lo``, ``hi``, ``eps`` (attributes of the
    members of ``team``, in agent order)."""
    layout.view(params, "dt")[:] = dt
    for i, a in enumerate(team):
        for name in ("gains", "lo", "hi", "eps"):
            layout.view(params, name, agent=i)[:] = getattr(a, name)


class CompiledPolicy(ScriptedPolicy):
    """A :class:`~controllers.base.ScriptedPolicy` whose step is a compiled law.

    A subclass provides

    - ``law_kernels``: the class attribute ``(update, command)`` (module-level compiled functions);
    - ``alarm_reasons``: the class attribute ``{code: text}``;
    - :meth:`_layouts` (the state and params layouts for n agents), :meth:`_init_params` (fill the
      constants) and :meth:`_reset_state` (the state at reset, from the first observations);
    - optionally :meth:`_bind` (build views of the vectors, e.g. per-agent objects), :meth:`_restored`
      (re-derive Python attributes from the step count after a copy) and :meth:`_init_args` (its
      constructor's keyword arguments, if it takes more than ``agents, dt, prior``).

    Then ``policy(observations)`` is one compiled call (``law_step`` of
    :func:`coopmanip_env.compiled.control.closed_loop.law_loop`: update, then command, on the
    policy's own vectors); the runner calls the same two functions in its compiled loop.
    ``copy.deepcopy`` and ``pickle`` give an independent object that continues bit for bit
    (rebuilt from its constructor's arguments, then its state vector and step count copied).
    """

    law_kernels: ClassVar[tuple[Any, Any]]
    alarm_reasons: ClassVar[Mapping[int, str]] = {}

    def __init__(self, agents: Sequence[str], dt: float, prior: Prior) -> None:
        super().__init__(agents, dt, prior)
        n = len(self.agents)
        self.state_layout, self.params_layout = self._layouts(n)
        self._state = self.state_layout.zeros(n)
        self._params = self.params_layout.zeros(n)
        self._obs = np.zeros((n, OBS_DIM))  # the observation rows of the current call
        self._u_shape = (n, 6)
        self._who = type(self).__name__
        self._calls = 0  # control steps since reset: the k of the next update
        self._first_alarm: tuple[int, int] | None = None  # (code, step) of the first alarm since reset
        self._was_reset = False
        self._law_step: Any = None
        self._bind()
        self._init_params(self._params)

    # -- what a subclass provides ------------------------------------------------------------
    def _layouts(self, n: int) -> tuple[Layout, Layout]:
        """(state layout, params layout) for n agents."""
        raise NotImplementedError

    def _init_params(self, params: np.ndarray) -> None:
        """Fill the constant vector (zeros on entry)."""
        raise NotImplementedError

    def _reset_state(self, state: np.ndarray, obs: np.ndarray) -> None:
        """Write the state at reset from the first observations ``obs`` (N, OBS_DIM)."""
        raise NotImplementedError

    def _bind(self) -> None:
        """Build the views of the state and params vectors that the object exposes (none here);
        called by ``__init__`` before :meth:`_init_params`."""

    def _restored(self) -> None:
        """Re-derive what depends on the step count after a copy or unpickling (nothing here)."""

    def _init_args(self) -> dict:
        """The constructor's keyword arguments that rebuild this object (copies, pickling)."""
        return {"agents": list(self.agents), "dt": self.dt, "prior": self.prior}

    # -- the protocol ---------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """The law's whole state vector (the object's own: writing to it changes the policy)."""
        return self._state

    @property
    def params(self) -> np.ndarray:
        """The law's constant vector (the object's own)."""
        return self._params

    @property
    def steps(self) -> int:
        """Control steps taken since reset (the k of the next update)."""
        return self._calls

    def agent_states(self) -> np.ndarray:
        """The agents' parts of the state (N, A), a view (one row per agent)."""
        lay = self.state_layout
        n = len(self.agents)
        return self._state[lay.fixed_size : lay.fixed_size + n * lay.agent_size].reshape(n, lay.agent_size)

    def compiled_law(self) -> CompiledLaw | None:
        """The law on this policy's own state and params vectors (see the module docstring)."""
        update, command = self.law_kernels
        return CompiledLaw(self._state, self._params, update, command, self.state_layout, dict(self.alarm_reasons))

    def continue_after(self, steps: int, first_alarm: tuple[int, int] | None) -> None:
        """Take note of a compiled run of this policy's law on its own state: ``steps`` control
        steps (calls of update and command) since reset, and the run's first alarm (code, step)
        or None. The next call continues from there."""
        self._calls = int(steps)
        if self._first_alarm is None and first_alarm is not None:
            self._first_alarm = (int(first_alarm[0]), int(first_alarm[1]))

    @property
    def alarm(self) -> str | None:
        """The first alarm since reset (the step's time and the law's reason), or None."""
        if self._first_alarm is None:
            return None
        code, k = self._first_alarm
        return alarm_text(self.alarm_reasons, code, k * self.dt)

    # -- the policy -----------------------------------------------------------------------------
    def reset(self, observations: dict, infos: dict | None = None) -> None:
        """Start an episode: the state from the first observations (:meth:`_reset_state`), step 0."""
        obs = self._stack(observations)
        self._state[:] = 0.0  # nothing of the last episode survives a reset
        self._reset_state(self._state, obs)
        self._calls = 0
        self._first_alarm = None
        self._was_reset = True

    def __call__(self, observations: dict) -> dict:
        """One control step: the law's update (step k) and command, one compiled call."""
        step = self._law_step
        if step is None:  # before reset, the first call (the law's step is loaded), or no compiled law
            return self._call_without_step(observations)
        u = np.empty(self._u_shape)
        rows = observation_rows(observations, self.agents, self._who)
        code = -1 if rows is None else step(self._state, self._params, rows, self._obs, u, self._calls)
        if code < 0:
            # not float64 arrays (converted here) or a bad shape (the error names the agent)
            obs = stack_observations_into(observations, self.agents, self._obs, self._who)
            update, command = self.law_kernels
            a = update(self._state, self._params, obs, self._calls)
            c = command(self._state, self._params, obs, u)
            code = a if a != 0 else c
        if code != 0 or self._calls == 0:
            self._count_step(code)
        else:  # the common case, without a method call: this is the user loop's hot path
            self._calls += 1
        # u has one row per agent by construction; zip's strict check costs ~0.5 us a step here
        return dict(zip(self.agents, u))  # noqa: B905

    def _call_without_step(self, observations: dict) -> dict:
        if not self._was_reset:
            raise RuntimeError(f"{self._who}: call reset(observations, infos) before the first step")
        if self.compiled_law() is None:
            return self._python_step(observations)
        self._law_step = law_loop(*self.law_kernels).law_step
        return self(observations)

    def _python_step(self, observations: dict) -> dict:
        """The step of a policy whose ``compiled_law()`` is None (a subclass that can have none
        implements it, and calls :meth:`_count_step`)."""
        raise NotImplementedError(f"{self._who} has no compiled law and no Python step")

    def _count_step(self, code: int) -> None:
        """Book-keeping after a step: its alarm code (0: none) and the step count."""
        if code != 0 and self._first_alarm is None:
            self._first_alarm = (int(code), self._calls)
        self._calls += 1
        if self._calls == 1:
            self._first_step_taken()

    def _first_step_taken(self) -> None:
        """Called once per episode, after its first step (nothing here)."""

    # -- copies ---------------------------------------------------------------------------------
    def __getstate__(self) -> dict:
        return {"init": self._init_args(), "state": self._state.copy(), "params": self._params.copy(),
                "calls": self._calls, "first_alarm": self._first_alarm, "was_reset": self._was_reset}

    def __setstate__(self, saved: dict) -> None:
        # rebuilt by the constructor (every view of the vectors is made afresh), then the vectors'
        # contents copied in: sharing between the views survives, which a field-by-field copy breaks
        type(self).__init__(self, **saved["init"])
        self._state[:] = saved["state"]
        self._params[:] = saved["params"]
        self._calls = saved["calls"]
        self._first_alarm = saved["first_alarm"]
        self._was_reset = saved["was_reset"]
        self._restored()
