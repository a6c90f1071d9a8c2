# @package _global_
# DQN (paper §5.2, Algorithm 1): the attenuated two-action set (eq. 19) and the
# time-out reward (eq. 20). Paper values: 3-layer MLP, epsilon linear 0.9 -> 0.01,
# replay of 10,000, gamma 0.95, soft target updates. The rest is not in the paper.
# Every value is the schema's (DQNModelSchema, dogsheep_marl/training/schema.py); the
# variants (dqn_t, dqn_a, dqn_fine) state what differs.
defaults:
  - /schema/model@model: dqn
  - _self_
env:
  sheep_action: attenuated
  timeout_reward: true
