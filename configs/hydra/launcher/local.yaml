# One machine: Hydra's joblib launcher (hydra-joblib-launcher), one process per run.
#   python train/dqn.py -m hydra/launcher=local hydra.launcher.n_jobs=2 model=dqn,dqn_t seed=0,1,2
# Each run uses num_threads (1) torch threads, so n_jobs is the number of cores used.
defaults:
  - joblib
  - _self_
n_jobs: 2
prefer: processes
verbose: 0
