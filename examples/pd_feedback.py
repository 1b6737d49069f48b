"""A short episode of scenario 1 driven by a simple PD feedback law, with metrics and one frame.

Each agent commands an equal share of one total wrench at P, moved to its own (nominal) grasp
point. The law uses only what an agent observes plus a rough prior (nominal mass and inertia);
it does not adapt, so it tracks with a visible error: the adaptive controllers do better.

    python examples/pd_feedback.py --duration 30 --out results/example
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

import coopmanip_env
from coopmanip_env.compiled.plant import tracking_errors
from coopmanip_env.metrics import MetricsRecorder
from coopmanip_env.observation import OBS
from coopmanip_env.scenario import grasp_points_on_faces


def pd_actions(obs: dict, grasp: np.ndarray, mass: float, inertia: float, kp: float = 0.5, kd: float = 1.5) -> dict:
    """Commanded wrench of every agent from its own observation (same law for each)."""
    actions = {}
    n = len(obs)
    for i, (name, o) in enumerate(obs.items()):
        f = OBS.unpack(o)
        pe, se, ve, we = tracking_errors(f["p"], f["R"], f["v"], f["w"], f["p_ref"], f["R_ref"], f["v_ref"], f["w_ref"])
        force = mass * (f["a_ref"] - kp * pe - kd * ve)
        torque = inertia * (f["alpha_ref"] - 2 * kp * se - kd * we)
        # share at P, moved to this agent's grasp point: t_i = T/N - (R r_i) x (F/N)
        arm = f["R"] @ grasp[i]
        actions[name] = np.concatenate([force / n, torque / n - np.cross(arm, force / n)])
    return actions


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-1")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds (default 30)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/example", help="folder for the rendered frame")
    args = ap.parse_args(argv)
    env = coopmanip_env.parallel_env(args.scenario, duration=args.duration, render_mode="rgb_array")
    # prior knowledge only: nominal 1 m cube of about 100 kg, grasps at the side-face centres
    grasp = grasp_points_on_faces(env.config.n_agents, 1.0, (0.0, 0.0, -0.5))
    obs, infos = env.reset(seed=args.seed)
    rec = MetricsRecorder(env.config.dt)
    while env.agents:
        obs, _rewards, _terms, _truncs, infos = env.step(pd_actions(obs, grasp, mass=90.0, inertia=15.0))
        rec.record(infos)
    m = rec.metrics()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    frame = env.render()
    import matplotlib.image

    matplotlib.image.imsave(out / "frame.png", frame)
    env.close()
    reason = next(iter(infos.values())).get("termination_reason", "none (ran to the end)")
    print(f"scenario {args.scenario}, {m['duration']:.1f} s, PD feedback, seed {args.seed}")
    print(f"  termination:            {reason}")
    print(f"  mean position error:    {m['position_error_mm']:.2f} mm")
    print(f"  mean orientation error: {m['orientation_error_1e3']:.3f} x 1e-3")
    print(f"  fuel force / torque:    {m['fuel_force']:.2f} N^2 s / {m['fuel_torque']:.3f} N^2 m^2 s")
    print(f"  frame saved to {out / 'frame.png'}")
    return m


if __name__ == "__main__":
    main()
