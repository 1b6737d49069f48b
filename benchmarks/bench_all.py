"""Every performance number of the project in one table (and benchmarks/results.json).

    python benchmarks/bench_all.py [--quick] [--no-ppo] [--no-cold] [--parallel] [--json PATH]

Measured (wall clock; medians over repetitions, with the spread where it says so):

1. one PettingZoo ``step()`` of paper-1 with N = 4 (median, p10, p90) [us];
2. the batched environment (coopmanip_env.vector.BatchedCoopManip): env-steps/s for
   B = 1, 64, 1024, 4096 copies (one compiled call per batch step), on one thread ("serial")
   and on one thread per CPU ("parallel", BatchedCoopManip(parallel=True));
3. closed-loop real-time factor (simulated s / wall s) of scenario 3 (paper-3) with the indirect
   and the direct controller: through the public API (the user's loop
   ``obs = env.step(policy(obs))``, and controllers.runner.simulate_api, which also records the
   metrics and traces), the compiled runner (simulate) and the batched compiled runner
   (simulate_batch), per core;
4. stable-baselines3 PPO training steps/s on the batched env (baselines.rl.vec_env.CoopManipVecEnv,
   centralized, the full observation) and on Pendulum-v1 (same PPO settings, same number of
   parallel environments);
5. first call: ``python -c "import coopmanip_env"``, and import + construct + reset + first step
   in a fresh process, with the numba cache as found (cached) and with an empty temporary
   NUMBA_CACHE_DIR (cold: everything compiled);
6. peers measured the same way: a plain-numpy RK4 step of one 6-DoF rigid body with 4 wrenches
   (written below, the "numpy peer"; one body per call, and 1024 bodies per call), and VMAS
   ``transport`` with 4 agents (B = 1 ... 4096) if ``import vmas`` works (e.g.
   ``pip install --target /tmp/vmas_site vmas==1.5.2`` and ``PYTHONPATH=/tmp/vmas_site``).

Targets of the "fast core" issue are printed beside the numbers; they are reported, never asserted.
The machine is shared: numbers are noisy, compare medians from the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from bench_step import FIRST_CALL, step_times  # noqa: E402  (the single-step benchmark, reused)

TARGETS = {
    "pettingzoo_step_us": ("<=", 20.0),
    "batched_steps_per_s_B4096": (">=", 2_000_000.0),
    "rtf_api_indirect": (">=", 200.0),
    "rtf_batch_per_core_indirect": (">=", 5000.0),
    "ppo_ratio_vs_pendulum": (">=", 1.0),
}


def _median_spread(ts: np.ndarray) -> dict:
    p10, p50, p90 = np.percentile(ts, [10, 50, 90])
    return {"median": float(p50), "p10": float(p10), "p90": float(p90), "n": len(ts)}


# ------------------------------------------------------------------------------------------
# 1. PettingZoo step
# ------------------------------------------------------------------------------------------
def bench_pettingzoo_step(n_steps: int, seed: int = 0) -> dict:
    """One PettingZoo step, N = 4: the measurement of bench_step.py (one definition)."""
    return _median_spread(step_times(n_steps, 500, seed) * 1e6)


# ------------------------------------------------------------------------------------------
# 2. batched environment
# ------------------------------------------------------------------------------------------
def bench_batched(sizes: tuple, parallel: bool, budget_s: float) -> dict:
    try:
        from coopmanip_env.vector import BatchedCoopManip
    except ImportError:
        return {"skipped": "coopmanip_env.vector not available"}
    out = {}
    for B in sizes:
        core = BatchedCoopManip("paper-1", B, parallel=parallel)
        core.reset(seed=0)
        rng = np.random.default_rng(0)
        a = 0.05 * rng.standard_normal((B, 4 * 6))
        core.step(a)  # compile / warm
        ts = []
        t_end = time.perf_counter() + budget_s
        while time.perf_counter() < t_end or len(ts) < 5:
            t0 = time.perf_counter()
            core.step(a)
            ts.append(time.perf_counter() - t0)
        ts = np.array(ts)
        med = float(np.median(ts))
        out[B] = {"steps_per_s": B / med, "step_us": med * 1e6, "p10_steps_per_s": B / float(np.percentile(ts, 90)),
                  "p90_steps_per_s": B / float(np.percentile(ts, 10)), "repeats": len(ts)}
    return out


# ------------------------------------------------------------------------------------------
# 3. closed loop
# ------------------------------------------------------------------------------------------
def _user_loop(ctrl_name: str, seed: int, duration: float) -> float:
    """Wall time of the loop a user writes: ``obs = env.step(policy(obs))`` until the episode ends."""
    from controllers.runner import make_controller
    from coopmanip_env.env import CoopManipEnv

    env = CoopManipEnv("paper-3", duration=duration)
    policy = make_controller(ctrl_name, env)
    t0 = time.perf_counter()
    obs, infos = env.reset(seed=seed)
    policy.reset(obs, infos)
    while env.agents:
        obs, _r, _te, _tr, infos = env.step(policy(obs))
    return time.perf_counter() - t0


def _median_wall(run, reps: int) -> float:
    """Median wall time [s] of ``run(rep)`` over rep = 0 .. reps - 1 (e.g. one seed each)."""
    ts = []
    for rep in range(reps):
        t0 = time.perf_counter()
        run(rep)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def _rtf(sim_s: float, wall_s: float) -> dict:
    return {"rtf": sim_s / wall_s, "sim_s": sim_s, "wall_s": wall_s}


def bench_closed_loop(controllers: tuple, api_duration: float, compiled_duration: float, batch_seeds: int,
                      parallel: bool) -> dict:
    from controllers import runner
    from coopmanip_env._threads import thread_count

    out = {}
    for ctrl in controllers:
        runner.simulate("paper-3", ctrl, seed=0, duration=0.5)  # compile / load
        runner.simulate_api("paper-3", ctrl, seed=0, duration=0.5)
        runner.simulate_batch("paper-3", ctrl, seeds=[0, 1], duration=0.5, parallel=parallel)
        res = {
            "api": _rtf(api_duration, float(np.median([_user_loop(ctrl, rep, api_duration) for rep in range(3)]))),
            "api_recorded": _rtf(api_duration, _median_wall(
                lambda rep, ctrl=ctrl: runner.simulate_api("paper-3", ctrl, seed=rep, duration=api_duration), 3)),
            "compiled": _rtf(compiled_duration, _median_wall(
                lambda rep, ctrl=ctrl: runner.simulate("paper-3", ctrl, seed=rep, duration=compiled_duration), 3)),
        }
        wall = _median_wall(lambda rep, ctrl=ctrl: runner.simulate_batch("paper-3", ctrl, seeds=list(range(batch_seeds)),
                                                                         duration=compiled_duration, parallel=parallel), 2)
        cores = thread_count(parallel)
        batch = _rtf(batch_seeds * compiled_duration, wall)
        batch.update(rtf_per_core=batch["rtf"] / cores, seeds=batch_seeds, sim_s=compiled_duration, cores=cores)
        res["batch"] = batch
        out[ctrl] = res
    return out


# ------------------------------------------------------------------------------------------
# 4. SB3 PPO
# ------------------------------------------------------------------------------------------
def bench_ppo(total_steps: int, n_envs: int) -> dict:
    try:
        import stable_baselines3  # noqa: F401
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env
    except ImportError as exc:
        return {"skipped": f"stable-baselines3 not available ({exc})"}
    from baselines.rl.features import FULL_FIELDS
    from baselines.rl.vec_env import CoopManipVecEnv

    torch.set_num_threads(1)
    n_steps = max(8, total_steps // (2 * n_envs))  # two rollouts
    kw = dict(n_steps=n_steps, batch_size=64, n_epochs=10, seed=0, device="cpu", verbose=0)

    def run(make) -> float:
        venv = make()
        model = PPO("MlpPolicy", venv, **kw)
        model.learn(n_steps * n_envs)  # warm-up rollout (compilation, torch init)
        t0 = time.perf_counter()
        model.learn(total_steps, reset_num_timesteps=False)
        return total_steps / (time.perf_counter() - t0)

    def make_ours() -> CoopManipVecEnv:
        # the environment's own observation, normalized actions (the RL interface), 500-step episodes
        return CoopManipVecEnv("paper-1", n_envs, fields=FULL_FIELDS, max_cycles=500)

    ours = run(make_ours)
    pend = run(lambda: make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0))
    # the same learner on a VecEnv of the same spaces that computes nothing: what PPO itself costs
    null = run(lambda: _null_vec_env(make_ours()))
    return {"coopmanip_steps_per_s": ours, "pendulum_steps_per_s": pend, "null_env_steps_per_s": null, "ratio": ours / pend,
            "simulator_share": 1.0 - ours / null, "total_steps": total_steps, "n_envs": n_envs, "n_steps": n_steps,
            "batch_size": 64, "n_epochs": 10}


def _null_vec_env(like):
    """An SB3 VecEnv with the spaces of ``like`` whose step returns zeros (500-step episodes)."""
    from stable_baselines3.common.vec_env import VecEnv

    class NullVecEnv(VecEnv):
        def __init__(self) -> None:
            super().__init__(like.num_envs, like.observation_space, like.action_space)
            self._obs = np.zeros((like.num_envs, *like.observation_space.shape), dtype=like.observation_space.dtype)
            self._t = 0

        def reset(self):
            self._t = 0
            return self._obs.copy()

        def step_async(self, actions) -> None:
            pass

        def step_wait(self):
            self._t += 1
            done = np.full(self.num_envs, self._t % 500 == 0)
            infos = [{"terminal_observation": self._obs[0].copy(), "TimeLimit.truncated": True} if d else {} for d in done]
            return self._obs.copy(), np.zeros(self.num_envs, dtype=np.float32), done, infos

        def close(self) -> None:
            pass

        def get_attr(self, attr_name, indices=None):
            return [None] * self.num_envs

        def set_attr(self, attr_name, value, indices=None) -> None:
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * self.num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * self.num_envs

    like.close()
    return NullVecEnv()


# ------------------------------------------------------------------------------------------
# 5. first call
# ------------------------------------------------------------------------------------------

FIRST_VECTOR_AND_RUNNER = r"""
import time
import numpy as np
t0 = time.perf_counter()
from coopmanip_env.vector import BatchedCoopManip
core = BatchedCoopManip("paper-1", 4); core.reset(seed=0); core.step(np.zeros((4, 24)))
t1 = time.perf_counter()
from controllers.runner import simulate
simulate("paper-3", "indirect", seed=0, duration=0.05)
t2 = time.perf_counter()
simulate("paper-3", "direct", seed=0, duration=0.05)
t3 = time.perf_counter()
print(f"{t1 - t0:.4f} {t2 - t1:.4f} {t3 - t2:.4f}")
"""


def _subprocess(code: str, cache_dir: str | None) -> list[float]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env, cwd=str(ROOT))
    return [float(v) for v in out.stdout.split()]


def bench_first_call(cold: bool) -> dict:
    out = {}
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        _subprocess("import coopmanip_env", None)
        ts.append(time.perf_counter() - t0)
    out["python_import_s"] = float(np.median(ts))  # interpreter start included
    imp, ctor, reset, step = _subprocess(FIRST_CALL, None)
    out["cached"] = {"import_s": imp, "construct_s": ctor, "reset_s": reset, "step_s": step,
                     "total_s": imp + ctor + reset + step}
    if cold:
        with tempfile.TemporaryDirectory() as tmp:
            imp, ctor, reset, step = _subprocess(FIRST_CALL, tmp)
            out["cold"] = {"import_s": imp, "construct_s": ctor, "reset_s": reset, "step_s": step,
                           "total_s": imp + ctor + reset + step}
            try:
                vec, ind, dire = _subprocess(FIRST_VECTOR_AND_RUNNER, tmp)
                out["cold"].update({"vector_env_s": vec, "runner_indirect_s": ind, "runner_direct_s": dire})
            except subprocess.CalledProcessError:
                out["cold"]["vector_env_s"] = None
    return out


# ------------------------------------------------------------------------------------------
# 6. peers
# ------------------------------------------------------------------------------------------
def _cross(a, b):
    """a x b for (..., 3) arrays (np.cross is several times slower on small arrays)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _mv(M, v):
    """M v for (..., 3, 3) and (..., 3)."""
    return np.einsum("...ij,...j->...i", M, v)


def _mtv(M, v):
    """M^T v for (..., 3, 3) and (..., 3)."""
    return np.einsum("...ji,...j->...i", M, v)


def _numpy_peer_derivative(x, m, r_b, Ic, Ic_inv, grasp, wrench):
    """Plain-numpy rigid body (the peer), as a numpy user writes it: state x (..., 13) =
    [p, q, v, w], 4 wrenches (..., 4, 6) at grasp points (4, 3); works for one body or a batch."""
    q = x[..., 3:7] / np.linalg.norm(x[..., 3:7], axis=-1, keepdims=True)
    w0, x0, y0, z0 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.stack([1 - 2 * (y0 * y0 + z0 * z0), 2 * (x0 * y0 - w0 * z0), 2 * (x0 * z0 + w0 * y0),
                  2 * (x0 * y0 + w0 * z0), 1 - 2 * (x0 * x0 + z0 * z0), 2 * (y0 * z0 - w0 * x0),
                  2 * (x0 * z0 - w0 * y0), 2 * (y0 * z0 + w0 * x0), 1 - 2 * (x0 * x0 + y0 * y0)], axis=-1)
    R = R.reshape(R.shape[:-1] + (3, 3))
    w = x[..., 10:13]
    fi = wrench[..., 0:3]
    f = fi.sum(axis=-2)
    arms = np.einsum("...ij,kj->...ki", R, grasp)  # R r_k
    t = wrench[..., 3:6].sum(axis=-2) + _cross(arms, fi).sum(axis=-2)
    c = _mv(R, r_b)
    t_c = t - _cross(c, f)
    wb = _mtv(R, w)
    wdot = _mv(R, _mv(Ic_inv, _mtv(R, t_c) - _cross(wb, _mv(Ic, wb))))
    vdot = f / m - _cross(wdot, c) - _cross(w, _cross(w, c))
    qv = x[..., 3:7]
    qdot = 0.5 * np.stack([-(w * qv[..., 1:]).sum(axis=-1),
                           qv[..., 0] * w[..., 0] + w[..., 1] * qv[..., 3] - w[..., 2] * qv[..., 2],
                           qv[..., 0] * w[..., 1] + w[..., 2] * qv[..., 1] - w[..., 0] * qv[..., 3],
                           qv[..., 0] * w[..., 2] + w[..., 0] * qv[..., 2] - w[..., 1] * qv[..., 1]], axis=-1)
    return np.concatenate([x[..., 7:10], qdot, vdot, wdot], axis=-1)


def _cross1(a, b):
    """a x b of two 3-vectors."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _numpy_peer_derivative1(x, m, r_b, Ic, Ic_inv, grasp, wrench):
    """The peer for one body (13,), written with @ and 3-vector arithmetic (faster than the
    batched form's einsum/stack on one body)."""
    q = x[3:7] / np.linalg.norm(x[3:7])
    w0, x0, y0, z0 = q
    R = np.array([[1 - 2 * (y0 * y0 + z0 * z0), 2 * (x0 * y0 - w0 * z0), 2 * (x0 * z0 + w0 * y0)],
                  [2 * (x0 * y0 + w0 * z0), 1 - 2 * (x0 * x0 + z0 * z0), 2 * (y0 * z0 - w0 * x0)],
                  [2 * (x0 * z0 - w0 * y0), 2 * (y0 * z0 + w0 * x0), 1 - 2 * (x0 * x0 + y0 * y0)]])
    w = x[10:13]
    f = wrench[:, 0:3].sum(axis=0)
    t = wrench[:, 3:6].sum(axis=0)
    for arm, fi in zip(grasp @ R.T, wrench[:, 0:3], strict=True):
        t = t + _cross1(arm, fi)
    c = R @ r_b
    t_c = t - _cross1(c, f)
    wb = R.T @ w
    wdot = R @ (Ic_inv @ (R.T @ t_c - _cross1(wb, Ic @ wb)))
    vdot = f / m - _cross1(wdot, c) - _cross1(w, _cross1(w, c))
    qv = x[3:7]
    qdot = 0.5 * np.array([-(w @ qv[1:]), qv[0] * w[0] + w[1] * qv[3] - w[2] * qv[2], qv[0] * w[1] + w[2] * qv[1] - w[0] * qv[3],
                           qv[0] * w[2] + w[0] * qv[2] - w[1] * qv[1]])
    return np.concatenate([x[7:10], qdot, vdot, wdot])


def _numpy_peer_rk4(x, dt, *args):
    deriv = _numpy_peer_derivative1 if x.ndim == 1 else _numpy_peer_derivative
    k1 = deriv(x, *args)
    k2 = deriv(x + 0.5 * dt * k1, *args)
    k3 = deriv(x + 0.5 * dt * k2, *args)
    k4 = deriv(x + dt * k3, *args)
    xn = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    xn[..., 3:7] /= np.linalg.norm(xn[..., 3:7], axis=-1, keepdims=True)
    return xn


def bench_numpy_peer(n_steps: int, batch: int = 1024) -> dict:
    """The numpy peer: one body per call (median us per step), and ``batch`` bodies per call
    (us per body-step). Only the RK4 step: no sensing, reference, faults or observations."""
    rng = np.random.default_rng(0)
    m = 100.0
    r_b = np.array([0.02, -0.015, -0.48])
    Ic = np.diag([17.0, 16.5, 17.1])
    Ic_inv = np.linalg.inv(Ic)
    grasp = rng.normal(size=(4, 3)) * 0.5
    wrench = 0.05 * rng.normal(size=(4, 6))
    x = np.zeros(13)
    x[3] = 1.0
    ts = np.empty(n_steps)
    for k in range(n_steps):
        t0 = time.perf_counter()
        x = _numpy_peer_rk4(x, 0.01, m, r_b, Ic, Ic_inv, grasp, wrench)
        ts[k] = time.perf_counter() - t0
    X = np.zeros((batch, 13))
    X[:, 3] = 1.0
    W = np.broadcast_to(wrench, (batch, 4, 6)).copy()
    tb = np.empty(max(5, n_steps // 200))
    for k in range(tb.shape[0]):
        t0 = time.perf_counter()
        X = _numpy_peer_rk4(X, 0.01, m, r_b, Ic, Ic_inv, grasp, W)
        tb[k] = (time.perf_counter() - t0) / batch
    return {"rk4_step_us": _median_spread(ts * 1e6), "batched_rk4_us_per_body": _median_spread(tb * 1e6), "batch": batch}


def bench_vmas(sizes: tuple, budget_s: float) -> dict:
    try:
        import torch
        import vmas
    except Exception as exc:  # not installed, or broken
        return {"skipped": f"vmas not importable ({type(exc).__name__}: {exc})"}
    torch.set_num_threads(1)
    out = {}
    for B in sizes:
        env = vmas.make_env("transport", num_envs=B, device="cpu", continuous_actions=True, seed=0, n_agents=4)
        env.reset()
        acts = [torch.zeros((B, 2)) for _ in env.agents]
        env.step(acts)
        ts = []
        t_end = time.perf_counter() + budget_s
        while time.perf_counter() < t_end or len(ts) < 5:
            t0 = time.perf_counter()
            env.step(acts)
            ts.append(time.perf_counter() - t0)
        med = float(np.median(ts))
        out[B] = {"steps_per_s": B / med, "step_us": med * 1e6, "repeats": len(ts)}
    return out


# ------------------------------------------------------------------------------------------
def _fmt(v, unit=""):
    if v is None:
        return "n/a"
    if isinstance(v, str):
        return v
    if abs(v) >= 1e5:
        return f"{v:,.0f}{unit}"
    if abs(v) >= 100:
        return f"{v:.0f}{unit}"
    return f"{v:.3g}{unit}"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter runs (noisier)")
    ap.add_argument("--no-ppo", action="store_true", help="skip the SB3 PPO comparison")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-compile subprocess (30-90 s)")
    ap.add_argument("--parallel", action="store_true", help="also measure the batch runner with parallel=True")
    ap.add_argument("--json", default=str(HERE / "results.json"),
                    help="where to write the results (default benchmarks/results.json)")
    args = ap.parse_args(argv)
    q = args.quick
    t_start = time.perf_counter()
    res: dict = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform(),
                             "processor": platform.processor() or platform.machine()},
                 "note": "wall clock on a shared machine: medians, noisy"}
    print("benchmarks (medians; shared machine, noisy)", flush=True)
    res["pettingzoo_step_us"] = bench_pettingzoo_step(5000 if q else 20000)
    print(f"  PettingZoo step: {res['pettingzoo_step_us']['median']:.1f} us", flush=True)
    sizes = (1, 64, 1024, 4096)
    # "parallel": one thread per CPU (BatchedCoopManip(parallel=True)), the way to use the machine
    res["batched"] = {"serial": bench_batched(sizes, False, 1.0 if q else 3.0),
                      "parallel": bench_batched(sizes, True, 1.0 if q else 3.0)}
    print("  batched env done", flush=True)
    res["closed_loop"] = bench_closed_loop(("indirect", "direct"), 5.0 if q else 20.0, 40.0 if q else 260.0, 2 if q else 4, False)
    if args.parallel:
        res["closed_loop_parallel_batch"] = {
            c: bench_closed_loop((c,), 1.0, 40.0 if q else 260.0, 2 if q else 4, True)[c]["batch"]
            for c in ("indirect", "direct")}
    print("  closed loop done", flush=True)
    res["ppo"] = {"skipped": "--no-ppo"} if args.no_ppo else bench_ppo(2048 if q else 4096, 8)
    print("  PPO done", flush=True)
    res["first_call"] = bench_first_call(not args.no_cold)
    res["peers"] = {"numpy_rk4": bench_numpy_peer(2000 if q else 10000), "vmas_transport": bench_vmas(sizes, 1.0 if q else 3.0)}
    res["wall_s"] = time.perf_counter() - t_start
    table = format_table(res)
    print()
    print(table)
    res["table"] = table
    pathlib.Path(args.json).write_text(json.dumps(res, indent=1, default=str))
    print(f"\nwritten {args.json}")
    return res


def format_table(res: dict) -> str:
    rows = []

    def row(name, value, target_key=None, extra=""):
        tgt = ""
        if target_key in TARGETS:
            op, t = TARGETS[target_key]
            ok = value is not None and not isinstance(value, str) and (value <= t if op == "<=" else value >= t)
            tgt = f"target {op} {_fmt(t)}: {'met' if ok else 'not met'}"
        rows.append((name, _fmt(value) if not isinstance(value, str) else value, tgt, extra))

    ps = res["pettingzoo_step_us"]
    row("PettingZoo step(), N=4 [us] (median)", ps["median"], "pettingzoo_step_us", f"p10 {ps['p10']:.1f}, p90 {ps['p90']:.1f}")
    peer = res["peers"]["numpy_rk4"]["rk4_step_us"]["median"]
    row("  numpy peer: one RK4 step, 4 wrenches [us]", peer, None, f"PettingZoo step / peer = {ps['median'] / peer:.2f}")
    if "batched_rk4_us_per_body" in res["peers"]["numpy_rk4"]:
        pb = res["peers"]["numpy_rk4"]["batched_rk4_us_per_body"]["median"]
        row(f"  numpy peer, {res['peers']['numpy_rk4']['batch']} bodies per call [us per body-step]", pb, None,
            f"= {1e6 / pb:,.0f} body-steps/s")
    for mode, data in res["batched"].items():
        if "skipped" in data:
            row(f"batched env ({mode})", data["skipped"])
            continue
        for B, d in data.items():
            key = "batched_steps_per_s_B4096" if (B == 4096 and mode == "parallel") else None
            row(f"batched env ({mode}), B={B} [env-steps/s]", d["steps_per_s"], key,
                f"{d['step_us']:.0f} us per batch step; numpy peer {1e6 / peer:,.0f}/s -> x{d['steps_per_s'] * peer / 1e6:.1f}")
    vm = res["peers"]["vmas_transport"]
    if "skipped" in vm:
        row("  VMAS transport", vm["skipped"])
    else:
        ours = res["batched"]["parallel"]  # VMAS uses every core too (torch threads)
        for B, d in vm.items():
            ratio = ours[B]["steps_per_s"] / d["steps_per_s"] if B in ours else float("nan")
            row(f"  VMAS transport, B={B} [env-steps/s]", d["steps_per_s"], None, f"ours / VMAS = {ratio:.2f}")
    for ctrl, d in res["closed_loop"].items():
        row(f"paper-3 {ctrl}: public API [x real time]", d["api"]["rtf"], "rtf_api_indirect" if ctrl == "indirect" else None,
            f"{d['api']['sim_s']:.0f} s simulated, loop obs = env.step(policy(obs))")
        if "api_recorded" in d:
            row(f"paper-3 {ctrl}: simulate_api [x real time]", d["api_recorded"]["rtf"], None,
                "the same loop + metrics and traces recorded")
        row(f"paper-3 {ctrl}: compiled simulate [x real time]", d["compiled"]["rtf"], None,
            f"{d['compiled']['sim_s']:.0f} s simulated")
        b = d["batch"]
        row(f"paper-3 {ctrl}: simulate_batch per core [x real time]", b["rtf_per_core"],
            "rtf_batch_per_core_indirect" if ctrl == "indirect" else None,
            f"{b['seeds']} seeds x {b['sim_s']:.0f} s, {b['cores']} core(s)")
    for ctrl, b in res.get("closed_loop_parallel_batch", {}).items():
        row(f"paper-3 {ctrl}: simulate_batch(parallel) [x real time]", b["rtf"], None, f"per core {b['rtf_per_core']:.0f}")
    ppo = res["ppo"]
    if "skipped" in ppo:
        row("SB3 PPO", ppo["skipped"])
    else:
        row("SB3 PPO on the batched env [steps/s]", ppo["coopmanip_steps_per_s"], None,
            f"{ppo['n_envs']} envs, {ppo['total_steps']} steps")
        row("SB3 PPO on Pendulum-v1 [steps/s]", ppo["pendulum_steps_per_s"], None, "same PPO settings")
        row("  ratio batched env / Pendulum", ppo["ratio"], "ppo_ratio_vs_pendulum")
        if "null_env_steps_per_s" in ppo:
            row("SB3 PPO on a null VecEnv of the same spaces [steps/s]", ppo["null_env_steps_per_s"], None,
                f"the simulator's share of training time: {100 * ppo['simulator_share']:.1f}%")
    fc = res["first_call"]
    row("python -c 'import coopmanip_env' [s]", fc["python_import_s"], None, "interpreter start included")
    c = fc["cached"]
    row("cached: import + construct + reset + 1st step [s]", c["total_s"], None,
        f"import {c['import_s']:.2f}, construct {c['construct_s']:.2f}, reset {c['reset_s']:.2f}, step {c['step_s']:.2f}")
    if "cold" in fc:
        c = fc["cold"]
        row("cold (empty NUMBA_CACHE_DIR): import..1st step [s]", c["total_s"], None,
            f"construct {c['construct_s']:.1f}, reset {c['reset_s']:.1f}, step {c['step_s']:.1f}")
        if c.get("vector_env_s") is not None:
            row("cold: + batched env first step [s]", c["vector_env_s"])
            row("cold: + compiled runner, indirect / direct [s]", f"{c['runner_indirect_s']:.1f} / {c['runner_direct_s']:.1f}")
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    w2 = max(len(r[2]) for r in rows)
    return "\n".join(f"{a:<{w0}}  {b:>{w1}}  {c_:<{w2}}  {d}" for a, b, c_, d in rows)


if __name__ == "__main__":
    main()
