# The algorithm table (issue #28; docs/algorithms.md): every learner in its own action set at
# every speed ratio, 5 seeds, graded against the oracle of that set on the same starts, with
# imitation of the oracle (behaviour cloning, DAgger) for the same policy networks beside them.
#   python train/reproduce.py algorithms                 # about 25 min predicted on this 2-core machine, cores free (docs/algorithms.md)
#   python train/reproduce.py algorithms seeds=[0] speed_ratios=[2.0,4.0]   # a reduced table
# Budgets are per row (its overrides), chosen from measured costs to fit 30 minutes with a cold oracle cache:
# cut below the paper's 1,500 episodes where it does not fit (the report says so in its budget table).
# DQN's 700 and PPO's 2,000 (attenuated) were raised to 1,000 and 4,000 once the table took 22 minutes
# (docs/algorithms.md, "Time"): the best learner at eta = 3 had a seed under 98% at the lower budgets.
name: algorithms
kind: algorithms
speed_ratios: [1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5]
seeds: [0, 1, 2, 3, 4]
learners:                    # row (its runs' model.name) -> model config (configs/model/) and its overrides
  dqn:                       # the paper's DQN in the attenuated two-action set (eq. 19)
    model: dqn
    overrides: [budget.train_episodes=1000, budget.eval_every=100, model.eps_annealing_episodes=450]
  dqn_181:                   # the paper's DQN in the 181-deflection set
    model: dqn
    overrides: [env.sheep_action=discrete, env.n_deflections=181, budget.train_episodes=700, budget.eval_every=70,
                model.eps_annealing_episodes=450]
  ddpg:
    model: ddpg
    overrides: [budget.train_episodes=160, budget.eval_every=16, model.noise_annealing_episodes=110]
  td3:
    model: td3
    overrides: [budget.train_episodes=160, budget.eval_every=16, model.noise_annealing_episodes=110]
  sac:
    model: sac
    overrides: [budget.train_episodes=80, budget.eval_every=8]
  ppo_continuous:
    model: ppo_continuous
    overrides: [budget.train_episodes=1500, budget.eval_every=150]
  ppo:                       # PPO's categorical policy in the attenuated set
    model: ppo
    overrides: [budget.train_episodes=4000, budget.eval_every=200]
imitation:                   # row -> method (bc, dagger) and the action set whose RL policy network imitates
  bc_dqn: {method: bc, sheep_action: attenuated, overrides: []}          # DQN's Q-network
  dagger_dqn: {method: dagger, sheep_action: attenuated, overrides: []}
  bc_ddpg: {method: bc, sheep_action: continuous, overrides: []}         # DDPG's actor
  dagger_ddpg: {method: dagger, sheep_action: continuous, overrides: []}
training:                    # after each row's overrides: a reduced preset's budget here wins over the rows'
  # Every learner run: the final grade on 2,000 starts (no fine-resolution solve), validation on 500.
  common: [budget=paper, budget.eval_episodes=2000, budget.periodic_eval_episodes=500, budget.checkpoint_every=0,
           budget.resolution_error=false, logger=none, logger.progress_bar=false]
  imitation: [imitation.episodes=500, imitation.epochs=10, imitation.dagger_iterations=2, imitation.dagger_episodes=250,
              imitation.eval_episodes=1000, imitation.resolution_error=false]
# Which runs train together, pinned: a run's exact trajectory depends on the members of its population,
# whose random draws it shares (docs/population.md), so the populations results/algorithms was trained in
# are written down here and a later change of the cost model cannot regroup them (report/pinning.py). They are
# the cost model's packing at 2026-12-21 (sweep.ROW_COSTS, calibrated on the first full run). Each entry is
# one population: its games, model@speed_ratio (every seed). The imitation rows, whose runs train alone,
# are not listed; null: packed by the cost model.
populations:
  - [dqn@3.0, dqn@4.0, dqn@4.5]
  - [dqn@1.5, dqn@2.0, dqn@2.5, dqn@3.5]
  - [dqn_181@2.5, dqn_181@3.0, dqn_181@4.5]
  - [dqn_181@1.5, dqn_181@2.0, dqn_181@3.5, dqn_181@4.0]
  - [ddpg@1.5, ddpg@2.0, ddpg@2.5, ddpg@3.0, ddpg@3.5, ddpg@4.0, ddpg@4.5]
  - [td3@1.5, td3@2.0, td3@2.5, td3@3.5, td3@4.0, td3@4.5]
  - [td3@3.0]
  - [sac@2.0, sac@3.5, sac@4.5]
  - [sac@1.5, sac@2.5, sac@3.0, sac@4.0]
  - [ppo_continuous@1.5, ppo_continuous@2.0, ppo_continuous@2.5, ppo_continuous@4.0]
  - [ppo_continuous@3.0, ppo_continuous@3.5, ppo_continuous@4.5]
  - [ppo@1.5, ppo@2.0, ppo@2.5, ppo@3.0, ppo@3.5, ppo@4.0, ppo@4.5]
ship_checkpoints: true       # every row's seed-0 runs (policy only) into checkpoints/
n_jobs: 2
launcher: local
