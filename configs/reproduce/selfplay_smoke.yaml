# The self-play reproduction's pipeline in well under a minute (not a result; tests/test_selfplay_reproduce.py):
# the DQN pair (two seeds, for cross-play), the schemes and the fixed-deflection sheep against the discrete dog
# (one seed each) at eta 2, a few episodes.
#   python train/reproduce.py selfplay_smoke
name: selfplay_smoke
kind: selfplay
table:
  speed_ratios: [2.0]
  seeds: [0, 1]
  scheme: simultaneous
  pairs:
    dqn-vs-dqn_dog: {model: dqn, dog_model: dqn, overrides: [], sheep_target: 1.0}
  dog_target: 0.5
schemes:
  speed_ratio: 2.0
  pair: dqn-vs-dqn_dog
  seeds: [0]
  schemes:
    simultaneous: [selfplay.schedule=simultaneous, selfplay.pool_probability=0.0]
    alternating: [selfplay.schedule=alternating, selfplay.phase_episodes=2, selfplay.pool_probability=0.0]
    fictitious: [selfplay.schedule=simultaneous, selfplay.pool_every=2, selfplay.pool_probability=0.5]
  overrides: [budget.eval_every=4]
crossplay: {speed_ratios: [2.0], episodes: 200, seed: 0}
fixed_deflection:
  speed_ratio: 2.0
  seeds: [0]
  model: dqn_a
  dog_model: dqn
  overrides: []
  target: 0.364
training:
  common: [budget.train_episodes=8, budget.eval_every=5, budget.eval_episodes=200, budget.periodic_eval_episodes=100,
           budget.checkpoint_every=0, budget.resolution_error=false, logger=none, logger.progress_bar=false,
           "model.hidden=[32,32]", "dog_model.hidden=[32,32]", model.learning_starts=50, dog_model.learning_starts=50]
ship_checkpoints: true
n_jobs: 2
launcher: local
