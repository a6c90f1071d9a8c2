# @package _global_
# DDPG-T: DDPG without the time-out reward (eq. 20).
defaults:
  - ddpg
  - _self_
model:
  name: ddpg_t
  # The pre-activation penalty taxes every turn (lambda*z^2), as DDPG's did before its free band:
  # with the band (z0 = 3) DDPG-T's validation escapes at eta = 4 peaked at 0.36-0.52 (the
  # oracle's: 0.575) and at 3.5 fell late to 0.07-0.61; docs/training.md.
  preactivation_threshold: 0.0
env:
  timeout_reward: false
