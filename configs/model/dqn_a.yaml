# @package _global_
# DQN-A: DQN without the attenuation of eq. 19: the "fixed" action set turns by
# +-env.fixed_deflection (pi/4; the paper does not give its angle).
defaults:
  - dqn
  - _self_
model:
  name: dqn_a
env:
  sheep_action: fixed
