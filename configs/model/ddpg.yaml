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
# These values are the schema's (DDPGModelSchema, dogsheep_marl/training/schema.py) but the
# pre-activation penalty's, whose default (0: none) is what a config without it means.
defaults:
  - /schema/model@model: ddpg
  - _self_
model:
  preactivation_penalty: 0.01  # lambda of lambda*max(|z|-z0,0)^2 on the actor's pre-tanh output z (not in the paper): keeps the tanh from saturating; docs/training.md
  preactivation_threshold: 3.0  # z0: free up to |a| = tanh 3 = 0.995, as the tangential escape inside r0 needs; 0: lambda*z^2 (the default before)
env:
  sheep_action: continuous
  timeout_reward: true
