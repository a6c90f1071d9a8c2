# @package _global_
# DQN-fine: DQN on the fine discrete set (181 deflections, env.sheep_action=discrete), with
# the changes that let it reach the continuous oracle there (not the paper's values; each
# measured in docs/training.md): gamma 0.99 (the paper's 0.95 plateaus at 88-93% of the oracle
# at eta 3), 3-step returns, double DQN, two hidden layers of 128, batches of 256 at lr 3e-4,
# a replay of 50,000 and soft target updates with tau 0.005. It stays DQN: a 3-layer MLP of
# Q-values, epsilon-greedy 0.9 -> 0.01, uniform replay sampling.
# The paper's hyper-parameters on the same set: model=dqn env.sheep_action=discrete.
defaults:
  - dqn
  - _self_
model:
  name: dqn_fine
  hidden: [128, 128]
  gamma: 0.99
  n_step: 3
  double_dqn: true
  batch_size: 256
  lr: 3.0e-4
  buffer_size: 50000
  tau: 0.005
env:
  sheep_action: discrete
