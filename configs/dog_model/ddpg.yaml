# @package _global_
# A DDPG dog on the continuous dog action s in [-1, 1], learning in self-play: the
# schema's (DDPGDogModelSchema, dogsheep_marl/training/schema.py): DDPG's machinery with
# DQN's sizes (64-wide layers, gamma 0.95, a replay of 10,000, one update a frame) and no
# pre-activation penalty (0: the dog's best play runs at full speed, s = +-1; docs/training.md).
# The critic always reads the full observation, the actor what `observation` says
# (relative: only (rs, dtheta); full: all 7 features).
defaults:
  - /schema/dog_model@dog_model: ddpg
  - _self_
env:
  dog_action: continuous
