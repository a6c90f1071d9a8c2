# @package _global_
# PPO (Schulman et al. 2017) for the continuous set (dogsheep_marl/training/ppo.py): a
# tanh-squashed Gaussian policy (its log-std clamped to [-5, 2], as SAC's), a value network,
# the clipped surrogate and GAE over each member's rollout. Its greedy action and its
# checkpoint are tanh of the mean. Continuous deflections and the time-out reward, as
# DDPG's. Not a paper model; no full-budget run has tuned it (docs/training.md). The values
# are the schema's (PPOContinuousModelSchema, dogsheep_marl/training/schema.py).
#   python train/ddpg.py model=ppo_continuous
defaults:
  - /schema/model@model: ppo_continuous
  - _self_
env:
  sheep_action: continuous
  timeout_reward: true
