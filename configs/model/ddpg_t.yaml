# @package _global_
# DDPG-T: DDPG without the time-out reward (eq. 20).
defaults:
  - ddpg
  - _self_
model:
  name: ddpg_t
env:
  timeout_reward: false
