"""The self-play report's numbers, read from every run's own ``results.json``.

A :class:`Run` is one finished self-play run: its folder, η and seed, the game's value, both
sides' exploitability and their sum, NashConv, in escape points (``exploitability`` of its
results, :mod:`dogsheep_marl.training.selfplay_exploitability`), its budget and its curve.
:func:`cell` summarises the seeds of one folder at one η against the targets: a target holds
where every seed meets it (the issue asks it of every seed).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..runfiles import RESULTS
from . import collect
from .sweep import run_dir


@dataclass
class Run:
    folder: str
    speed_ratio: float
    seed: int
    results: dict

    @property
    def results_dir(self) -> str:
        """The run's folder relative to the runs folder (``<folder>/eta<η>/seed<s>``)."""
        return run_dir(Path(), self.folder, self.speed_ratio, self.seed).as_posix()

    @property
    def exploitability(self) -> dict:
        return self.results["exploitability"]

    @property
    def curve(self) -> list[tuple]:
        """``[(frames, dog, sheep), ...]``: the periodic gradings (validation starts), then the final grade."""
        rows = [(r["frames"], r["dog_exploitability"], r["sheep_exploitability"])
                for r in self.results["learning_curve"]["eval"]
                if r.get("dog_exploitability") is not None and r.get("sheep_exploitability") is not None]
        e = self.exploitability
        if e["dog"] is not None and e["sheep"] is not None:
            rows.append((self.results["train_frames"], e["dog"], e["sheep"]))
        return rows


def read_runs(runs, planned) -> tuple[list[Run], list[tuple]]:
    """The finished runs of ``planned`` (``(folder, η, seed)``) and the planned ones not finished."""
    found, missing = [], []
    for folder, eta, seed in planned:
        path = run_dir(Path(runs), folder, eta, seed) / RESULTS
        if path.is_file():
            found.append(Run(folder, eta, seed, collect.load_results(path)))
        else:
            missing.append((folder, eta, seed))
    return found, missing


def runs_of(found: list[Run], folder: str, eta: float) -> list[Run]:
    return sorted((r for r in found if r.folder == folder and r.speed_ratio == eta), key=lambda r: r.seed)


def cell(runs: list[Run], dog_target: float, sheep_target: float) -> dict:
    """The seeds' numbers at one pair and η, in points, and whether each target holds on every seed."""
    e = [r.exploitability for r in runs]
    dog = collect.seed_summary(x["dog"] for x in e if x["dog"] is not None)
    sheep = collect.seed_summary(x["sheep"] for x in e if x["sheep"] is not None)
    nash = collect.seed_summary(x["nash_conv"] for x in e if x["nash_conv"] is not None)
    return {"seeds": [r.seed for r in runs], "value": runs[0].results["game_value"] if runs else None,
            "dog": dog, "sheep": sheep, "nash_conv": nash,
            # The last graded dog's exploitability (the same exact measure): what the run would end with
            # under selfplay.dog_selection=last, beside the chosen dog's.
            "dog_last": collect.seed_summary(x for x in map(_last_dog, runs) if x is not None),
            "dog_misses": [r.seed for r, x in zip(runs, e) if x["dog"] is None or x["dog"] > dog_target],
            "sheep_misses": [r.seed for r, x in zip(runs, e) if x["sheep"] is None or x["sheep"] > sheep_target],
            "sheep_within_interval": [r.seed for r, x in zip(runs, e) if x["sheep_ci"] and x["sheep_ci"][0] <= sheep_target
                                      and x["sheep"] > sheep_target],
            "episodes": sorted({r.results["train_episodes"] for r in runs}),
            "grade_episodes": sorted({x["sheep_episodes"] for x in e if x["sheep_episodes"]}),
            "frames": collect.seed_summary(r.results["train_frames"] for r in runs)}


def _last_dog(run: Run) -> float | None:
    """The dog's exploitability at the run's last periodic grading (``None`` without one)."""
    graded = run.results["learning_curve"].get("eval")
    return graded[-1].get("dog_exploitability") if graded else None


def points(s: dict) -> str:
    """``+0.12 (−0.05 – +0.40)``: the seeds' mean and smallest–largest, in points."""
    return collect.summary_text(s, lambda x: f"{x:+.2f}", lambda x: f"{x:+.2f}", " – ")


def verdict(misses: list[int], n: int) -> str:
    """``holds`` (every seed) or ``missed (seeds 1, 2)``."""
    if n == 0:
        return "—"
    return "holds" if not misses else f"**missed** (seed{'s' if len(misses) > 1 else ''} {', '.join(map(str, misses))})"


def still_falling(run: Run, side: int) -> bool:
    """Whether a run's curve of a side (1: the dog, 2: the sheep) fell at its last point."""
    c = run.curve
    return len(c) >= 2 and c[-1][side] < c[-2][side]
