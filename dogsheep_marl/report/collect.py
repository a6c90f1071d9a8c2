"""Every run's results in one table, and statistics over seeds.

A row per run directory holding a ``results.json`` (``<runs>/<model>/eta<η>/seed<s>/``):
what the training wrote (its own 500-episode evaluation, the oracle and the
baselines it was graded against, its budget and wall time) and, when given,
the report's evaluations of its checkpoint (:mod:`.evaluations`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
from pathlib import Path

from scipy import stats

from ..atomic import atomic_path
from ..training.loop import RESULTS

COLUMNS = (
    "model", "algorithm", "speed_ratio", "seed", "sheep_action", "timeout_reward",
    "train_episodes", "train_frames", "updates", "train_wall_seconds", "wall_seconds",
    "escape_rate", "ci_low", "ci_high", "mean_return_own_reward", "eval_episodes",
    "oracle_escape_rate", "fraction_of_oracle", "straight_escape_rate", "random_escape_rate",
    "paper_escape_rate", "paper_mean_return", "large_episodes", "large_escape_rate", "large_ci_low",
    "large_ci_high", "large_mean_return", "large_truncation_rate", "run_dir",
)


def result_files(runs) -> list[Path]:
    """The ``results.json`` of every finished run under ``runs``, sorted."""
    return sorted(Path(runs).glob(f"*/eta*/seed*/{RESULTS}"))


def run_row(results: dict, run_dir: str, paper: dict | None = None, large: dict | None = None) -> dict:
    """One run's row (:data:`COLUMNS`); ``run_dir`` is its folder relative to the
    runs folder (so a committed CSV names no machine's paths); ``paper`` and
    ``large`` are its evaluations on 500 and on N episodes under the paper's reward."""
    ev, params = results["eval"], results["params"]
    row = {
        "model": results["model"], "algorithm": results["algorithm"], "speed_ratio": results["speed_ratio"],
        "seed": results["seed"], "sheep_action": params["sheep_action"], "timeout_reward": params["timeout_reward"],
        "train_episodes": results["train_episodes"], "train_frames": results["train_frames"],
        "updates": results["updates"], "train_wall_seconds": results["train_wall_seconds"],
        "wall_seconds": results["wall_seconds"], "escape_rate": ev["escape_rate"], "ci_low": ev["ci_low"],
        "ci_high": ev["ci_high"], "mean_return_own_reward": ev["mean_return"], "eval_episodes": ev["episodes"],
        "oracle_escape_rate": results["oracle_escape_rate"], "fraction_of_oracle": results["fraction_of_oracle"],
        "straight_escape_rate": results["baselines"]["straight"], "random_escape_rate": results["baselines"]["random"],
        "run_dir": run_dir,
    }
    if paper is not None:
        row.update(paper_escape_rate=paper["escape_rate"], paper_mean_return=paper["mean_return"])
    if large is not None:
        row.update(large_episodes=large["episodes"], large_escape_rate=large["escape_rate"],
                   large_ci_low=large["ci_low"], large_ci_high=large["ci_high"], large_mean_return=large["mean_return"],
                   large_truncation_rate=large["truncation_rate"])
    return {c: row.get(c) for c in COLUMNS}


def load_results(path) -> dict:
    return json.loads(Path(path).read_text())


def write_csv(rows: list[dict], path, columns=COLUMNS) -> None:
    """The rows as CSV with a header of ``columns`` (default: a run's), written atomically."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    with atomic_path(path) as tmp:
        Path(tmp).write_text(out.getvalue())


def read_csv(path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def seed_summary(values) -> dict:
    """The mean over seeds with its 95% Student-t interval (``low = high = mean``
    for a single seed, which has no spread to measure): ``mean, low, high, n``."""
    values = [float(v) for v in values]
    n = len(values)
    if n == 0:
        return {"mean": math.nan, "low": math.nan, "high": math.nan, "n": 0}
    mean = sum(values) / n
    if n == 1:
        return {"mean": mean, "low": mean, "high": mean, "n": 1}
    half = stats.t.ppf(0.975, n - 1) * statistics.stdev(values) / math.sqrt(n)
    return {"mean": mean, "low": mean - half, "high": mean + half, "n": n}
