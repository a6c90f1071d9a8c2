# @package _global_
# DDPG (paper §5.3, Algorithm 2): continuous deflections and the time-out reward.
# Paper values: 3-layer MLPs, soft updates of both target networks. The rest is not in
# the paper, the discount and the replay's size included (its 0.95 and 10,000 are given
# for DQN, §6): gamma 0.999 and a replay of 100,000 here. Under 0.95 waiting for the time-out costs
# less than a capture and DDPG learned to wait from eta = 3 on; 0.999 discounts a
# slow escape least; with two updates per frame and budget.select_best (configs/ddpg.yaml)
# it took eta = 3.5 and 4 to 92-96% of the oracle in 1,500 episodes, width 128
# (not the paper's: it gives no sizes) to 93.9-96.1% (results/paper at 907cb14), and the
# pre-activation penalty's free band (z0 = 3) to 95.8-97.0% in a benchmark and 94.7-97.5%
# in results/paper, and the replay of 100,000 to 95.8-97.9% and 95.2-98.1% at eta >= 3 (docs/training.md).
model:
  name: ddpg
  algorithm: ddpg
  hidden: [128, 128]          # the critic's hidden layers; width 128, not 64: docs/training.md
  actor_hidden: [128, 128]
  activation: relu
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
  batch_size: 64
  gamma: 0.999                # not given by the paper for DDPG (0.95 is its DQN's); see docs/training.md
  tau: 0.01
  buffer_size: 100000         # all of 1,500 episodes (about 50,000 frames); not in the paper (10,000 is its DQN's): docs/training.md
  updates_per_frame: 2.0      # gradient steps per frame (DQN's: 1); docs/training.md
  learning_starts: 500
  max_grad_norm: 10.0
  reward_scale: 1.0
  n_step: 1                   # TD(0); n > 1: n-step returns (population trainer; docs/training.md)
  sigma_init: 0.5             # Gaussian action noise (torchrl AdditiveGaussianModule), annealed linearly
  sigma_end: 0.05
  noise_annealing_episodes: 1000
  preactivation_penalty: 0.01  # lambda of lambda*max(|z|-z0,0)^2 on the actor's pre-tanh output z (not in the paper): keeps the tanh from saturating; docs/training.md
  preactivation_threshold: 3.0  # z0: free up to |a| = tanh 3 = 0.995, as the tangential escape inside r0 needs; 0: lambda*z^2 (the default before)
env:
  sheep_action: continuous
  timeout_reward: true
