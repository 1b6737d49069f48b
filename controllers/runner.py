"""Closed-loop simulation of a scenario with a scripted controller, in one compiled loop.

:func:`simulate` replays exactly what the public API does (``env.reset(seed)``, then
``env.step(policy(obs))`` until the episode ends) but runs the plant step and every agent's
controller kernels inside one numba loop: same arithmetic, same noise stream, same
termination rules, hence bit-identical results (a test checks this), at a fraction of the cost.
:func:`simulate_api` is the same run through the public Python API, for checking and for
controllers that have no compiled loop. :func:`simulate_batch` runs many seeds in one compiled
call; each run is :func:`_run`, the function :func:`simulate` calls, so a seed's result does not
depend on the batch it ran in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from controllers.base import Prior, ScriptedPolicy
from coopmanip_env.compiled.control.direct import DIVERGENCE_REASONS
from controllers.direct import DirectAdaptiveController, DirectGains
from coopmanip_env.compiled.control.direct import THETA as THETA_DIRECT
from coopmanip_env.compiled.control.indirect import THETA as THETA_INDIRECT
from controllers.indirect import IndirectAdaptiveController
from controllers.nominal import NominalController
from coopmanip_env._threads import ChunkRunner, thread_count
from coopmanip_env.env import CoopManipEnv
from coopmanip_env.metrics import MetricsRecorder, compute_metrics
from coopmanip_env.observation import OBS
from coopmanip_env.compiled.plant import pack_faults, pack_params
from coopmanip_env.scenario import ScenarioConfig, make_scenario
from coopmanip_env.compiled.control.closed_loop import (KIND_INDIRECT, KIND_DIRECT, _run, _batch)

#: termination codes of the compiled loop, and their reasons
_REASONS = {
    0: None,
    1: "non-finite state (the simulation diverged)",
    2: "position error exceeds max_position_error",
    3: "speed exceeds max_speed",
    4: "the controller produced a non-finite command",
}

_U = OBS.slices["u"]


@dataclass
class RunResult:
    """Outcome of one closed-loop run: metrics (SPEC 7), divergence and per-step traces.

    traces: ``t`` (T,), ``position_error`` (T,) [m], ``orientation_error`` (T,),
    ``commanded``/``produced``/``delivered`` (T, N, 6), ``controller_state`` (T, N, S) (each agent's whole state vector ``s``: for the indirect
    controller [xi, theta^, lambda^, rho^], for the direct one [theta^, r^]), ``theta_hat`` (T, N, 10) (each agent's
    inertial estimate), ``p_error`` (T, 3) — sample k is the state after step k.
    """

    scenario: str
    controller: str
    seed: int
    metrics: dict
    diverged: bool
    reason: str | None
    steps: int
    traces: dict = field(default_factory=dict, repr=False)
    #: the controller's own alarm (direct: an agent's estimates escaped and were frozen)
    controller_alarm: str | None = None

    def record(self) -> dict:
        """One tidy record (JSON-friendly) of this run (NaN metrics if no step was taken)."""
        m = dict.fromkeys(("position_error_mm", "orientation_error", "orientation_error_1e3", "fuel_force", "fuel_torque",
                           "max_position_error_mm", "duration"), float("nan"))
        m.update(self.metrics)
        return {
            "scenario": self.scenario,
            "controller": self.controller,
            "seed": self.seed,
            "position_error_mm": m["position_error_mm"],
            "orientation_error": m["orientation_error"],
            "orientation_error_1e3": m["orientation_error_1e3"],
            "fuel_force": m["fuel_force"],
            "fuel_torque": m["fuel_torque"],
            "max_position_error_mm": m["max_position_error_mm"],
            "diverged": self.diverged,
            "reason": self.reason,
            "controller_alarm": self.controller_alarm,
            "duration": m["duration"],
            "steps": self.steps,
        }


#: Controllers by name: constructor from (env, prior, gains).
CONTROLLERS = {
    "indirect": lambda env, prior, gains: IndirectAdaptiveController.from_env(env, prior, gains=gains),
    "direct": lambda env, prior, gains: DirectAdaptiveController.from_env(env, prior, gains=gains or DirectGains(projection=True)),
    "direct-noproj": lambda env, prior, gains: DirectAdaptiveController.from_env(env, prior, gains=gains or DirectGains(projection=False)),
    "nominal": lambda env, prior, gains: NominalController.from_env(env, prior, gains=gains),
}


def make_controller(kind: str, env: Any, prior: Prior | None = None, gains: Any = None) -> ScriptedPolicy:
    """A controller by name (a key of :data:`CONTROLLERS`) built from the environment's public face."""
    if kind not in CONTROLLERS:
        raise ValueError(f"unknown controller {kind!r}; known: {sorted(CONTROLLERS)}")
    return CONTROLLERS[kind](env, prior, gains)


def _kind_code(ctrl: ScriptedPolicy) -> int:
    if isinstance(ctrl, IndirectAdaptiveController):
        return KIND_INDIRECT
    if isinstance(ctrl, DirectAdaptiveController):
        return KIND_DIRECT
    raise ValueError(f"no compiled loop for {type(ctrl).__name__}; use simulate_api")


def _controller_arrays(ctrl: ScriptedPolicy) -> tuple:
    team = ctrl.team
    S = np.stack([a.s for a in team])
    G = np.stack([a.gains for a in team])
    LO = np.stack([a.lo for a in team])
    HI = np.stack([a.hi for a in team])
    EPS = np.stack([a.eps for a in team])
    return S, G, LO, HI, EPS


def _prepare(scenario: ScenarioConfig | str, controller: str, seed: int, prior: Prior | None, gains: Any, overrides: dict) -> dict:
    """Everything one compiled run needs: env.reset(seed) done, controller built and reset."""
    env = CoopManipEnv(make_scenario(scenario, **overrides))
    cfg = env.config
    if env._traj_params.shape[0] == 0:
        raise ValueError("the compiled runner needs the built-in Lemniscate trajectory; use simulate_api for others")
    if cfg.action_mode != "raw":
        raise ValueError("scripted controllers need action_mode='raw'")
    obs, infos = env.reset(seed=seed)
    ctrl = make_controller(controller, env, prior, gains)
    ctrl.reset(obs, infos)
    S, G, LO, HI, EPS = _controller_arrays(ctrl)
    return dict(
        env=env, cfg=cfg, ctrl=ctrl, kind=_kind_code(ctrl), seed=seed, params=pack_params(cfg), faults=pack_faults(cfg),
        x=env._x, lam=env._lam, next_fault=env._next_fault, noise=env.noise_sequence(env.max_steps),
        obs0=np.stack([obs[a] for a in env.possible_agents]), S=S, G=G, LO=LO, HI=HI, EPS=EPS,
    )


def _theta_slice(ctrl: ScriptedPolicy) -> slice:
    """Where theta^_i sits in an agent's state vector ``s`` (indirect: after xi; direct: first)."""
    return THETA_INDIRECT if isinstance(ctrl, IndirectAdaptiveController) else THETA_DIRECT


def _result(job: dict, steps: int, code: int, frozen: np.ndarray, perr: np.ndarray, serr: np.ndarray, cmd: np.ndarray,
            wrench: np.ndarray, state: np.ndarray) -> RunResult:
    cfg = job["cfg"]
    n = cfg.n_agents
    alarm = None
    raised = [(int(frozen[i, 1]), i) for i in range(n) if frozen[i, 0] != 0]
    if raised:
        k, i = min(raised)
        alarm = (f"agent {i} at t = {k * cfg.dt:.3f} s: {DIVERGENCE_REASONS.get(int(frozen[i, 0]), 'unknown')}; "
                 "adaptation frozen at the last accepted estimate")
    t = cfg.dt * np.arange(1, steps + 1)
    traces = {
        "t": t, "position_error": perr[:steps], "orientation_error": serr[:steps], "commanded": cmd[:steps],
        "produced": wrench[:steps, 0], "delivered": wrench[:steps, 1], "controller_state": state[:steps],
        "theta_hat": state[:steps, :, _theta_slice(job["ctrl"])],
    }
    metrics = compute_metrics(t, perr[:steps], serr[:steps], wrench[:steps, 1], cfg.dt) if steps else {}
    return RunResult(cfg.name, job["ctrl"].name, job["seed"], metrics, code != 0, _REASONS[code], steps, traces, alarm)


def simulate(
    scenario: ScenarioConfig | str,
    controller: str = "indirect",
    seed: int = 0,
    prior: Prior | None = None,
    gains: Any = None,
    **overrides: Any,
) -> RunResult:
    """Run one episode in the compiled loop; returns metrics, divergence and traces."""
    job = _prepare(scenario, controller, seed, prior, gains, overrides)
    n_steps = job["noise"].shape[0]
    n = job["cfg"].n_agents
    perr = np.zeros(n_steps)
    serr = np.zeros(n_steps)
    cmd = np.zeros((n_steps, n, 6))
    wrench = np.zeros((n_steps, 2, n, 6))
    state = np.zeros((n_steps, n, job["S"].shape[1]))
    frozen = np.zeros((n, 2), dtype=np.int64)
    steps, code = _run(
        job["kind"], job["params"], job["x"], job["lam"], job["next_fault"], *job["faults"], job["noise"], job["obs0"],
        job["S"], job["G"], job["LO"], job["HI"], job["EPS"], frozen, perr, serr, cmd, wrench, state,
    )
    return _result(job, steps, code, frozen, perr, serr, cmd, wrench, state)


def _pad_faults(schedules: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack fault schedules of different lengths; padding events at t = inf never fire."""
    F = max(len(t) for t, _a, _l in schedules)
    R = len(schedules)
    ft = np.full((R, F), np.inf)
    fa = np.zeros((R, F), dtype=np.int64)
    fl = np.ones((R, F, 6))
    for r, (t, a, l) in enumerate(schedules):
        ft[r, : len(t)] = t
        fa[r, : len(t)] = a
        fl[r, : len(t)] = l
    return ft, fa, fl


def simulate_batch(
    scenario: ScenarioConfig | str,
    controller: str = "indirect",
    seeds: Sequence[int] = (0,),
    prior: Prior | None = None,
    gains: Any = None,
    parallel: bool | int = False,
    **overrides: Any,
) -> list[RunResult]:
    """:func:`simulate` for every seed in one compiled call (a loop over the runs inside numba,
    each run :func:`_run`, the same function ``simulate`` calls): ``[simulate(scenario, controller,
    seed=s, ...) for s in seeds]``, identical run by run.

    ``parallel=True`` (one thread per CPU) or ``parallel=k`` splits the runs into contiguous
    chunks, one thread each (:class:`coopmanip_env._threads.ChunkRunner`); results are identical.
    Memory: the traces of every run are kept (about 24 MB per 260 s paper run with 4 agents).
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    jobs = [_prepare(scenario, controller, s, prior, gains, overrides) for s in seeds]
    R = len(jobs)
    n = jobs[0]["cfg"].n_agents
    n_steps = jobs[0]["noise"].shape[0]
    kind = jobs[0]["kind"]
    stack = {key: np.stack([j[key] for j in jobs]) for key in ("params", "x", "lam", "next_fault", "noise", "obs0", "S", "G", "LO", "HI", "EPS")}
    ft, fa, fl = _pad_faults([j["faults"] for j in jobs])
    perr = np.zeros((R, n_steps))
    serr = np.zeros((R, n_steps))
    cmd = np.zeros((R, n_steps, n, 6))
    wrench = np.zeros((R, n_steps, 2, n, 6))
    state = np.zeros((R, n_steps, n, stack["S"].shape[2]))
    frozen = np.zeros((R, n, 2), dtype=np.int64)
    steps = np.zeros(R, dtype=np.int64)
    codes = np.zeros(R, dtype=np.int64)
    runner = ChunkRunner(_batch, R, thread_count(parallel))
    runner(kind, stack["params"], stack["x"], stack["lam"], stack["next_fault"], ft, fa, fl, stack["noise"], stack["obs0"],
           stack["S"], stack["G"], stack["LO"], stack["HI"], stack["EPS"], frozen, perr, serr, cmd, wrench, state, steps, codes)
    runner.close()
    return [_result(j, int(steps[r]), int(codes[r]), frozen[r], perr[r], serr[r], cmd[r], wrench[r], state[r]) for r, j in enumerate(jobs)]


def simulate_api(
    scenario: ScenarioConfig | str,
    controller: str | ScriptedPolicy = "indirect",
    seed: int = 0,
    prior: Prior | None = None,
    gains: Any = None,
    **overrides: Any,
) -> RunResult:
    """The same run through the public API: ``env.step(policy(obs))`` in a Python loop."""
    env = CoopManipEnv(make_scenario(scenario, **overrides))
    obs, infos = env.reset(seed=seed)
    ctrl = make_controller(controller, env, prior, gains) if isinstance(controller, str) else controller
    ctrl.reset(obs, infos)
    rec = MetricsRecorder(env.dt)
    states = []
    reason = None
    steps = 0
    while env.agents:
        actions = ctrl(obs)
        if not all(np.all(np.isfinite(a)) for a in actions.values()):
            reason = _REASONS[4]  # as the compiled loop: a divergence to report, not an ActionError
            break
        obs, rewards, terms, truncs, infos = env.step(actions)
        rec.record(infos)
        if hasattr(ctrl, "team"):
            states.append(np.stack([a.s.copy() for a in ctrl.team]))
        steps += 1
        reason = next(iter(infos.values())).get("termination_reason")
    arrays = rec.as_arrays()
    traces = dict(arrays)
    if states:
        traces["controller_state"] = np.stack(states)
        traces["theta_hat"] = traces["controller_state"][:, :, _theta_slice(ctrl)]
    alarm = getattr(ctrl, "divergence_reason", None)
    metrics = rec.metrics() if steps else {}
    return RunResult(env.config.name, ctrl.name, seed, metrics, reason is not None, reason, steps, traces, alarm)
