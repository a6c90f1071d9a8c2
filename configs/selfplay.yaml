# Self-play: a learning dog against a learning sheep.
#   python train/selfplay.py                                  # DQN dog vs DQN sheep at speed ratio 2
#   python train/selfplay.py dog_model=ddpg model=ddpg        # DDPG dog (continuous) vs DDPG sheep
#   python train/selfplay.py selfplay.schedule=alternating selfplay.phase_episodes=250
#   python train/selfplay.py selfplay.sheep_init=runs/dqn/eta2.0/seed0/checkpoint.pt
#   python train/selfplay.py env=batched                      # 10 games at once
# model: the sheep's learner (configs/model/); dog_model: the dog's (configs/dog_model/).
# env.dog is the reference dog the learned one is graded beside.
defaults:
  - env: default
  - model: dqn
  - dog_model: dqn
  - collector: single
  - budget: selfplay
  - logger: csv
  - override hydra/job_logging: stdout  # log to the terminal, not to a file in run_dir
  - _self_

trainer: population  # population: the stacked trainer (a one-member population); collector: TorchRL's Collector

selfplay:
  schedule: simultaneous      # simultaneous | alternating (one side learns per phase, the other frozen)
  phase_episodes: 250         # alternating: episodes per phase
  first: dog                  # alternating: the side that learns first
  pool_size: 5                # past policies kept per side (0: no opponent pool)
  pool_every: 250             # episodes between snapshots joining the pools
  pool_probability: 0.2       # chance a learning side meets a past opponent (fictitious self-play)
  opponent_every: 50          # episodes between draws of the opponents
  dog_init: null              # a checkpoint the dog's learner starts from (e.g. another run's dog.pt)
  sheep_init: null            # a checkpoint the sheep's learner starts from (e.g. train/dqn.py's checkpoint.pt)
  best_response_episodes: 1500  # a dog reading more than (rs, dtheta) is graded against a sheep trained this long
  sheep_selection: least_exploitable  # last: the final sheep; least_exploitable: the graded sheep that keeps most against its best dog (docs/game_value.md)

seed: 0
eval_seed: 0
num_threads: 1
run_dir: runs/selfplay/${model.name}-vs-${dog_model.name}/eta${env.speed_ratio}/seed${seed}
resume: false     # continue a killed run's population.pt (the population trainer's; same config required)
overwrite: false  # replace the checkpoints and results in run_dir

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: .
    subdir: ${run_dir}
  job:
    chdir: false
  output_subdir: null  # nothing of Hydra's in run_dir: a refused second run writes nothing there (docs/reliability.md)
