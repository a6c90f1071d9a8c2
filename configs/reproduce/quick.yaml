# A reduced reproduction: Table 2 with every model and 3 seeds, Fig. 8 for DQN
# and DDPG with 1 seed, and Figs. 7 and 2, with 300 training episodes per run. Its
# numbers are below the paper preset's.
# Measured: about 2-3 minutes with the default n_jobs=2 on a 2-core machine (docs/reproduce.md).
#   python train/reproduce.py quick
name: quick
table:
  speed_ratio: 2.0
  models: [dqn, dqn_t, dqn_a, ddpg, ddpg_t]
  seeds: [0, 1, 2]
improvement:
  speed_ratios: [1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
  models: [dqn, ddpg]
  seeds: [0]
training:
  common: [budget=paper, budget.train_episodes=300, budget.eval_every=100, budget.periodic_eval_episodes=200,
           budget.checkpoint_every=100, logger.progress_bar=false]
  dqn: [model.eps_annealing_episodes=200]
  ddpg: [model.noise_annealing_episodes=200]
evaluation:
  large_episodes: 10000
  seed: 0
  resolution_error: true    # the grades also solve the oracle at the fine resolution (the DP's error)
trajectories: 3
ship_checkpoints: false
n_jobs: 2
launcher: local
