# @package _global_
# TD3 (Fujimoto et al. 2018): DDPG (configs/model/ddpg.yaml) with TD3's three fixes, as in
# TorchRL's TD3Loss: twin critics (the target takes the smaller), target policy smoothing
# (Gaussian noise of 0.2, clipped to 0.5, on the target action) and a delayed actor (one
# actor and target step per two critic steps). Not a paper model: the best continuous
# learner of docs/training.md. The population trainer's (trainer=population).
defaults:
  - ddpg
  - _self_
model:
  name: td3
  twin_critics: true
  target_noise: 0.2
  target_noise_clip: 0.5
  policy_delay: 2
