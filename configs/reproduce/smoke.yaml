# A check that the whole pipeline runs, in well under a minute (not a result):
# two tiny DQN models (one training script: one sweep), one seed, two speed ratios.
# DDPG trains through the same code (tests/test_training.py trains it).
#   python train/reproduce.py smoke
name: smoke
table:
  speed_ratio: 2.0
  models: [dqn, dqn_a]
  seeds: [0]
improvement:
  speed_ratios: [2.0, 3.0]
  models: [dqn]
  seeds: [0]
training:
  common: [budget=smoke, budget.train_episodes=10, budget.eval_episodes=50, budget.eval_every=0,
           budget.checkpoint_every=0, logger=none, logger.progress_bar=false,
           model.learning_starts=20, model.updates_per_frame=0.25, "model.hidden=[8,8]", model.batch_size=8]
  dqn: []
  ddpg: ["model.actor_hidden=[8,8]"]
evaluation:
  large_episodes: 200
  seed: 0
  resolution_error: false    # no fine-resolution solve of the DP's error (the check stays quick)
trajectories: 2
ship_checkpoints: false
n_jobs: 1
launcher: local
