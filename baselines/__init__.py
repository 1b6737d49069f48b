"""RL baselines and the study tools: the top of the dependency chain (baselines -> controllers -> coopmanip_env).

- :mod:`baselines.rl`: what a learner sees (``features``), domain randomization
  (``randomization``), the single-environment face (``centralized``), the one SB3 ``VecEnv`` over
  the batched core (``vec_env``), training (``train``) and trained policies (``policy``);
- :mod:`baselines.study`: the study code in one place: the policy registry (``policies``),
  statistics over seeds (``stats``), ``reproduce``, ``evaluate`` and ``compare``;
- :mod:`baselines.hyperparams`: RL hyperparameters and environment settings;
- :mod:`baselines.cli`: the ``coopmanip`` command (one parser, four subcommands).
"""
