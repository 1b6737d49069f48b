"""RL hyperparameters and RL environment settings, in one place, keyed by algorithm and scenario.

Layout (rl-baselines3-zoo style, as Python so that comments can say why):

- :data:`ENV` ``[scenario]``: how the learner sees the environment (adapter, observation fields,
  control period, episode length, reward shaping, scenario overrides). ``"default"`` applies to
  every scenario; a scenario's entry overrides it key by key.
- :data:`ALGO` ``[algo][scenario]``: the SB3 constructor arguments, ``"default"`` likewise.

:func:`run_config` merges them into the run config that :mod:`baselines.rl.train` saves as
``config.json`` beside the model (and :class:`baselines.rl.policy.RLPolicy` reads back). The
``coopmanip train --help`` defaults are read from here. Values are plain
JSON (``policy_kwargs.activation_fn`` is a name, see :data:`ACTIVATIONS`).
"""

from __future__ import annotations

import copy
from typing import Any

from baselines.rl.features import ERROR_FIELDS, FULL_FIELDS, MODES, RL_INTERFACE, TRACKING_FIELDS

ALGOS = ("ppo", "sac", "td3")

#: training length when ``--timesteps`` is not given [environment steps]
DEFAULT_TIMESTEPS = 200_000

#: activation functions by name (policy_kwargs["activation_fn"])
ACTIVATIONS = ("tanh", "relu", "elu")

ENV: dict[str, dict[str, Any]] = {
    "default": {
        # the CoopManipVecEnv mode (baselines.rl.features.MODES): "centralized" (one learner
        # acts for the team) or "shared" (parameter sharing: one slot per agent, one-hot id)
        "adapter": "centralized",
        "n_envs": 8,
        # time- and translation-invariant features (see baselines.rl.features): the tracking errors
        # and the reference's accelerations, enough for a PD law with feed-forward; a policy
        # trained on a short episode then applies to the whole run (260 s in the presets)
        "fields": list(ERROR_FIELDS),
        # scenario overrides for training: the RL interface (normalized actions, 1 N / 0.5 N m
        # per unit), a control period of 0.1 s with 10 sub-steps (the physics step stays the
        # scripted controllers' 0.01 s; at 0.1 s PPO learned faster per wall-clock second than
        # at 0.05 s: 16 vs 85 mm after 400k steps), and a shortened episode (110 s: the 20 s
        # ramp and 90 s at cruise speed, 1100 control steps: one whole lap of the eight, so that
        # every reference acceleration of the 260 s run is seen; with 40 s episodes the policy
        # tracked to 2 mm inside 40 s but to 12 mm over the whole run)
        "overrides": {**{k: (list(v) if isinstance(v, tuple) else v) for k, v in RL_INTERFACE.items()},
                      "dt": 0.1, "physics_substeps": 10, "duration": 110.0,
                      # effort weight 0.1 instead of the environment's 0.01 (less chattering)
                      "reward_weights": [1, 1, 0.1],
                      # start off the reference (5 cm, 0.05 rad std): every episode has errors to correct
                      "initial_pose_noise_std": 0.05},
        # the environment's reward is <= 0, which teaches a learner that cannot track yet to lose
        # the object quickly (a termination ends the negative rewards): exp(-cost / 5) is in
        # (0, 1], so every step in the episode is worth having; the sliding-variable term reacts
        # to a force within one step (see baselines.rl.features.RewardShaping)
        "shaping": {"transform": "exp", "exp_scale": 5.0, "offset": 0.0, "termination_penalty": 0.0,
                    "sliding_weight": 1.0, "sliding_gain": 0.5, "sliding_scales": [0.05, 0.05]},
        "randomization": None,
        # VecNormalize (saved with the model)
        "normalize": {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0, "clip_reward": 10.0},
    },
}

ALGO: dict[str, dict[str, dict[str, Any]]] = {
    "ppo": {
        "default": {
            "n_steps": 256,
            "batch_size": 256,
            "n_epochs": 10,
            "gamma": 0.99,
            "gae_lambda": 0.95,
            "learning_rate": 3e-4,
            "clip_range": 0.2,
            "ent_coef": 0.0,
            "max_grad_norm": 0.5,
            # state-dependent exploration, resampled every 8 steps: i.i.d. noise on a 100 kg
            # object averages out, a consistent push for 0.8 s is what moves it
            "use_sde": True,
            "sde_sample_freq": 8,
            "policy_kwargs": {"net_arch": [64, 64], "activation_fn": "tanh", "log_std_init": -1.0},
        },
    },
    "sac": {
        "default": {
            "buffer_size": 300_000,
            "batch_size": 256,
            "learning_starts": 2_000,
            "train_freq": 1,
            "gradient_steps": 1,
            "gamma": 0.99,
            "tau": 0.005,
            "learning_rate": 3e-4,
            "policy_kwargs": {"net_arch": [128, 128], "activation_fn": "relu"},
        },
    },
    "td3": {
        "default": {
            "buffer_size": 300_000,
            "batch_size": 256,
            "learning_starts": 2_000,
            "train_freq": 1,
            "gradient_steps": 1,
            "gamma": 0.99,
            "tau": 0.005,
            "learning_rate": 1e-3,
            "action_noise_std": 0.1,  # Gaussian exploration noise on the normalized action
            "policy_kwargs": {"net_arch": [128, 128], "activation_fn": "relu"},
        },
    },
}


#: the multi-agent learners (:mod:`baselines.rl.marl`): what their critic sees is their difference
MARL_ALGOS = ("ippo", "mappo")

#: defaults of an IPPO/MAPPO run (:func:`baselines.rl.marl.marl_config`; ``coopmanip train --algo ippo|mappo``)
MARL_DEFAULTS: dict[str, Any] = {
    # RL interface: the shipped PPO's period (0.1 s, physics 0.01 s), a 1 N / 0.5 N m action unit,
    # one lap of the eight per episode and a random start off the reference (as ENV above)
    "overrides": {"dt": 0.1, "physics_substeps": 10, "duration": 110.0, "action_scale": [1.0, 0.5],
                  "initial_pose_noise_std": 0.05},
    # coopmanip_env.rl_mode.RLMode: bounded reward, own credit with a squeeze penalty (the shipped
    # centralized PPO squeezes: 9x the scripted force fuel), neighbours' outputs observed. The reward
    # has two scales: 0.3 (a 1 cm error costs 28 % of a step's reward) for precision, and 5, which
    # still pays for closing in on the reference while a young policy lets the object drift off (a
    # 0.3 scale alone is flat there: in 900k team-steps seed 2 learned to keep the object through
    # whole episodes after 1,820 episodes (694k team-steps), seeds 0 and 1 never; with both scales
    # seeds 0, 1 and 2 did after 800-1,220 episodes (305k-527k team-steps); README, "Shipped IPPO and MAPPO policies")
    "mode": {"reward": "bounded", "reward_scale": 0.3, "coarse_scale": 5.0, "coarse_weight": 0.5, "squeeze_weight": 0.1,
             "credit": "own", "team_view": "neighbours", "frame": "reference"},
    # fault (probability 0.5, any time, one agent, per axis 0.3-1), saturation (0.4-1 N, N m,
    # probability 0.5), mass 0.7-1.4: the paper's two-agent fault schedule stays held out
    "randomization": {"fault": {"probability": 0.5, "time": None, "efficiency": [0.3, 1.0], "per_axis": True},
                      "saturation": [0.4, 1.0], "mass": [0.7, 1.4]},
    "n_envs": 4,
    "ppo": {"n_steps": 256, "batch_size": 512, "n_epochs": 5, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate": 3e-4,
            "clip_range": 0.2, "ent_coef": 0.0, "max_grad_norm": 0.5},
    "net_arch": [64, 64],
    "log_std_init": -1.0,
}


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k not in ("randomization",):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def run_config(algo: str, scenario: str) -> dict:
    """The merged defaults for ``algo`` on ``scenario``: ``{"algo", "scenario", "env", "algo_kwargs"}``."""
    if algo not in ALGO:
        raise ValueError(f"unknown algorithm {algo!r}; known: {sorted(ALGO)}")
    env = _merge(ENV["default"], ENV.get(scenario, {}))
    kwargs = _merge(ALGO[algo]["default"], ALGO[algo].get(scenario, {}))
    return {"algo": algo, "scenario": scenario, "env": env, "algo_kwargs": kwargs}


__all__ = ["ALGOS", "MARL_ALGOS", "MARL_DEFAULTS",
           "ACTIVATIONS", "DEFAULT_TIMESTEPS", "ENV", "ALGO", "MODES", "run_config", "FULL_FIELDS", "TRACKING_FIELDS"]
