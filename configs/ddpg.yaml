# The paper's DDPG sheep (Xu et al. 2022, §5.3 and §6) against the scripted dog.
#   python train/ddpg.py                     # DDPG at speed ratio 2, seed 0
#   python train/ddpg.py model=ddpg_t        # DDPG-T: no time-out reward
#   python train/ddpg.py env.speed_ratio=3 model.actor_lr=3e-4 budget=smoke
# A killed run continues with the same command plus resume=true.
defaults:
  - env: default
  - model: ddpg
  - collector: single
  - budget: paper
  - logger: csv
  - override hydra/job_logging: stdout  # log to the terminal, not to a file in run_dir
  - _self_

trainer: population  # population: the stacked trainer (one member); collector: TorchRL's Collector (env.backend, collector.*)
seed: 0           # torch, NumPy, Python and (derived) env seeds
eval_seed: 0      # the canonical evaluation's start states (dogsheep evaluate --seed)
num_threads: 1    # torch.set_num_threads
run_dir: runs/${model.name}/eta${env.speed_ratio}/seed${seed}
resume: false     # continue the checkpoint in run_dir (same config required)
overwrite: false  # replace the checkpoint and results in run_dir

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: .
    subdir: ${run_dir}
  job:
    chdir: false
  output_subdir: null  # nothing of Hydra's in run_dir: a refused second run writes nothing there (docs/reliability.md)
