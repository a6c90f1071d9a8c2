"""Grading a trained sheep: ``results.json`` with provenance, and its one-paragraph summary.

The trained sheep is evaluated by the canonical protocol
(:func:`dogsheep_marl.evaluation.evaluate`) against the dog it trained with, and
set between the oracle's escape probability for its action set (the ceiling)
and two baselines. The baselines are played with ``sheep_action="continuous"``:
the straight sheep needs ``δ = 0``, which the two-action sets cannot express,
and the random sheep's ``δ ~ U[−π/2, π/2]`` is the same whatever the action set.
"""

from __future__ import annotations

import importlib.metadata
import platform
import subprocess
import sys
from pathlib import Path

from .. import evaluation
from ..analysis.oracle import oracle_escape_rate, solve
from ..params import GameParams
from ..policies import RandomSheep, StraightSheep

PACKAGES = ("dogsheep-marl", "torch", "torchrl", "tensordict", "pettingzoo", "gymnasium", "numpy",
            "hydra-core", "omegaconf", "matplotlib")
TARGET_FRACTION = 0.95  # the target: 95% of the oracle's escape rate
EVAL_FIELDS = ("episodes", "escape_rate", "ci_low", "ci_high", "mean_return", "capture_rate",
               "truncation_rate", "mean_length", "by_birth_region", "protocol_version", "seed")


def _git(*args: str) -> str | None:
    """A read-only git query in the package's checkout, or ``None`` outside one."""
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(["git", "--no-optional-locks", "-C", str(root), *args],
                             capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def provenance() -> dict:
    """Where a result came from: git commit (and whether the tree had changes),
    Python, platform and the versions of the packages that compute it."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "git_commit": _git("rev-parse", "HEAD"),
        "git_dirty": None if status is None else bool(status),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "command": sys.argv,
        "packages": versions,
        "evaluation_protocol": evaluation.PROTOCOL_VERSION,
    }


def baselines(dog, params: GameParams, n_episodes: int, seed: int) -> dict:
    """Escape rates of the straight and random sheep on the same protocol starts."""
    continuous = params.replace(sheep_action="continuous")
    return {
        name: evaluation.evaluate(cls(continuous), dog, continuous, n_episodes, seed)["escape_rate"]
        for name, cls in (("straight", StraightSheep), ("random", RandomSheep))
    }


def grade(sheep, dog, params: GameParams, n_episodes: int, seed: int, against_scripted_dog: bool = True) -> dict:
    """The graded evaluation of a sheep: ``eval``, ``oracle_escape_rate`` (the
    oracle's escape probability, the ceiling), ``fraction_of_oracle``,
    ``oracle_same_starts`` (the oracle sheep's escape rate on the same start
    states: a comparison free of the evaluation's sampling noise) and
    ``baselines``. The oracle is solved against the scripted dog, so its fields
    are ``None`` for a run against another dog."""
    result = evaluation.evaluate(sheep, dog, params, n_episodes, seed)
    graded = {"eval": {k: result[k] for k in EVAL_FIELDS}, "oracle_escape_rate": None,
              "fraction_of_oracle": None, "oracle_same_starts": None}
    if against_scripted_dog:
        oracle = float(oracle_escape_rate(params))
        graded["oracle_escape_rate"] = oracle
        graded["fraction_of_oracle"] = result["escape_rate"] / oracle if oracle > 0 else None
        graded["oracle_same_starts"] = evaluation.evaluate(solve(params).policy(), dog, params, n_episodes, seed)["escape_rate"]
    graded["baselines"] = baselines(dog, params, n_episodes, seed)
    return graded


def summary(results: dict) -> str:
    """The graded result in a few lines, as the training scripts print it."""
    ev, frac = results["eval"], results["fraction_of_oracle"]
    lines = [
        f"{results['model']} ({results['algorithm']}, sheep_action={results['params']['sheep_action']}) "
        f"at speed ratio {results['speed_ratio']:g}, seed {results['seed']}: "
        f"{results['train_episodes']} training episodes, {results['train_frames']} frames, "
        f"{results['wall_seconds']:.0f} s",
        f"  escape rate {ev['escape_rate']:.3f}  95% CI [{ev['ci_low']:.3f}, {ev['ci_high']:.3f}]  "
        f"over {ev['episodes']} evaluation episodes (mean return {ev['mean_return']:.2f})",
    ]
    if frac is None:
        lines.append("  oracle: not computed (it is solved against the scripted dog only)")
    else:
        met = "met" if frac >= TARGET_FRACTION else "not met"
        lines.append(f"  oracle {results['oracle_escape_rate']:.3f} ({results['oracle_same_starts']:.3f} on the same starts)"
                     f"  ->  {100 * frac:.1f}% of the oracle (target {100 * TARGET_FRACTION:.0f}%: {met})")
    lines += [
        f"  baselines: straight {results['baselines']['straight']:.3f}, random {results['baselines']['random']:.3f}",
        f"  run directory: {results['run_dir']}",
    ]
    return "\n".join(lines)
