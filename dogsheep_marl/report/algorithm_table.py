"""The algorithm table's numbers: every run read from its folder, graded against the oracle, per row and η.

A *row* is what a run's own files name it: an RL run's ``model`` (its
``model.name``) and ``algorithm`` from its ``results.json``, an imitation run's
method and network (``method``, ``architecture``) with its folder's name; the
action set is the run's game's (``params.sheep_action``). Nothing here lists
algorithms or models: a run of any learner is a row.

Per run, from its ``results.json``:

* **fraction of the oracle**: its final grade's ``fraction_of_oracle``
  (:func:`dogsheep_marl.grading.grade`: the sheep's escapes ÷ those of the oracle of
  its own action set, paired on the same starts); with the time-out share
  (``truncation_rate``) and the saturation share (``saturation_rate``, continuous
  sets: first actions clipped);
* **the validation curve in fractions of the oracle**: each periodic evaluation's
  escape rate (``learning_curve.eval``, on the validation starts,
  :func:`dogsheep_marl.training.run_base.validation_seed`) ÷ the oracle's escape rate
  played on the very same validation starts (:func:`validation_oracle`), and the
  frames at which it first reaches 95% and 99% (``None``: never).

Across seeds a cell keeps every seed's value and their range
(:func:`.collect.seed_summary`); a value above 1 (a learner above the oracle on the
same starts) is flagged, never hidden: it is a bug or the oracle's resolution.
"""

from __future__ import annotations

import hashlib
import json
import statistics
from dataclasses import dataclass, field
from pathlib import Path

from .. import evaluation
from ..params import GameParams
from ..policies import ScriptedDog
from ..training.models import OBSERVATION_FEATURES, features_of
from ..training.run_base import validation_seed
from . import collect
from .evaluations import cached_json, cache_key

LEVELS = (0.95, 0.99)  # the validation curve's thresholds, fractions of the oracle


@dataclass
class Run:
    """One finished run, as the table reads it."""

    row: str
    kind: str  # "rl" or "imitation"
    algorithm: str  # an RL run's algorithm; an imitation run's method (bc, dagger)
    network: str  # the policy network's algorithm (dqn, ddpg, sac, ppo, ...)
    action_set: str
    speed_ratio: float
    seed: int
    episodes: int | None
    frames: int | None
    wall_seconds: float
    grade: dict
    curve: list = field(default_factory=list)  # (frames, episodes, fraction of the oracle) per validation
    run_dir: str = ""
    hidden: tuple = ()  # the policy network's hidden widths (a checkpoint's network)
    provenance: dict = field(default_factory=dict)  # collect.PROVENANCE_COLUMNS: the commit and code that made it
    inputs: str = ""  # what the policy network reads, where not the plain observation (inputs_of)
    started_from: str = ""  # the row whose network started its actor (model.init_actor; start_of)

    def reached(self, level: float) -> int | None:
        """The frames at the first validation at or above ``level`` of the oracle, or ``None``."""
        return next((frames for frames, _, f in self.curve if f is not None and f >= level), None)


def validation_oracle(params: GameParams, episodes: int, seed: int, cache_dir) -> float:
    """The escape rate of the oracle of ``params``' action set on the validation starts of
    ``seed`` (the first ``episodes`` of them: a run's periodic evaluations'), against eq. 11;
    cached in ``cache_dir``."""
    from ..analysis import oracle

    key = cache_key(False, table="validation_oracle", params=params.as_dict(), episodes=episodes, seed=seed)

    def compute():
        sheep = oracle.solve(params).policy()
        return {"escape_rate": evaluation.evaluate(sheep, ScriptedDog(params), params, episodes,
                                                   validation_seed(seed))["escape_rate"]}

    game = hashlib.sha256(json.dumps(params.as_dict(), sort_keys=True).encode()).hexdigest()[:12]
    name = f"validation_oracle_{params.sheep_action}_eta{params.speed_ratio!r}_n{episodes}_seed{seed}_{game}.json"
    return cached_json(Path(cache_dir) / name, key, compute)["escape_rate"]


def inputs_of(features, fourier) -> str:
    """What a policy network reads where it is not the plain observation: ``""``, or e.g.
    ``Fourier [256, 8] of the relative state`` (``training.models``' ``features``, ``fourier``)."""
    relative = features is not None and tuple(features) == OBSERVATION_FEATURES["relative"]
    read = "the relative state" if relative else ("the observation" if features is None else f"columns {list(features)}")
    if fourier is not None:
        return f"Fourier [{int(fourier[0])}, {float(fourier[1]):g}] of {read}"
    return "" if features is None else read


def start_of(init_actor) -> str:
    """The row whose run's network started an RL run's actor (``model.init_actor``: a preset's
    ``<row>/eta<η>/seed<s>/checkpoint.pt``, :mod:`.sweep`), or the checkpoint's file name for
    another one; ``""`` for none."""
    if not init_actor:
        return ""
    path = Path(str(init_actor).split(":", 1)[-1])
    return path.parts[-4] if len(path.parts) >= 4 and path.parent.name.startswith("seed") else path.name


def read_run(path: Path, runs: Path, cache_dir) -> Run:
    """The run whose ``results.json`` is ``path`` (RL or imitation)."""
    results = collect.load_results(path)
    rel = path.parent.relative_to(runs).as_posix()
    if "method" in results and "architecture" in results:  # an imitation run (training/imitation.py)
        env = results["config"]["env"]
        return Run(Path(rel).parts[0], "imitation", results["method"], results["architecture"]["algorithm"],
                   env["sheep_action"], float(env["speed_ratio"]), int(results["config"]["seed"]), None, None,
                   float(results["train_wall_seconds"]), results, [], rel, tuple(results["architecture"]["hidden"]),
                   collect.run_provenance(results, "imitation"),
                   inputs_of(results["architecture"].get("features"), results["architecture"].get("fourier")))
    params = GameParams(**results["params"])
    cfg = results["config"]
    curve = []
    rows = results["learning_curve"]["eval"]
    if rows:
        ceiling = validation_oracle(params, cfg["budget"]["periodic_eval_episodes"], cfg["eval_seed"], cache_dir)
        curve = [(r["frames"], r["episodes"], r["escape_rate"] / ceiling if ceiling else None) for r in rows]
    return Run(results["model"], "rl", results["algorithm"], results["algorithm"], params.sheep_action,
               float(results["speed_ratio"]), int(results["seed"]), int(results["train_episodes"]),
               int(results["train_frames"]), float(results["train_wall_seconds"]), results["grade"], curve, rel,
               tuple(cfg["model"].get("actor_hidden", cfg["model"]["hidden"])),  # the actor's, where it has one
               collect.run_provenance(results, "training"),
               inputs_of(features_of(cfg["model"]), cfg["model"].get("actor_fourier")),
               start_of(cfg["model"].get("init_actor")))


def read_runs(runs, cache_dir) -> list[Run]:
    """Every finished run under ``runs`` (``<row>/eta<η>/seed<s>/results.json``)."""
    runs = Path(runs)
    return [read_run(path, runs, cache_dir) for path in collect.result_files(runs)]


@dataclass
class Cell:
    """One row at one speed ratio: its seeds' runs and their summaries."""

    runs: list

    def summary(self, key: str) -> dict:
        values = [r.grade[key] for r in self.runs if r.grade.get(key) is not None]
        return collect.seed_summary(values)

    @property
    def fraction(self) -> dict:
        return self.summary("fraction_of_oracle")

    @property
    def above_oracle(self) -> list[int]:
        """The seeds whose sheep escaped more often than the oracle on the same starts."""
        return [r.seed for r in self.runs if (r.grade.get("fraction_of_oracle") or 0) > 1]

    def reached(self, level: float) -> dict:
        """The frames at which each seed's validation curve first reached ``level``: those
        that did (a summary) and how many seeds never did."""
        frames = [r.reached(level) for r in self.runs if r.kind == "rl"]
        return {**collect.seed_summary([f for f in frames if f is not None]),
                "never": sum(f is None for f in frames), "seeds": len(frames)}


@dataclass
class Row:
    """A row of the table: every run of one name."""

    name: str
    kind: str
    algorithm: str
    network: str
    action_set: str
    cells: dict  # speed ratio -> Cell
    hidden: tuple = ()
    inputs: str = ""
    started_from: str = ""

    @property
    def runs(self) -> list[Run]:
        return [r for cell in self.cells.values() for r in cell.runs]

    @property
    def episodes(self) -> list[int]:
        return sorted({r.episodes for r in self.runs if r.episodes is not None})

    @property
    def mean_frames(self) -> float | None:
        frames = [r.frames for r in self.runs if r.frames is not None]
        return statistics.fmean(frames) if frames else None

    @property
    def mean_seconds(self) -> float:
        return statistics.fmean(r.wall_seconds for r in self.runs)


def rows(runs: list[Run], order=()) -> list[Row]:
    """The runs grouped into rows: RL rows first, then imitation rows, each in the order of
    ``order`` (the preset's rows), then any other row by name; each row's runs by speed
    ratio, seeds sorted."""
    grouped: dict[str, Row] = {}
    place = {name: i for i, name in enumerate(order)}
    for r in sorted(runs, key=lambda r: (r.kind != "rl", place.get(r.row, len(place)), r.row, r.speed_ratio, r.seed)):
        row = grouped.setdefault(r.row, Row(r.row, r.kind, r.algorithm, r.network, r.action_set, {}, r.hidden, r.inputs,
                                                 r.started_from))
        row.cells.setdefault(r.speed_ratio, Cell([])).runs.append(r)
    return list(grouped.values())


def csv_rows(runs: list[Run]) -> list[dict]:
    """Every run, one flat row (``runs.csv``)."""
    out = []
    for r in runs:
        g = r.grade
        out.append({"row": r.row, "kind": r.kind, "algorithm": r.algorithm, "network": r.network,
                    "action_set": r.action_set, "speed_ratio": r.speed_ratio, "seed": r.seed,
                    "train_episodes": r.episodes, "train_frames": r.frames, "train_wall_seconds": r.wall_seconds,
                    "episodes": g.get("episodes"), "escape_rate": g.get("escape_rate"),
                    "oracle_escape_rate": g.get("oracle_escape_rate"), "fraction_of_oracle": g.get("fraction_of_oracle"),
                    "truncation_rate": g.get("truncation_rate"), "saturation_rate": g.get("saturation_rate"),
                    "beats_oracle": g.get("beats_oracle"),
                    **{f"frames_to_{round(100 * level)}": r.reached(level) for level in LEVELS},
                    **{k: r.provenance.get(k) for k in collect.PROVENANCE_COLUMNS}, "run_dir": r.run_dir})
    return out


CSV_COLUMNS = ("row", "kind", "algorithm", "network", "action_set", "speed_ratio", "seed", "train_episodes",
               "train_frames", "train_wall_seconds", "episodes", "escape_rate", "oracle_escape_rate",
               "fraction_of_oracle", "truncation_rate", "saturation_rate", "beats_oracle",
               *(f"frames_to_{round(100 * level)}" for level in LEVELS), *collect.PROVENANCE_COLUMNS, "run_dir")
