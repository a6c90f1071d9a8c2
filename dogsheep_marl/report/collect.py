"""Every run's results in one table, and statistics over seeds.

A row per run directory holding a ``results.json`` (``<runs>/<model>/eta<η>/seed<s>/``):
what the training wrote (its budget, wall time and provenance) and the
report's grade of its checkpoint (:mod:`.evaluations`).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from ..atomic import atomic_path
from ..provenance import code_hash
from ..runfiles import RESULTS

COLUMNS = (
    "model", "algorithm", "speed_ratio", "seed", "sheep_action", "timeout_reward", "gamma",
    "train_episodes", "train_frames", "updates", "selected_episodes", "train_wall_seconds", "wall_seconds",
    "git_commit", "git_dirty", "training_code", "grade_code",
    "paper_episodes", "paper_escape_rate", "paper_ci_low", "paper_ci_high", "paper_mean_return",
    "episodes", "escape_rate", "escape_ci_low", "escape_ci_high", "mean_return", "truncation_rate", "saturation_rate",
    "oracle_escape_rate", "regret_points", "regret_points_low", "regret_points_high", "fraction_of_oracle",
    "beats_oracle", "robust_ceiling_2", "robust_escape_rate_2", "dp_escape_probability", "dp_resolution_error",
    "above_dp", "straight_escape_rate", "random_escape_rate", "away_escape_rate", "run_dir",
)
GRADE_COLUMNS = ("episodes", "escape_rate", "escape_ci_low", "escape_ci_high", "mean_return", "truncation_rate",
                 "saturation_rate", "oracle_escape_rate", "regret_points", "regret_points_low", "regret_points_high",
                 "fraction_of_oracle", "beats_oracle")


def result_files(runs) -> list[Path]:
    """The ``results.json`` of every finished run under ``runs``, sorted."""
    return sorted(Path(runs).glob(f"*/eta*/seed*/{RESULTS}"))


def grade_row(grade: dict) -> dict:
    """A grade's columns of a table row (:data:`COLUMNS`), flat."""
    row = {k: grade[k] for k in GRADE_COLUMNS}
    paper = grade["paper"]
    row.update(paper_episodes=paper["episodes"], paper_escape_rate=paper["escape_rate"], paper_ci_low=paper["ci_low"],
               paper_ci_high=paper["ci_high"], paper_mean_return=paper["mean_return"])
    if grade["robust"] is not None:
        row.update(robust_ceiling_2=grade["robust"]["2"]["ceiling"], robust_escape_rate_2=grade["robust"]["2"]["escape_rate"],
                   dp_escape_probability=grade["dp"]["escape_probability"],
                   dp_resolution_error=grade["dp"]["resolution_error"], above_dp=grade["dp"]["above_dp"])
    if grade["baselines"] is not None:
        row.update({f"{k}_escape_rate": v for k, v in grade["baselines"].items()})
    return row


def run_row(results: dict, run_dir: str, grade: dict) -> dict:
    """One run's row (:data:`COLUMNS`): what its training wrote (budget, time,
    provenance) and ``grade``, the report's grade of its checkpoint;
    ``run_dir`` is its folder relative to the runs folder (so a committed CSV
    names no machine's paths)."""
    params = results["params"]
    row = {
        "model": results["model"], "algorithm": results["algorithm"], "speed_ratio": results["speed_ratio"],
        "seed": results["seed"], "sheep_action": params["sheep_action"], "timeout_reward": params["timeout_reward"],
        "gamma": results["config"]["model"]["gamma"],
        "train_episodes": results["train_episodes"], "train_frames": results["train_frames"],
        "updates": results["updates"], "train_wall_seconds": results["train_wall_seconds"],
        # budget.select_best: the training episode of the evaluation whose policy was kept
        "selected_episodes": (results.get("selected") or {}).get("episodes"),
        "wall_seconds": results["wall_seconds"],
        # The run's commit and training code, and the code of the grade in this row (the report's own).
        **run_provenance(results), "grade_code": code_hash("grade")[:12],
        **grade_row(grade), "run_dir": run_dir,
    }
    return {c: row.get(c) for c in COLUMNS}


PROVENANCE_COLUMNS = ("git_commit", "git_dirty", "training_code", "grade_code")


def run_provenance(results: dict, trained_by: str = "training") -> dict:
    """Where a run came from, as its ``results.json`` records it (:data:`PROVENANCE_COLUMNS`):
    the commit, whether the checkout was dirty, and the first 12 hex digits of the hashes of
    the code that trained it (the group ``trained_by``: an imitation run's is ``imitation``)
    and of the code that graded it (:mod:`dogsheep_marl.provenance`)."""
    prov = results.get("provenance", {})
    hashes = prov.get("code_hash", {})
    return {"git_commit": prov.get("git_commit"), "git_dirty": prov.get("git_dirty"),
            "training_code": (hashes.get(trained_by) or "")[:12] or None,
            "grade_code": (hashes.get("grade") or "")[:12] or None}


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
    """Every seed's value, their mean and their range: ``values, mean, low
    (the smallest), high (the largest), n``. No interval is drawn from a few
    seeds: the range is what they show, and it stays inside the metric's range."""
    values = [float(v) for v in values]
    n = len(values)
    if n == 0:
        return {"values": [], "mean": math.nan, "low": math.nan, "high": math.nan, "n": 0}
    return {"values": values, "mean": sum(values) / n, "low": min(values), "high": max(values), "n": n}


def summary_text(s: dict, mean, bound, dash: str = "–") -> str:
    """A :func:`seed_summary` as text: ``mean(mean) (bound(low)–bound(high))``; one seed's its
    mean alone, none ``—``."""
    if s["n"] == 0:
        return "—"
    if s["n"] == 1:
        return mean(s["mean"])
    return f"{mean(s['mean'])} ({bound(s['low'])}{dash}{bound(s['high'])})"


def write_report(out, lines: list[str], shipped: list[str], how: str) -> Path:
    """``<out>/report.md``: ``lines``, and a line naming the ``shipped`` files (``how`` they are
    read), written atomically; returns its path."""
    if shipped:
        lines = [*lines, f"- Shipped checkpoints (policy only; {how}): " + ", ".join(f"`{p}`" for p in shipped) + "."]
    path = Path(out) / "report.md"
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return path
