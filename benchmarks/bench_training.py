"""Environment steps per second during SB3 PPO training (2 cores): the training VecEnv, a per-env reference, Pendulum.

    python benchmarks/bench_training.py [--timesteps 20000] [--threads 1]

Measured the same way for every case: ``model.learn(T)`` wall time after a warm-up (environment
compiled, policy built, one update), ``T / time`` learner samples per second, with SB3's PPO
defaults (``MlpPolicy`` 64x64, 10 epochs) except ``n_steps=256`` per env and ``batch_size=256``
(so that T covers several updates), one torch thread. Cases:

- ``batched centralized``: :class:`baselines.rl.vec_env.CoopManipVecEnv`, 8 copies in one
  compiled call (one sample = one environment step of the whole team): what ``coopmanip train``
  uses;
- ``batched shared``: the same face in ``shared`` mode with 2 copies (8 slots; one environment
  step gives N = 4 samples, so environment steps/s = samples/s / 4);
- ``DummyVecEnv(CentralizedEnv) x 8``: 8 PettingZoo environments stepped one by one (the
  Python path the batched face replaces), for reference;
- ``Pendulum-v1``: Gymnasium's pendulum, 4 envs (``make_vec_env``), for reference.

The coopmanip cases use the training interface of :mod:`baselines.hyperparams` (control period,
sub-steps, episode length, observation fields, shaping).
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

    from baselines.hyperparams import run_config
    from baselines.rl.centralized import CentralizedEnv
    from baselines.rl.train import env_kwargs
    from baselines.rl.vec_env import CoopManipVecEnv

    torch.set_num_threads(a.threads)
    kw = env_kwargs(run_config("ppo", "paper-1")["env"])
    kw.pop("randomization")
    cases = {
        "batched centralized (8 copies)": (lambda: CoopManipVecEnv("paper-1", 8, seed=0, **kw), 1),
        "batched shared (2 copies = 8 slots)": (lambda: CoopManipVecEnv("paper-1", 2, mode="shared", seed=0, **kw), 4),
        "DummyVecEnv(CentralizedEnv) x 8": (lambda: DummyVecEnv([lambda: CentralizedEnv("paper-1", **kw)] * 8), 1),
        "Pendulum-v1 (4 envs)": (lambda: make_vec_env("Pendulum-v1", n_envs=4, seed=0), 1),
    }
    print(f"SB3 PPO, {a.timesteps} learner samples per case, torch threads = {a.threads}")
    print(f"{'case':38s} {'samples/s':>10s} {'env steps/s':>12s}")
    for name, (make, per_step) in cases.items():
        sps, _ = _bench(make, a.timesteps)
        print(f"{name:38s} {sps:10.0f} {sps / per_step:12.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
