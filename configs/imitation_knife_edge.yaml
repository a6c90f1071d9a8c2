# The η = 4.5 knife-edge recipe (docs/training.md, *η = 4.5*): DAgger of the hold teacher
# (the closed-form deadbeat hold inside R/η, the oracle outside, its dash's end moved 0.005
# towards the radial; dogsheep_marl/training/imitation_teacher.py) by DDPG's [128, 128] actor
# fed Fourier features of the relative state, the knife-edge states weighted 21 times.
#   python train/imitation.py --config-name imitation_knife_edge seed=0     # about 6 min on one core
defaults:
  - imitation
  - _self_
env:
  sheep_action: continuous
  speed_ratio: 4.5
imitation:
  method: dagger
  teacher: hold
  hold_shift: 0.005
  knife_weight: 20
  features: relative
  fourier: [256, 8]
  episodes: 5000
  dagger_iterations: 3           # 2 left seed 4 at 89.9% (docs/tuning_log.md)
  dagger_episodes: 2500
  epochs: 30
  batch_size: 1024
  schedule: one_cycle
  lr: 2.0e-3
  resolution_error: false
run_dir: runs/imitation_knife_edge/eta${env.speed_ratio}/seed${seed}
