# Self-play: a learning dog against a learning sheep.
#   python train/selfplay.py                                  # DQN dog vs DQN sheep at speed ratio 2
#   python train/selfplay.py dog_model=ddpg model=ddpg        # DDPG dog (continuous) vs DDPG sheep
#   python train/selfplay.py selfplay.schedule=alternating selfplay.phase_episodes=250
#   python train/selfplay.py selfplay.sheep_init=runs/dqn/eta2.0/seed0/checkpoint.pt
#   python train/selfplay.py env=batched                      # 10 games at once
# model: the sheep's learner (configs/model/); dog_model: the dog's (configs/dog_model/).
# env.dog is the reference dog the learned one is graded beside.
# Every key's default and type: dogsheep_marl/training/schema.py (selfplay: SelfPlaySchema:
# the schedule, the opponent pool); this file and those of configs/*/ state what differs.
defaults:
  - /schema/selfplay@selfplay: default
  - env: default
  - model: dqn
  - dog_model: dqn
  - collector: single
  - budget: selfplay
  - logger: csv
  - /schema/run@_here_: default  # seed, eval_seed, num_threads, resume, overwrite, trainer
  - override hydra/job_logging: stdout  # log to the terminal, not to a file in run_dir
  - _self_

selfplay:
  sheep_selection: least_exploitable  # last (the default): the final sheep; least_exploitable: the graded sheep that keeps most against its best dog (docs/game_value.md)
  dog_selection: least_exploitable    # last (the default): the final dog; least_exploitable: the graded dog whose exact best response escapes least (docs/selfplay.md)

run_dir: runs/selfplay/${model.name}-vs-${dog_model.name}/eta${env.speed_ratio}/seed${seed}

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: .
    subdir: ${run_dir}
  job:
    chdir: false
  output_subdir: null  # nothing of Hydra's in run_dir: a refused second run writes nothing there (docs/reliability.md)
