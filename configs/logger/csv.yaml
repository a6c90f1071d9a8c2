# Scalars as CSV under <run_dir>/logs/scalars (torchrl.record.loggers.CSVLogger).
backend: csv
progress_bar: true
