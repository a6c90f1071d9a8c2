# @package _global_
# DQN-fine: DQN on the fine discrete set (181 deflections, env.sheep_action=discrete), with
# the changes that let its learning curve settle there (not the paper's values; measured in
# docs/training.md): double DQN, batches of 256 at lr 3e-4, a replay of 50,000 and soft
# target updates with tau 0.005. gamma, epsilon and the network are the paper's DQN's.
# The paper's hyper-parameters on the same set: model=dqn env.sheep_action=discrete.
defaults:
  - dqn
  - _self_
model:
  name: dqn_fine
  double_dqn: true
  batch_size: 256
  lr: 3.0e-4
  buffer_size: 50000
  tau: 0.005
env:
  sheep_action: discrete
