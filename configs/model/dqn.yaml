# @package _global_
# DQN (paper §5.2, Algorithm 1): the attenuated two-action set (eq. 19) and the
# time-out reward (eq. 20). Paper values: 3-layer MLP, epsilon linear 0.9 -> 0.01,
# replay of 10,000, gamma 0.95, soft target updates. The rest is not in the paper.
model:
  name: dqn
  algorithm: dqn
  hidden: [64, 64]            # two hidden layers + the output layer: a 3-layer MLP
  activation: relu
  lr: 1.0e-3
  loss: smooth_l1
  double_dqn: false
  dueling: false              # the dueling Q-network (Wang et al. 2016): V and advantages; not the paper's, docs/training.md
  batch_size: 64
  gamma: 0.95
  tau: 0.01                   # soft target update: target <- (1 - tau) target + tau online
  buffer_size: 10000
  updates_per_frame: 1.0
  learning_starts: 500        # frames stored before the first update
  max_grad_norm: 10.0
  reward_scale: 1.0           # rewards are multiplied by this before storage
  n_step: 1                   # TD(0), as the paper; n > 1: n-step returns (population trainer; docs/training.md)
  eps_init: 0.9
  eps_end: 0.01
  eps_annealing_episodes: 1000
env:
  sheep_action: attenuated
  timeout_reward: true
