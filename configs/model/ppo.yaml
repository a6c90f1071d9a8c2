# @package _global_
# PPO (Schulman et al. 2017): on-policy, the clipped surrogate and GAE
# (dogsheep_marl/training/ppo.py), here for the discrete sets: a categorical policy over
# the attenuated two-action set (eq. 19) with the time-out reward (eq. 20), as DQN's. Each
# member fills its own rollout of model.rollout_steps frames, then model.epochs passes of
# minibatches, then a new rollout. It explores by its own draws (no schedule); its greedy
# action is the most probable one. Not a paper model; no full-budget run has tuned it
# (docs/training.md). The values are the schema's (PPOModelSchema,
# dogsheep_marl/training/schema.py). The continuous set's is model=ppo_continuous.
#   python train/dqn.py model=ppo
defaults:
  - /schema/model@model: ppo
  - _self_
env:
  sheep_action: attenuated
  timeout_reward: true
