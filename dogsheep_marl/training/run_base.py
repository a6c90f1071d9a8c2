"""The run base: what every kind of run shares.

Three trainers write runs: the population trainer (:mod:`.population`, what
``train/dqn.py`` and ``train/ddpg.py`` run), TorchRL's collector trainer
(:mod:`.loop`, ``trainer=collector``) and self-play (:mod:`.selfplay`). They
share, from here:

* **the run directory**: its file names (:data:`CHECKPOINT`, :data:`RESULTS`,
  :data:`CURVE`, :data:`LOG_DIR`), :func:`prepare_run_dir` (a directory holding a
  run is never overwritten by accident: ``resume=true`` continues it,
  ``overwrite=true`` removes what the run owns), :func:`finished_results` (a
  finished run with the same config is not trained again);
* **the counters**: :class:`Progress` (episodes, frames, escapes, the recent
  escape rate, the evaluation and training histories; saved in checkpoints) and
  :func:`crossed`, the test that decides every periodic action (evaluation, log
  row, checkpoint) in episodes, the paper's unit;
* **the periodic evaluation**: :func:`validation_seed` (its starts, never the final
  grade's) and :meth:`Progress.add_evaluation`, the canonical evaluation's row in
  the history and the logs;
* **the progress bar** (:func:`progress_bar`) and **the logs**
  (:func:`make_logger`, :func:`restore_logger`, :func:`log_scalars`);
* **the seeds**: :func:`derive_seed`, :func:`seed_everything`, :func:`rng_state`;
* **the results** of a sheep trained against a fixed dog:
  :func:`write_sheep_results` (``results.json``, the learning curve, the final log
  row).

The checkpoint files themselves are :mod:`.checkpoint`'s (atomic writes, the
stripped policy format).
"""

from __future__ import annotations

import json
import os
import random
import shutil
import time
import zlib
from collections import deque
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torchrl.record.loggers import Logger, get_logger
from tqdm import tqdm

from ..atomic import atomic_write, write_json
from ..compat import csv_logger_rows
from ..errors import ConfigError
from ..provenance import provenance
from ..rules import Outcome
from ..runfiles import CHECKPOINT, CURVE, LOG_DIR, RESULTS  # the run directory's names, in one place
from ..runlock import acquire as lock_run_dir, release as unlock_run_dir
from .config import config_differences
from .plot import learning_curve

OWNED = (CHECKPOINT, RESULTS, CURVE, LOG_DIR)  # what overwrite=true removes from a training run
RECENT = 100  # training episodes in the progress bar's escape rate


# -- seeds ----------------------------------------------------------------------------------
def derive_seed(seed: int, stream: str) -> int:
    """A seed for one random stream of a run, independent of the others."""
    return int(np.random.SeedSequence([seed, zlib.crc32(stream.encode())]).generate_state(1)[0])


def validation_seed(eval_seed: int) -> int:
    """The seed of the periodic evaluations' starts: derived from ``eval_seed`` so
    that they are never the final grade's (:func:`dogsheep_marl.evaluation.start_states`
    of ``eval_seed``). A policy selected on them (``budget.select_best``) is then
    graded on starts it was not chosen on."""
    return derive_seed(eval_seed, "validation")


# -- the best validation policy (budget.select_best) -------------------------------------------
def _selection_key(entry: dict, budget) -> tuple[bool, float]:
    """What :func:`keep_if_best` ranks a validated policy by: first whether at most
    ``budget.select_max_truncation`` of its validation episodes timed out (a policy
    that waits is not kept while one that does not is at hand), then its escape rate."""
    return entry.get("truncation_rate", 0.0) <= budget.select_max_truncation, entry["escape_rate"]


def keep_if_best(best: dict | None, budget, episodes: int, row: dict, network: torch.nn.Module) -> dict | None:
    """``budget.select_best``, both trainers' rule: after a periodic evaluation
    (``row``, on the validation starts, after ``episodes`` episodes) the policy
    ``network`` is kept when it ranks strictly above the best so far (``best``; so
    the first of equal ones stays): a policy within ``budget.select_max_truncation``
    time-outs ranks above any beyond it, and among those alike the one that escapes
    more often ranks higher (with the limit's default, 1, the escape rate alone).
    Returns the best so far: ``{"episodes", "escape_rate", "truncation_rate",
    "state_dict"}`` (a copy of the weights), or ``None`` without ``select_best``."""
    if not budget.select_best or (best is not None and
                                         _selection_key(row, budget) <= _selection_key(best, budget)):
        return best
    return {"episodes": episodes, "escape_rate": row["escape_rate"], "truncation_rate": row.get("truncation_rate", 0.0),
            "state_dict": {k: v.detach().clone() for k, v in network.state_dict().items()}}


def selection_record(best: dict | None, budget) -> dict | None:
    """What ``results.json`` records of the kept policy (``selected``): its episode and
    validation escape rate, and how many validation starts that was on."""
    if best is None:
        return None
    return {"episodes": best["episodes"], "validation_escape_rate": best["escape_rate"],
            "validation_truncation_rate": best.get("truncation_rate", 0.0),
            "validation_episodes": budget.periodic_eval_episodes}


def seed_everything(seed: int) -> None:
    """Seed torch (weights, ε-greedy and noise draws, replay sampling), NumPy and Python."""
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)


def rng_state() -> dict:
    """The global torch, NumPy and Python random states (for a checkpoint)."""
    np_state = np.random.get_state(legacy=False)
    np_state["state"] = {"key": np_state["state"]["key"].tolist(), "pos": int(np_state["state"]["pos"])}
    return {"torch": torch.get_rng_state(), "numpy": np_state, "python": random.getstate()}


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np_state = dict(state["numpy"])
    np_state["state"] = {"key": np.array(np_state["state"]["key"], np.uint32), "pos": np_state["state"]["pos"]}
    np.random.set_state(np_state)
    random.setstate(state["python"])


# -- counters -------------------------------------------------------------------------------
def crossed(before: int, after: int, every: int) -> bool:
    """Whether a multiple of ``every`` lies in ``(before, after]`` (never for ``every = 0``):
    a periodic action is due when a run's episode count crosses one."""
    return every > 0 and after // every > before // every


class Progress:
    """Counters and histories of a run (all saved in its checkpoints)."""

    def __init__(self):
        self.episodes = 0
        self.frames = 0
        self.escapes = 0
        self.updates = 0
        self.recent = deque(maxlen=RECENT)  # 1 per escaped recent training episode, else 0
        self.wall_seconds = 0.0
        self.history = {"train": [], "eval": []}
        self.losses: dict[str, list[float]] = {}  # since the last log row
        self.finished = False

    def record(self, outcomes, frames: int) -> None:
        """Count finished episodes (their :class:`~dogsheep_marl.rules.Outcome` codes) and frames."""
        escaped = [int(o) == int(Outcome.ESCAPED) for o in (outcomes.tolist() if hasattr(outcomes, "tolist") else outcomes)]
        self.episodes += len(escaped)
        self.escapes += sum(escaped)
        self.recent.extend(int(e) for e in escaped)
        self.frames += frames

    @property
    def recent_escape_rate(self) -> float:
        return sum(self.recent) / len(self.recent) if self.recent else float("nan")

    @property
    def train_escape_rate(self) -> float | None:
        return self.escapes / self.episodes if self.episodes else None

    def add_evaluation(self, ev: dict, logger: Logger | None) -> dict:
        """A periodic evaluation (:func:`dogsheep_marl.evaluation.evaluate`'s
        result) as a row of the history and of the logs; returns the row."""
        row = {"episodes": self.episodes, "frames": self.frames,
               **{k: ev[k] for k in ("escape_rate", "ci_low", "ci_high", "mean_return", "truncation_rate")}}
        self.history["eval"].append(row)
        log_scalars(logger, {"eval/escape_rate": ev["escape_rate"], "eval/mean_return": ev["mean_return"],
                             "eval/truncation_rate": ev["truncation_rate"]}, self.episodes)
        return row

    def postfix(self) -> dict:
        """What the progress bar shows beside the count."""
        last = self.history["eval"][-1]["escape_rate"] if self.history["eval"] else float("nan")
        return {"escape": f"{self.recent_escape_rate:.2f}", "eval": f"{last:.2f}"}

    def state_dict(self) -> dict:
        state = {k: v for k, v in vars(self).items() if k != "recent"}
        state["recent"] = list(self.recent)
        return state

    def load_state_dict(self, state: dict) -> None:
        for key, value in state.items():
            setattr(self, key, deque(value, maxlen=RECENT) if key == "recent" else value)


def sheep_schedule(p: Progress, budget, before: int, sheep, dog, params, eval_seed: int, logger: Logger | None,
                   best: dict | None, scalars) -> dict | None:
    """What a sheep run does when its episodes go from ``before`` to ``p.episodes``, whichever
    driver steps it (:mod:`.population`, :mod:`.loop`): every ``eval_every`` episodes the
    canonical evaluation of its greedy policy (``sheep()``, a plain policy) against ``dog``
    on the validation starts, and ``budget.select_best``'s choice (:func:`keep_if_best`);
    every ``log_every`` episodes a log row: the recent training escape rate and
    ``scalars()`` (frames, updates, exploration, the losses' means). Returns the best
    evaluated policy so far."""
    from .. import evaluation

    if crossed(before, p.episodes, budget.eval_every):
        policy = sheep()
        row = p.add_evaluation(evaluation.evaluate(policy, dog, params, budget.periodic_eval_episodes,
                                                   validation_seed(eval_seed)), logger)
        best = keep_if_best(best, budget, p.episodes, row, policy.network)
    if crossed(before, p.episodes, budget.log_every):
        p.history["train"].append({"episodes": p.episodes, "escape_rate": p.recent_escape_rate})
        log_scalars(logger, {"train/escape_rate": p.recent_escape_rate, **scalars()}, p.episodes)
    return best


def progress_bar(total: int, initial: int, desc: str, enabled: bool) -> tqdm:
    """The progress bar of a run, counted in finished episodes."""
    return tqdm(total=total, initial=initial, unit="ep", dynamic_ncols=True, disable=not enabled, desc=desc)


# -- the run directory ----------------------------------------------------------------------
def remove_outputs(run_dir: str, owned=OWNED) -> None:
    """What ``overwrite=true`` removes from a run directory (``owned``)."""
    for name in owned:
        path = os.path.join(run_dir, name)
        if os.path.isdir(path):
            shutil.rmtree(path)
        elif os.path.exists(path):
            os.unlink(path)


def prepare_run_dir(run_dir: str, overwrite: bool, resume: bool, marks=(CHECKPOINT,), owned=OWNED,
                    resumable: bool = True) -> bool:
    """Make ``run_dir`` ready for a run and say whether it holds one to resume.

    First the directory is locked for this process (:mod:`dogsheep_marl.runlock`:
    one writer per run directory, held until the process ends, re-entrant within
    it): while another live process holds it, a :class:`ConfigError` naming that
    process is raised before anything is read or removed (a run refused below
    releases what it acquired). The lock file (``.lock``) is in neither
    ``marks`` nor ``owned``: it is no run's output.

    A directory holding any of ``marks`` holds a run: ``overwrite`` removes what
    a run owns (``owned``) and starts again; ``resume`` (where the trainer can,
    ``resumable``) continues it; anything else is refused with a
    :class:`ConfigError` that says what to pass."""
    lock_run_dir(run_dir)  # makes the directory
    found = [name for name in marks if os.path.exists(os.path.join(run_dir, name))]
    if found and overwrite:
        remove_outputs(run_dir, owned)
        found = []
    if found and not (resume and resumable):
        unlock_run_dir(run_dir)  # this acquisition's: a refused run holds nothing
        how = "pass resume=true to continue it, overwrite=true" if resumable else "pass overwrite=true"
        key = f"resume={resume}" if resumable else f"overwrite={overwrite}"
        raise ConfigError(f"invalid config {key}: run_dir {run_dir!r} already holds "
                          f"{'a checkpoint' if found == [CHECKPOINT] else found}; {how} to start again, or another run_dir")
    return bool(found)


def read_results(run_dir: str) -> dict | None:
    """A run directory's ``results.json``, or ``None`` where it has none."""
    path = os.path.join(run_dir, RESULTS)
    if not os.path.isfile(path):
        return None
    with open(path) as fh:
        return json.load(fh)


def finished_results(cfg) -> dict | None:
    """The saved results of the run a resolved config describes, if its run
    directory holds a ``results.json`` made with the same config (ignoring
    :data:`~.config.RESUMABLE_CHANGES`), else ``None``."""
    saved = read_results(os.path.abspath(cfg.run_dir))
    if saved is None:
        return None
    same = not config_differences(saved.get("config", {}), OmegaConf.to_container(cfg))
    return saved if same else None


# -- logs -----------------------------------------------------------------------------------
def make_logger(backend: str, run_dir: str) -> Logger | None:
    """A TorchRL logger writing under ``run_dir/logs``, or ``None`` for ``"none"``.

    The CSV logger writes ``<run_dir>/logs/scalars/<name>.csv`` (rows
    ``step,value``, the step being the number of finished training episodes)."""
    if backend == "none":
        return None
    return get_logger(backend, logger_name=run_dir, experiment_name=LOG_DIR)


def log_scalars(logger: Logger | None, scalars: dict, step: int) -> None:
    if logger is not None:
        for name, value in scalars.items():
            logger.log_scalar(name, value, step=step)


def restore_logger(logger: Logger | None, state: dict | None, backend: str, run_dir: str) -> None:
    """Give a fresh logger the counters and rows of a checkpoint, and make the
    CSV files hold exactly those rows: a run killed after its last checkpoint
    may have logged rows the resumed run logs again. (TensorBoard event files
    cannot be rewritten; a resumed TensorBoard log may show those steps twice.)"""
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


# -- results --------------------------------------------------------------------------------
def write_sheep_results(run_dir: str, cfg, plain_cfg: dict, params, progress: Progress, graded: dict,
                        logger: Logger | None, grading_started: float, **extra) -> dict:
    """The results of a sheep trained against a fixed dog (``results.json``, the
    learning curve and the final log row), in one format whichever trainer
    trained it; ``extra`` adds trainer-specific entries. Returns the results."""
    results = {
        "model": cfg.model.name,
        "algorithm": cfg.model.algorithm,
        "speed_ratio": params.speed_ratio,
        "seed": cfg.seed,
        "train_episodes": progress.episodes,
        "train_frames": progress.frames,
        "train_escape_rate": progress.train_escape_rate,
        "updates": progress.updates,
        "wall_seconds": progress.wall_seconds + time.perf_counter() - grading_started,
        "train_wall_seconds": progress.wall_seconds,
        "grade": graded,
        "dog": cfg.env.dog,
        "params": params.as_dict(),
        "config": plain_cfg,
        "learning_curve": progress.history,
        "checkpoint": CHECKPOINT,  # in the run directory; no machine path is recorded
        **extra,
        "provenance": provenance(),
    }
    learning_curve(os.path.join(run_dir, CURVE), progress.history, graded,
                   f"{cfg.model.name} at speed ratio {params.speed_ratio:g}, seed {cfg.seed}")
    write_json(os.path.join(run_dir, RESULTS), results)
    log_scalars(logger, {"final/escape_rate": graded["escape_rate"]}, progress.episodes)
    return results
