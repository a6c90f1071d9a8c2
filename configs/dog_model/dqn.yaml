# @package _global_
# A DQN dog on the discrete dog actions (stay, +1, -1), learning in self-play.
# The same machinery and defaults as the paper's DQN sheep (configs/model/dqn.yaml).
dog_model:
  name: dqn_dog
  algorithm: dqn
  observation: relative       # relative: the policy reads only (rs, dtheta), so the oracle's best response to it is exact; full: all 7 features
  hidden: [64, 64]
  activation: relu
  lr: 1.0e-3
  loss: smooth_l1
  double_dqn: false
  batch_size: 64
  gamma: 0.95
  tau: 0.01
  buffer_size: 10000
  updates_per_frame: 1.0
  learning_starts: 500
  max_grad_norm: 10.0
  reward_scale: 1.0
  eps_init: 0.9
  eps_end: 0.01
  eps_annealing_episodes: 1000
env:
  dog_action: discrete
