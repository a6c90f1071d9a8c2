# A reduced reproduction: every model and figure of the paper preset, with 300
# training episodes per run, 2 seeds for the table and 1 seed for the speed-ratio
# sweep. Its numbers are below the paper preset's. Measured: 17.6 min with
# n_jobs=1 on 2 shared cores (the five DDPG runs at eta != 2 took 10.5 min of it);
# the default n_jobs=2 has not been timed.
#   python train/reproduce.py quick
name: quick
table:
  speed_ratio: 2.0
  models: [dqn, dqn_t, dqn_a, ddpg, ddpg_t]
  seeds: [0, 1]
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
trajectories: 3
ship_checkpoints: false
n_jobs: 2
launcher: local
