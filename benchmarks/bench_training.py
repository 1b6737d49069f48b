"""Environment steps per second during SB3 PPO training (2 cores), both adapters and a reference.

    python benchmarks/bench_training.py [--timesteps 20000] [--threads 1]

Measured the same way for every case: ``model.learn(T)`` wall time after a warm-up (environment
compiled, policy built, one update), ``T / time`` learner samples per second, with SB3's PPO
defaults (``MlpPolicy`` 64x64, 10 epochs) except ``n_steps=256`` per env and ``batch_size=256``
(so that T covers several updates), one torch thread. Cases:

- ``centralized``: 8 :class:`baselines.adapters.CentralizedEnv` in a ``DummyVecEnv`` (one
  sample = one environment step of the whole team);
- ``shared``: :class:`baselines.adapters.SharedPolicyVecEnv` with 2 copies (8 slots; one
  environment step gives N = 4 samples, so environment steps/s = samples/s / 4);
- ``Pendulum-v1``: Gymnasium's pendulum, 4 envs (``make_vec_env``), for reference.

The coopmanip cases use the shipped training interface (control period 0.1 s, 10 RK4 sub-steps).
"""

from __future__ import annotations

import argparse
import time


def _bench(make_env, timesteps: int, n_steps: int = 256):
    from stable_baselines3 import PPO

    venv = make_env()
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=256, seed=0, device="cpu", verbose=0)
    model.learn(n_steps * venv.num_envs)  # warm-up: numba compilation, first update
    t0 = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    dt = time.perf_counter() - t0
    venv.close()
    return timesteps / dt, venv.num_envs


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=20_000)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from baselines.adapters import ERROR_FIELDS, CentralizedEnv, SharedPolicyVecEnv

    torch.set_num_threads(a.threads)
    iface = {"dt": 0.1, "physics_substeps": 10, "duration": 40.0}
    cases = {
        "centralized (8 envs)": (lambda: DummyVecEnv([lambda: CentralizedEnv("paper-1", fields=ERROR_FIELDS, **iface)] * 8), 1),
        "shared (2 copies = 8 slots)": (lambda: SharedPolicyVecEnv("paper-1", 2, seed=0, fields=ERROR_FIELDS, **iface), 4),
        "Pendulum-v1 (4 envs)": (lambda: make_vec_env("Pendulum-v1", n_envs=4, seed=0), 1),
    }
    print(f"SB3 PPO, {a.timesteps} learner samples per case, torch threads = {a.threads}")
    print(f"{'case':30s} {'samples/s':>10s} {'env steps/s':>12s}")
    for name, (make, per_step) in cases.items():
        sps, _ = _bench(make, a.timesteps)
        print(f"{name:30s} {sps:10.0f} {sps / per_step:12.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
