"""Scalar logs through TorchRL's loggers, kept consistent across a resumption.

The CSV logger writes ``<run_dir>/logs/scalars/<name>.csv`` (rows ``step,value``,
the step being the number of finished training episodes). A run killed after
its last checkpoint may have logged rows the resumed run will log again, so on
resuming the CSV files are rewritten from the rows the checkpoint holds.
TensorBoard event files cannot be rewritten; a resumed TensorBoard log may show
those steps twice.
"""

from __future__ import annotations

import os
from pathlib import Path

from torchrl.record.loggers import Logger, get_logger

from ..atomic import atomic_write
from ..compat import csv_logger_rows

LOG_DIR = "logs"


def make_logger(backend: str, run_dir: str) -> Logger | None:
    """A TorchRL logger writing under ``run_dir/logs``, or ``None`` for ``"none"``."""
    if backend == "none":
        return None
    return get_logger(backend, logger_name=run_dir, experiment_name=LOG_DIR)


def restore_logger(logger: Logger | None, state: dict | None, backend: str, run_dir: str) -> None:
    """Give a fresh logger the counters and rows of a checkpoint, and make the
    CSV files hold exactly those rows."""
    if logger is None or state is None:
        return
    logger.load_state_dict(state)
    if backend != "csv":
        return
    scalars_dir = Path(run_dir) / LOG_DIR / "scalars"
    kept = {str(scalars_dir / f"{name}.csv"): rows for name, rows in csv_logger_rows(logger).items()}
    for path in scalars_dir.rglob("*.csv"):
        if str(path) not in kept:
            os.unlink(path)
    for path, rows in kept.items():
        text = "".join(f"{step},{float(value)}\n" for step, value in rows)
        atomic_write(path, lambda fh, text=text: fh.write(text), mode="w")
