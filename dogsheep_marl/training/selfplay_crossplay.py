"""Cross-play: every finished self-play run's final dog against every run's final sheep.

:func:`cross_play` loads the ``dog.pt`` and ``sheep.pt`` of each run folder (finished: its
``results.json`` is a self-play run's), checks that all are of one game, and plays every
dog against every sheep on the same protocol starts (:func:`dogsheep_marl.evaluation.evaluate`,
the first ``n_episodes`` starts of ``seed``): a matrix of escape rates, dogs as rows, sheep as
columns, each with its 95% Wilson interval. The diagonal is each run against itself; where
the seeds found the same equilibrium every row and column is flat near the game's value.
:func:`write_cross_play` writes it as ``crossplay.csv``, ``crossplay.json`` and a heatmap,
``crossplay.png``. The command line: ``dogsheep crossplay RUN_DIR RUN_DIR ... --out DIR``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os

from .. import evaluation
from ..atomic import atomic_write, write_json
from ..errors import ConfigError
from ..runfiles import DOG_CHECKPOINT, RESULTS, SHEEP_CHECKPOINT

FILES = {"csv": "crossplay.csv", "json": "crossplay.json", "png": "crossplay.png"}


def _finished_run(run_dir: str) -> dict:
    """A finished self-play run's final policies and its results (refused, naming the folder, otherwise)."""
    from .checkpoint import load_policy

    path = os.path.join(run_dir, RESULTS)
    if not os.path.isfile(path):
        raise ConfigError(f"invalid run folder {run_dir!r}: no {RESULTS} (cross-play takes finished self-play runs)")
    with open(path) as fh:
        results = json.load(fh)
    if results.get("kind") != "selfplay":
        raise ConfigError(f"invalid run folder {run_dir!r}: its {RESULTS} is not a self-play run's "
                          f"(kind={results.get('kind')!r})")
    return {"dog": load_policy(os.path.join(run_dir, DOG_CHECKPOINT)),
            "sheep": load_policy(os.path.join(run_dir, SHEEP_CHECKPOINT)), "results": results}


def _labels(run_dirs: list[str]) -> list[str]:
    """Each folder's path below the folders' common parent (the folder's own name if that is all)."""
    full = [os.path.abspath(d) for d in run_dirs]
    if len(set(full)) != len(full):
        raise ConfigError("invalid cross-play: a run folder is named twice")
    parent = os.path.commonpath(full) if len(full) > 1 else os.path.dirname(full[0])
    return [os.path.relpath(f, parent) if f != parent else os.path.basename(f) for f in full]


def _one_game(runs: list[dict], labels: list[str]):
    params = runs[0]["dog"].params
    for label, run in zip(labels, runs):
        for side in ("dog", "sheep"):
            other = run[side].params
            if other != params:
                field = next(f.name for f in dataclasses.fields(params) if getattr(params, f.name) != getattr(other, f.name))
                raise ConfigError(f"invalid cross-play: run {label!r}'s {side} plays {field}={getattr(other, field)!r}, "
                                  f"run {labels[0]!r}'s dog {getattr(params, field)!r}; cross-play needs one game")
    return params


def cross_play(run_dirs: list[str], n_episodes: int = 10_000, seed: int = 0) -> dict:
    """Every run's final dog (rows) against every run's final sheep (columns) on the same
    ``n_episodes`` starts of ``seed``: ``escape_rate[i][j]`` is sheep ``j``'s escape rate
    against dog ``i``, with ``ci_low``/``ci_high``; ``game_value`` is the runs' value."""
    if len(run_dirs) < 1:
        raise ConfigError("invalid cross-play: no run folder given")
    if n_episodes < 1:
        raise ConfigError(f"invalid cross-play episodes={n_episodes}: must be >= 1")
    labels = _labels(run_dirs)
    runs = [_finished_run(d) for d in run_dirs]
    params = _one_game(runs, labels)
    cells = [[evaluation.evaluate(s["sheep"], d["dog"], params, n_episodes, seed) for s in runs] for d in runs]
    pick = lambda key: [[cell[key] for cell in row] for row in cells]  # noqa: E731
    return {"runs": labels, "run_dirs": [os.path.abspath(d) for d in run_dirs], "dogs": "rows", "sheep": "columns",
            "escape_rate": pick("escape_rate"), "ci_low": pick("ci_low"), "ci_high": pick("ci_high"),
            "episodes": n_episodes, "seed": seed, "game_value": runs[0]["results"].get("game_value"),
            "params": params.as_dict()}


def write_cross_play(result: dict, out_dir: str) -> dict:
    """Write the matrix as CSV (``dog \\ sheep`` header, one row per dog), JSON and a PNG heatmap
    into ``out_dir``; returns ``{kind: path}``."""
    os.makedirs(out_dir, exist_ok=True)
    paths = {kind: os.path.join(out_dir, name) for kind, name in FILES.items()}
    labels = result["runs"]

    def write_csv(fh):
        out = csv.writer(fh)
        out.writerow(["dog \\ sheep", *labels])
        for label, row in zip(labels, result["escape_rate"]):
            out.writerow([label, *(f"{x:.6f}" for x in row)])

    atomic_write(paths["csv"], write_csv, "w")
    write_json(paths["json"], result)
    heatmap(paths["png"], result)
    return paths


def heatmap(path: str, result: dict) -> None:
    """The escape-rate matrix as a heatmap, each cell annotated, the game's value in the title."""
    from .plot import plt

    labels, rates = result["runs"], result["escape_rate"]
    n = len(labels)
    fig, ax = plt.subplots(figsize=(2.2 + 1.1 * n, 1.8 + 0.9 * n), dpi=120)
    image = ax.imshow(rates, cmap="viridis", vmin=0, vmax=1)
    for i in range(n):
        for j in range(n):
            ax.text(j, i, f"{rates[i][j]:.3f}", ha="center", va="center", fontsize=8,
                    color="k" if rates[i][j] > 0.6 else "w")
    ax.set_xticks(range(n), labels, rotation=45, ha="right", fontsize=7)
    ax.set_yticks(range(n), labels, fontsize=7)
    ax.set_xlabel("sheep (final)")
    ax.set_ylabel("dog (final)")
    value = result.get("game_value")
    ax.set_title(f"cross-play: escape rate, {result['episodes']} same starts"
                 + ("" if value is None else f"\n(game value {value:.3f})"), fontsize=9)
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png"))
    plt.close(fig)


def format_cross_play(result: dict) -> str:
    """The matrix as text: the runs numbered, one line per dog."""
    labels = result["runs"]
    lines = [f"cross-play: escape rate of each run's sheep (columns) against each run's dog (rows), "
             f"{result['episodes']} same starts (seed {result['seed']})",
             *(f"  {i}: {label}" for i, label in enumerate(labels)),
             "dog \\ sheep " + "".join(f"{j:>8}" for j in range(len(labels)))]
    lines += [f"{i:>11} " + "".join(f"{x:8.3f}" for x in row) for i, row in enumerate(result["escape_rate"])]
    if result.get("game_value") is not None:
        lines.append(f"game value {result['game_value']:.3f}")
    return "\n".join(lines)


def run_cross_play(run_dirs: list[str], n_episodes: int, seed: int, out_dir: str) -> str:
    """``dogsheep crossplay``: play, write the files, and return what to print."""
    result = cross_play(run_dirs, n_episodes, seed)
    paths = write_cross_play(result, out_dir)
    return format_cross_play(result) + "\nwrote " + ", ".join(paths.values())
