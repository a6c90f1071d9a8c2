# Self-play to the game's value (issue #29; docs/selfplay.md): a learning dog against a learning
# sheep at every speed ratio, the schedules compared, cross-play, and a learned dog against the
# fixed +-pi/4 sheep, every run graded from the rules (both sides' exploitability, NashConv).
#   python train/reproduce.py selfplay                       # about 30 min on this 2-core machine (docs/selfplay.md)
#   python train/reproduce.py selfplay table.seeds=[0] table.speed_ratios=[2.0,3.0]   # a reduced table
# Budgets are per pair (its overrides), chosen from measured costs to fit 30 minutes with a cold
# oracle cache: cut far below self-play's 3,000 episodes (budget=selfplay); the report says so.
name: selfplay
kind: selfplay
table:
  speed_ratios: [1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
  seeds: [0, 1, 2]
  scheme: simultaneous       # the table's runs train with this scheme (one of schemes.schemes)
  pairs:                     # pair (its runs' folder) -> the sheep's model (configs/model/), the dog's (configs/dog_model/)
    ddpg-vs-ddpg_dog:        # the continuous pair
      model: ddpg
      dog_model: ddpg
      overrides: [budget.train_episodes=240, budget.eval_every=120, model.noise_annealing_episodes=160,
                  dog_model.noise_annealing_episodes=160]
      sheep_target: 2.0      # points below the value, at most (issue #29)
    dqn-vs-dqn_dog:          # the DQN pair: the attenuated sheep against the discrete dog
      model: dqn
      dog_model: dqn
      overrides: [budget.train_episodes=800, budget.eval_every=200, model.eps_annealing_episodes=500,
                  dog_model.eps_annealing_episodes=500]
      sheep_target: 1.0
  dog_target: 0.5            # points above the value, at most, for every pair
schemes:                     # the schedules compared at one speed ratio, for one pair of the table
  speed_ratio: 3.0
  pair: ddpg-vs-ddpg_dog
  seeds: [0, 1, 2]
  schemes:                   # scheme -> its overrides (after the pair's)
    simultaneous: [selfplay.schedule=simultaneous, selfplay.pool_probability=0.0]
    alternating: [selfplay.schedule=alternating, selfplay.phase_episodes=40, selfplay.pool_probability=0.0]
    fictitious: [selfplay.schedule=simultaneous, selfplay.pool_size=5, selfplay.pool_every=24,
                 selfplay.pool_probability=0.5]
  overrides: [budget.eval_every=80]    # the compared runs (the table's among them) are graded more often, for their curves
crossplay:
  speed_ratios: [2.0, 3.0]   # every table pair's seeds' final dogs against their final sheep
  episodes: 10000
  seed: 0
fixed_deflection:            # a learned dog against a learning sheep of the fixed +-pi/4 set
  speed_ratio: 4.0
  seeds: [0, 1, 2]
  model: dqn_a
  dog_model: ddpg
  overrides: [budget.train_episodes=500, budget.eval_every=250, model.eps_annealing_episodes=350,
              dog_model.noise_annealing_episodes=350]
  target: 0.364              # its exact best response escapes at most this (eq. 11's: 0.3694)
training:
  # Every run: the final grade on 10,000 starts (no fine-resolution solve), each grading on 1,000.
  # eval_every divides train_episodes: the last grading is of the final policies, so the final
  # grade's DP solves are the same (solved once, analysis/oracle_recent.py), and the last sheep is a candidate.
  common: [budget.eval_episodes=10000, budget.periodic_eval_episodes=1000, budget.checkpoint_every=100,
           budget.resolution_error=false, logger=none, logger.progress_bar=false]
# The populations results/selfplay was trained in (games folder@speed_ratio, every seed of each; a
# run's draws depend on its population's members: docs/population.md). The cost model only places
# them on processes, so a change of budget or cost constants redraws no other run.
populations:
  - [ddpg-vs-ddpg_dog@1.5, ddpg-vs-ddpg_dog@2.0, ddpg-vs-ddpg_dog@2.5, ddpg-vs-ddpg_dog@3.5, ddpg-vs-ddpg_dog@4.0]
  - [ddpg-vs-ddpg_dog@3.0]
  - [dqn-vs-dqn_dog@2.0]
  - [dqn-vs-dqn_dog@1.5, dqn-vs-dqn_dog@2.5, dqn-vs-dqn_dog@3.0, dqn-vs-dqn_dog@3.5, dqn-vs-dqn_dog@4.0]
  - [ddpg-vs-ddpg_dog-alternating@3.0]
  - [ddpg-vs-ddpg_dog-fictitious@3.0]
  - [dqn_a-vs-ddpg_dog-fixed@4.0]
ship_checkpoints: true       # every seed-0 run's dog and sheep (policy only)
n_jobs: 2
launcher: local
