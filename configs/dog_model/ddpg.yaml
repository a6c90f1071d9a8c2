# @package _global_
# A DDPG dog on the continuous dog action s in [-1, 1], learning in self-play.
# The same machinery and defaults as the paper's DDPG sheep (configs/model/ddpg.yaml);
# the critic always reads the full observation, the actor what `observation` says.
dog_model:
  name: ddpg_dog
  algorithm: ddpg
  observation: relative       # relative: the actor reads only (rs, dtheta); full: all 7 features
  hidden: [64, 64]
  actor_hidden: [64, 64]
  activation: relu
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
  batch_size: 64
  gamma: 0.95
  tau: 0.01
  buffer_size: 10000
  updates_per_frame: 1.0
  learning_starts: 500
  max_grad_norm: 10.0
  reward_scale: 1.0
  sigma_init: 0.5
  sigma_end: 0.05
  noise_annealing_episodes: 1000
  preactivation_penalty: 0.0   # lambda of lambda*z^2 on the actor's pre-tanh output z: 0 for the dog, whose best play runs at full speed (s = +-1); docs/training.md
env:
  dog_action: continuous
