# Scalars as CSV under <run_dir>/logs/scalars (torchrl.record.loggers.CSVLogger): the schema's (LoggerSchema).
defaults:
  - /schema/logger@_here_: default
  - _self_
