# TensorBoard events under <run_dir>/logs (needs the tensorboard package).
defaults:
  - /schema/logger@_here_: default
  - _self_
backend: tensorboard
