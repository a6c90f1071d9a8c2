"""The training runs a preset needs, launched as Hydra multiruns of the training scripts.

Every run is ``train/dqn.py`` or ``train/ddpg.py`` with one model, seed and
speed ratio, in ``<runs>/<model>/eta<η>/seed<seed>`` (the training config's
own layout under a preset's folder). The scripts are the package's own copies
(:func:`dogsheep_marl.resources.train_script`: the checkout's ``train/``, or
``dogsheep_marl/train/`` of an installed wheel), run by the current Python
from the current directory, so a sweep runs the same installed or not. The
runs are grouped into Hydra ``--multirun`` sweeps, one per training script and
set of runs, launched by the preset's launcher (``configs/hydra/launcher/``:
``local``, Hydra's joblib launcher with ``n_jobs`` processes; ``slurm``, its
submitit launcher on a SLURM cluster; ``submitit_local``, the same submitit
launcher code with submitit's local executor, one process per run on this
machine: how the cluster path is tested without a cluster). Every
sweep passes ``resume=true``: a finished run is skipped (its saved results are
printed) and a killed one continues from its last checkpoint, so a killed
sweep is resumed by running the same command again.

Order: the Table 2 runs first, seed by seed, then the Fig. 8 runs seed by seed,
so a sweep cut short leaves complete seeds behind.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..resources import train_script
from ..training.config import PAPER_MODELS

SAFE_PATH = re.compile(r"[\w/.\-]+")  # characters Hydra's override grammar takes unquoted


@dataclass(frozen=True)
class Sweep:
    """One Hydra multirun: every combination of its models, seeds and speed ratios."""

    algorithm: str
    models: tuple[str, ...]
    seeds: tuple[int, ...]
    speed_ratios: tuple[float, ...]

    def runs(self) -> list[tuple[str, float, int]]:
        return [(m, eta, s) for s in self.seeds for m in self.models for eta in self.speed_ratios]


def run_dir(runs: Path, model: str, speed_ratio: float, seed: int) -> Path:
    """Where a run lives: the training config's ``${model.name}/eta${env.speed_ratio}/seed${seed}``."""
    return Path(runs) / model / f"eta{float(speed_ratio)!r}" / f"seed{seed}"


def _by_algorithm(models) -> dict[str, tuple[str, ...]]:
    groups: dict[str, list[str]] = {}
    for m in models:
        groups.setdefault(PAPER_MODELS[m]["algorithm"], []).append(m)
    return {alg: tuple(ms) for alg, ms in groups.items()}


def planned_sweeps(preset: dict) -> list[Sweep]:
    """The sweeps of a preset, in launch order, each run in exactly one of them."""
    table, fig8 = preset["table"], preset["improvement"]
    sweeps = [Sweep(alg, models, (seed,), (table["speed_ratio"],))
              for seed in table["seeds"] for alg, models in _by_algorithm(table["models"]).items()]
    planned = {run for sweep in sweeps for run in sweep.runs()}
    for seed in fig8["seeds"]:
        for alg, models in _by_algorithm(fig8["models"]).items():
            etas = tuple(eta for eta in fig8["speed_ratios"] if any((m, eta, seed) not in planned for m in models))
            if etas:
                sweeps.append(Sweep(alg, models, (seed,), etas))
                planned.update(sweeps[-1].runs())
    return sweeps


def planned_runs(preset: dict) -> list[tuple[str, float, int]]:
    """Every ``(model, speed ratio, seed)`` the preset trains, in launch order."""
    return [run for sweep in planned_sweeps(preset) for run in sweep.runs()]


def run_overrides(preset: dict, algorithm: str, runs: Path) -> list[str]:
    """The Hydra overrides every run of a preset's ``algorithm`` shares (its
    model, seed and speed ratio are added per run or swept)."""
    runs = Path(runs).resolve()
    if not SAFE_PATH.fullmatch(str(runs)):
        raise ValueError(f"invalid runs folder {str(runs)!r}: Hydra overrides need a path of letters, digits and _ . - /")
    return [f"run_dir={runs}/${{model.name}}/eta${{env.speed_ratio}}/seed${{seed}}", "resume=true",
            *preset["training"]["common"], *preset["training"][algorithm]]


def command(sweep: Sweep, preset: dict, runs: Path) -> list[str]:
    """The ``python train/<algorithm>.py --multirun ...`` command line of a sweep
    (the algorithm's script is the package's own, :func:`~dogsheep_marl.resources.train_script`)."""
    launcher = [f"hydra/launcher={preset['launcher']}"]
    if preset["launcher"] == "local":
        launcher.append(f"hydra.launcher.n_jobs={preset['n_jobs']}")
    join = lambda values: ",".join(str(v) for v in values)  # noqa: E731
    # With an absolute run_dir, Hydra's job folder (sweep.dir / sweep.subdir = run_dir) is the run's own.
    return [
        sys.executable, str(train_script(sweep.algorithm)), "--multirun", *launcher,
        f"hydra.sweep.dir={Path(runs).resolve()}", *run_overrides(preset, sweep.algorithm, runs),
        f"seed={join(sweep.seeds)}", f"model={join(sweep.models)}", f"env.speed_ratio={join(sweep.speed_ratios)}",
    ]


def run_sweeps(preset: dict, runs: Path) -> list[dict]:
    """Launch every sweep of a preset in turn; returns each one's command and wall time.
    A sweep that fails raises ``RuntimeError`` naming its command."""
    timings = []
    for sweep in planned_sweeps(preset):
        cmd = command(sweep, preset, runs)
        print("+ " + " ".join(cmd[1:]), flush=True)
        start = time.perf_counter()
        done = subprocess.run(cmd)
        if done.returncode:
            raise RuntimeError(f"training sweep failed (exit {done.returncode}): {' '.join(cmd)}")
        shown = ["python", f"train/{sweep.algorithm}.py", *cmd[2:]]  # the script as the checkout names it
        timings.append({"command": " ".join(shown).replace(str(Path.cwd()) + "/", ""),
                        "runs": len(sweep.runs()), "wall_seconds": time.perf_counter() - start})
        print(f"sweep of {timings[-1]['runs']} run(s) took {timings[-1]['wall_seconds']:.0f} s", flush=True)
    return timings
