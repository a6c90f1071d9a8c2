# The paper's DQN sheep (Xu et al. 2022, §5.2 and §6) against the scripted dog.
#   python train/dqn.py                      # DQN at speed ratio 2, seed 0
#   python train/dqn.py model=dqn_t          # DQN-T: no time-out reward
#   python train/dqn.py model=dqn_a seed=1   # DQN-A: fixed pi/4 turns, no attenuation
#   python train/dqn.py env.speed_ratio=3 model.lr=3e-4 budget=smoke
# A killed run continues with the same command plus resume=true.
# Every key's default and type: dogsheep_marl/training/schema.py (the ConfigStore's schema/*);
# this file and those of configs/*/ state what differs.
defaults:
  - env: default
  - model: dqn
  - collector: single
  - budget: paper
  - logger: csv
  - /schema/run@_here_: default  # seed, eval_seed, num_threads, run_dir, resume, overwrite, trainer
  - override hydra/job_logging: stdout  # log to the terminal, not to a file in run_dir
  - _self_

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: .
    subdir: ${run_dir}
  job:
    chdir: false
  output_subdir: null  # nothing of Hydra's in run_dir: a refused second run writes nothing there (docs/reliability.md)
