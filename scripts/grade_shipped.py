"""Grade the shipped checkpoints, and re-grade a stored runs.csv, with the paired grade.

    python scripts/grade_shipped.py                      # results/paper: both steps below
    python scripts/grade_shipped.py --episodes 10000     # a quicker look

1. Every checkpoint in ``<results>/checkpoints/`` is graded by
   :func:`dogsheep_marl.grading.grade` against the scripted dog on ``--episodes``
   canonical starts under the paper's reward (as the report grades runs), and the
   rows go to ``<results>/shipped_grades.csv``.
2. ``<results>/runs.csv`` written by an older grade (it divided escape rates by the
   DP's integral over all starts) gets its oracle columns recomputed on the same
   starts: each run's stored escape rate on the first ``large_episodes`` protocol
   starts is set against the oracle of its action set played on exactly those
   starts, so ``fraction_of_oracle`` and ``regret_points`` are the paired grade's
   point values. Runs whose networks were not kept cannot get the paired interval
   or the flagged-start count; those columns stay empty. The old ratio is kept,
   renamed ``fraction_of_dp_integral``. A runs.csv already in the new format is left alone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from dogsheep_marl import evaluation, grading
from dogsheep_marl.analysis.oracle import solve
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog
from dogsheep_marl.report import collect
from dogsheep_marl.training.checkpoint import load_policy

REPO = Path(__file__).resolve().parents[1]


def grade_checkpoints(results: Path, n_episodes: int) -> Path:
    rows = []
    for path in sorted((results / "checkpoints").glob("*.pt")):
        sheep = load_policy(str(path))
        print(f"grading {path.name} on {n_episodes:,} starts", file=sys.stderr, flush=True)
        g = grading.grade(sheep, sheep.params.replace(timeout_reward=True), None, n_episodes, 0)
        rows.append({"checkpoint": path.name, "speed_ratio": sheep.params.speed_ratio,
                     "sheep_action": sheep.params.sheep_action, **collect.grade_row(g)})
    out = results / "shipped_grades.csv"
    columns = ("checkpoint", "speed_ratio", "sheep_action", *(c for c in collect.COLUMNS if c in rows[0]))
    collect.write_csv(rows, out, columns)
    return out


def regrade_stored(results: Path) -> Path | None:
    path = results / "runs.csv"
    rows = collect.read_csv(path)
    if not rows or "large_escape_rate" not in rows[0]:
        return None
    oracle = {}
    for row in rows:
        key = (float(row["speed_ratio"]), row["sheep_action"], int(row["large_episodes"]))
        if key not in oracle:
            params = GameParams(speed_ratio=key[0], sheep_action=key[1])
            print(f"oracle of {key[1]} at η = {key[0]:g} on {key[2]:,} starts", file=sys.stderr, flush=True)
            oracle[key] = evaluation.evaluate(solve(params).policy(), ScriptedDog(params), params, key[2], 0)["escape_rate"]
        rate, same = float(row["large_escape_rate"]), oracle[key]
        row["fraction_of_dp_integral"] = row.pop("fraction_of_oracle")
        row["dp_escape_probability"] = row.pop("oracle_escape_rate")
        row.update(oracle_escape_rate=same, fraction_of_oracle=rate / same, regret_points=100 * (same - rate))
    columns = [c for c in rows[0] if c not in ("fraction_of_dp_integral", "dp_escape_probability", "run_dir")]
    columns += ["dp_escape_probability", "fraction_of_dp_integral", "run_dir"]
    collect.write_csv(rows, path, tuple(columns))
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=REPO / "results" / "paper")
    parser.add_argument("--episodes", type=int, default=100_000)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"wrote {grade_checkpoints(args.results, args.episodes)}")
    done = regrade_stored(args.results)
    print(f"re-graded {done}" if done else "runs.csv is already in the new format: left alone")
    return 0


if __name__ == "__main__":
    sys.exit(main())
