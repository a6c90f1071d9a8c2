# @package _global_
# SAC (Haarnoja et al. 2018): the maximum-entropy actor-critic with the automatic entropy
# temperature, as TorchRL's SACLoss without a value network (dogsheep_marl/training/sac.py):
# a tanh-squashed Gaussian actor (its log-std clamped to [-5, 2]), twin critics, each
# member's log(alpha) learned toward the target entropy -1. It explores by its own draws
# (no noise schedule); its greedy action and its checkpoint are tanh of the mean. Not a
# paper model; no full-budget run has tuned it (docs/training.md). Continuous deflections
# and the time-out reward, as DDPG's. The values are the schema's (SACModelSchema,
# dogsheep_marl/training/schema.py): DDPG's sizes, discount, replay and update rate.
#   python train/ddpg.py model=sac
defaults:
  - /schema/model@model: sac
  - _self_
env:
  sheep_action: continuous
  timeout_reward: true
