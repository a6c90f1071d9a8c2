# @package _global_
# DQN-T: DQN without the time-out reward (eq. 20).
defaults:
  - dqn
  - _self_
model:
  name: dqn_t
env:
  timeout_reward: false
