# A SLURM cluster: Hydra's submitit launcher, one job (1 CPU) per process of populations (the preset's n_jobs).
# Needs the cluster extra: pip install "dogsheep-marl[cluster]" (hydra-submitit-launcher).
# Its plugin code is tested without a cluster through hydra/launcher=submitit_local (the same
# launcher with submitit's local executor: tests/test_install.py); what only a real cluster can
# show (sbatch, partitions, time limits, array jobs) is in docs/reproduce.md.
#   python train/dqn.py -m hydra/launcher=slurm hydra.launcher.partition=cpu model=dqn,dqn_t seed=0,1,2
#   python train/reproduce.py paper launcher=slurm
# Finished runs are skipped and killed ones resume (resume=true), so a sweep can be resubmitted as is.
defaults:
  - submitit_slurm
  - _self_
timeout_min: 60          # a paper process of populations takes about 7 minutes on one core
cpus_per_task: 1
mem_gb: 4
nodes: 1
tasks_per_node: 1
array_parallelism: 64    # jobs at once
partition: null          # set hydra.launcher.partition=<yours>
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
