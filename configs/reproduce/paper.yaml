# The paper's experiments (Xu et al. 2022, §6) at the paper's budget: 1,500 training
# episodes per run, 500 evaluation episodes, and a large evaluation for tight intervals.
#   python train/reproduce.py paper                # n_jobs=2 on this machine
#   python train/reproduce.py paper n_jobs=8       # more cores
#   python train/reproduce.py paper launcher=slurm # a SLURM cluster (configs/hydra/launcher/slurm.yaml)
name: paper
table:                       # Table 2 / Fig. 6
  speed_ratio: 2.0
  models: [dqn, dqn_t, dqn_a, ddpg, ddpg_t]
  seeds: [0, 1, 2, 3, 4]
improvement:                 # Fig. 8
  speed_ratios: [1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
  models: [dqn, ddpg]
  seeds: [0, 1, 2, 3, 4]
training:                    # Hydra overrides of every run, and of each algorithm's runs
  # Each run's final grade is the report's (100,000 episodes, the paper's reward): graded where it trains.
  common: [budget=paper, budget.eval_episodes=100000, logger.progress_bar=false]
  dqn: []
  ddpg: []
evaluation:
  large_episodes: 100000     # the second, large evaluation of every run and baseline
  seed: 0                    # its start states (the protocol's; 500 is a prefix of them)
  resolution_error: true    # the grades also solve the oracle at the fine resolution (the DP's error)
trajectories: 3              # Fig. 7: start states drawn
ship_checkpoints: true       # strip every run's model (all seeds) into checkpoints/
n_jobs: 2                    # runs at once (joblib launcher); each uses one core
launcher: local              # configs/hydra/launcher/: local (joblib) or slurm (submitit)
# Which runs train together: a run's exact trajectory depends on its population's members,
# whose random draws it shares (docs/population.md), so the populations results/paper was
# trained in (at 1223292) are pinned here rather than left to the sweep's cost model, whose
# constants change with the learners (dogsheep_marl/report/pinning.py). Games: model@speed_ratio.
populations:
  - [dqn@1.5, dqn@2.5]
  - [dqn@2.0, dqn@3.0, dqn@3.5, dqn@4.0, dqn_t@2.0]
  - [dqn_a@2.0]
  - [ddpg@1.5, ddpg@2.5, ddpg@4.0]
  - [ddpg@2.0, ddpg@3.0, ddpg@3.5]
  - [ddpg_t@2.0]
