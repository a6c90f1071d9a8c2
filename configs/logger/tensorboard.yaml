# TensorBoard events under <run_dir>/logs (needs the tensorboard package).
backend: tensorboard
progress_bar: true
