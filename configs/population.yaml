# Train populations: many runs of one algorithm stepped together in one process
# (dogsheep_marl/training/population.py, docs/population.md).
#   python train/population.py spec=populations.json
#   python train/population.py -m hydra/launcher=local hydra.launcher.n_jobs=2 spec=a.json,b.json
# train/reproduce.py writes the spec files (one per process) and launches them so.
# A spec is JSON: {"populations": [{"name": ..., "state_dir": ..., "members": [run config, ...]}]},
# each run config what train/dqn.py or train/ddpg.py resolves (a member is a whole run).
defaults:
  - _self_

spec: ???          # the spec file
device: cpu        # where the populations train (cuda works; CI tests the CPU)
num_threads: 1     # torch.set_num_threads
progress_bar: true

hydra:
  run:
    dir: .
  sweep:
    dir: .
    subdir: .
  job:
    chdir: false
  output_subdir: null
