"""Reinforcement learning on the environment with stable-baselines3.

Modules (only ``vec_env``, ``train`` when it trains, and ``policy`` import SB3 or PyTorch):

- ``features``: observation features (:class:`ObservationFeatures`), reward shaping
  (:class:`RewardShaping`), the RL interface (:data:`RL_INTERFACE`);
- ``randomization``: :class:`DomainRandomization` drawn at each reset, :class:`RandomizedParallelEnv`;
- ``centralized``: :class:`CentralizedEnv`, one ``gymnasium.Env`` for the whole team (the checkers);
- ``vec_env``: :class:`CoopManipVecEnv`, the SB3 ``VecEnv`` over the batched core (training);
- ``train``: run configs, training, checkpoints, the training curve;
- ``policy``: :class:`RLPolicy`, a trained model directory as a policy over the PettingZoo dicts.
"""
