"""The training run: collect, learn, evaluate, checkpoint, resume, grade.

One :class:`TrainingRun` trains the sheep group's learner against a fixed dog
(scripted by default) in the TorchRL env of :mod:`.envs`:

1. A TorchRL ``Collector`` (or ``MultiSyncCollector``) acts with the sheep
   learner's exploring policy followed by the dog's module, ``frames_per_batch``
   frames at a time.
2. The budget is counted in finished episodes (the paper's unit): the frames up
   to the episode that completes ``budget.train_episodes`` are used, those after
   it are dropped, so every run trains on exactly that many episodes.
3. Each batch goes into the learner's replay buffer, exploration is annealed by
   the episodes it finished, and the learner takes ``updates_per_frame``
   gradient steps per frame.
4. Every ``eval_every`` episodes the greedy sheep is evaluated by the canonical
   protocol; every ``log_every`` episodes scalars go to the logger; every
   ``checkpoint_every`` episodes, and at the end, a checkpoint is written
   atomically.
5. At the end, the final greedy sheep is graded (:func:`dogsheep_marl.grading.grade`:
   paired against the oracle of its action set on the same starts) and the run
   directory gets ``results.json``, ``learning_curve.png`` and ``checkpoint.pt``.

**Resuming** (``resume=true``) restores everything a checkpoint holds: networks,
target networks, optimisers, exploration, replay buffer, the torch, NumPy and
Python random states, the game in progress with the env's generator, the
collector's carried observation, counters, evaluation history and log rows. With
the single collector a resumed run is identical to an uninterrupted one. A
``MultiSyncCollector`` keeps its games in worker processes, which cannot be
snapshot: resuming it restarts the games in progress (from fresh seeds).

**Run directory.** A directory holding a checkpoint is never overwritten by
accident: without ``resume=true`` or ``overwrite=true`` the run refuses to start,
and ``resume=true`` refuses a checkpoint made with a different config.
:func:`train` skips a *finished* run instead (its ``results.json`` made with the
same config and the same training code, :func:`dogsheep_marl.provenance.code_hash`;
``overwrite=true`` trains it again), so rerunning a command or a killed sweep
redoes nothing that is done. A finished run whose grade is of older grading
code is re-graded from its checkpoint, not retrained.
"""

from __future__ import annotations

import os
import time

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector, MultiSyncCollector

from .. import evaluation, grading
from ..atomic import write_json
from ..provenance import code_hash, provenance
from ..compat import collector_carrier
from ..errors import ConfigError
from .checkpoint import read_checkpoint, save_checkpoint, start_from_checkpoint
from .config import config_differences, resolve_config
from .dog import dog_module, make_dog_policy
from .envs import game_state, make_env, restore_game_state
from .learned import LearnedSheep
from .learners import make_learner
from .plot import learning_curve
from .run_base import (
    CHECKPOINT, CURVE, RESULTS, Progress, crossed, derive_seed, finished_results, log_scalars, make_logger,
    prepare_run_dir, progress_bar, restore_logger, rng_state, seed_everything, set_rng_state, validation_seed,
    keep_if_best, selection_record, write_sheep_results,
)

GROUP = "sheep"


def frames_within_budget(data: TensorDictBase, remaining: int) -> TensorDictBase:
    """The frames of a time-major batch up to the one that finishes the
    ``remaining``-th episode (all of them if fewer finish)."""
    ends = data["next", "done"].reshape(-1).cumsum(0)
    if int(ends[-1]) <= remaining:
        return data
    last = int((ends >= remaining).nonzero()[0])
    return data[: last + 1]


class TrainingRun:
    """A configured training run; :meth:`run` trains (or resumes) and grades it."""

    def __init__(self, cfg):
        self.cfg, self.params = resolve_config(cfg)
        self.plain_cfg = OmegaConf.to_container(self.cfg)
        torch.set_num_threads(self.cfg.num_threads)
        self.run_dir = os.path.abspath(self.cfg.run_dir)
        self.checkpoint_path = os.path.join(self.run_dir, CHECKPOINT)
        saved = self._prepare_run_dir()
        seed_everything(self.cfg.seed)
        env_cfg = self.cfg.env
        self.env = make_env(self.params, env_cfg.backend, env_cfg.num_envs, derive_seed(self.cfg.seed, "env"))
        self.learner = make_learner(self.cfg.model, GROUP, self.env)
        if saved is None and self.cfg.get("init") is not None:
            start_from_checkpoint(self.learner, self.cfg.init, self.params)
        self.dog = dog_module(env_cfg.dog, self.params, self.env)
        self.dog_policy = self.dog.module.policy
        self.policy = TensorDictSequential(self.learner.explore_policy, self.dog)
        self.progress = Progress()
        self.best: dict | None = None  # budget.select_best: the best evaluated policy so far
        self.logger = make_logger(self.cfg.logger.backend, self.run_dir)
        self.collector = self._make_collector()
        if saved is not None:
            self._restore(saved)

    # -- set-up -----------------------------------------------------------------------------
    def _prepare_run_dir(self) -> dict | None:
        """The checkpoint to resume from, if any, after refusing any run that
        would overwrite a checkpoint it was not asked to."""
        if not prepare_run_dir(self.run_dir, self.cfg.overwrite, self.cfg.resume):
            return None
        saved = read_checkpoint(self.checkpoint_path)
        changed = config_differences(saved["config"], self.plain_cfg)
        if changed:
            details = ", ".join(f"{key}: {old!r} -> {new!r}" for key, old, new in changed)
            raise ConfigError(f"cannot resume {self.checkpoint_path!r}: it was made with a different config ({details}); "
                             "use another run_dir for a different config")
        return saved

    def _make_collector(self):
        col = self.cfg.collector
        if col.kind == "single":
            return Collector(self.env, self.policy, frames_per_batch=col.frames_per_batch, total_frames=-1,
                             track_traj_ids=False, auto_register_policy_transforms=False)
        # Each worker builds its own env; their seeds follow from the run's.
        params, env_cfg, base = self.params, self.cfg.env, derive_seed(self.cfg.seed, "env")

        def env_maker(i):
            return lambda: make_env(params, env_cfg.backend, env_cfg.num_envs, base + i)

        return MultiSyncCollector([env_maker(i) for i in range(col.workers)], self.policy,
                                  frames_per_batch=col.frames_per_batch, total_frames=-1, cat_results="stack",
                                  num_threads=self.cfg.num_threads, num_sub_threads=1,
                                  auto_register_policy_transforms=False)

    # -- checkpoints ------------------------------------------------------------------------
    def _checkpoint(self) -> None:
        env_state = None
        if isinstance(self.collector, Collector):
            env_state = {"game": game_state(self.env), "carrier": collector_carrier(self.collector).to_dict()}
        save_checkpoint(self.checkpoint_path, {
            "group": GROUP,
            "model": self.cfg.model.name,
            "params": self.params.as_dict(),
            "config": self.plain_cfg,
            "policy": self.learner.policy_state(),
            "learner": self.learner.state_dict(),
            "progress": self.progress.state_dict(),
            "best": self.best,
            "rng": rng_state(),
            "env": env_state,
            "logger": None if self.logger is None else self.logger.state_dict(),
        })

    def _restore(self, saved: dict) -> None:
        self.learner.load_state_dict(saved["learner"])
        self.progress.load_state_dict(saved["progress"])
        self.best = saved.get("best")
        set_rng_state(saved["rng"])
        if saved["env"] is not None and isinstance(self.collector, Collector):
            restore_game_state(self.env, saved["env"]["game"])
            # The collector carries the last observation between batches; TorchRL
            # does not save it, so it is put back by hand.
            collector_carrier(self.collector).update_(saved["env"]["carrier"])
        elif isinstance(self.collector, MultiSyncCollector):
            self.collector.set_seed(derive_seed(self.cfg.seed, f"env-resumed-{self.progress.episodes}"))
        restore_logger(self.logger, saved["logger"], self.cfg.logger.backend, self.run_dir)

    # -- one batch --------------------------------------------------------------------------
    @staticmethod
    def _time_major(data: TensorDictBase) -> TensorDictBase:
        """A batch as a flat sequence of frames in the order they happened
        (TorchRL puts a batched env's dimension before time)."""
        if data.ndim > 1:
            data = data.transpose(0, data.ndim - 1)
        return data.reshape(-1)

    def _within_budget(self, data: TensorDictBase) -> TensorDictBase:
        return frames_within_budget(data, self.cfg.budget.train_episodes - self.progress.episodes)

    def _learn_from(self, data: TensorDictBase) -> dict | None:
        finished = data["next", "done"].reshape(-1)
        outcomes = data["next", GROUP, "info", "outcome"].reshape(-1)[finished]
        self.learner.add(data)
        self.progress.record(outcomes, data.numel())
        self.learner.exploration_step(int(finished.sum()))
        return self.learner.learn(data.numel())

    def evaluate_now(self, n_episodes: int) -> dict:
        """The canonical evaluation of the current greedy sheep, on the validation starts."""
        sheep = LearnedSheep(self.learner.policy_network, self.learner.architecture(), self.params)
        return evaluation.evaluate(sheep, self.dog_policy, self.params, n_episodes, validation_seed(self.cfg.eval_seed))

    def _periodic(self, before: int, losses: dict | None) -> None:
        """The evaluation and log rows due after a batch that began at ``before`` episodes."""
        p, budget = self.progress, self.cfg.budget
        for name, value in (losses or {}).items():
            p.losses.setdefault(name, []).append(value)
        if crossed(before, p.episodes, budget.eval_every):
            row = p.add_evaluation(self.evaluate_now(budget.periodic_eval_episodes), self.logger)
            self.best = keep_if_best(self.best, budget, p.episodes, row, self.learner.policy_network)
        if crossed(before, p.episodes, budget.log_every):
            p.history["train"].append({"episodes": p.episodes, "escape_rate": p.recent_escape_rate})
            scalars = {"train/escape_rate": p.recent_escape_rate, "train/frames": p.frames,
                       "train/exploration": self.learner.exploration_level, "train/updates": self.learner.updates}
            scalars.update({f"train/{k}": sum(v) / len(v) for k, v in p.losses.items() if v})
            log_scalars(self.logger, scalars, p.episodes)
            p.losses = {}

    # -- the run ----------------------------------------------------------------------------
    def train(self) -> None:
        """Collect and learn until the budget's episodes have finished."""
        p, budget = self.progress, self.cfg.budget
        bar = progress_bar(budget.train_episodes, p.episodes, self.cfg.model.name, self.cfg.logger.progress_bar)
        start = time.perf_counter()
        try:
            for data in self.collector:
                data = self._within_budget(self._time_major(data))
                before = p.episodes
                losses = self._learn_from(data)
                self.collector.update_policy_weights_()
                self._periodic(before, losses)
                done = p.episodes >= budget.train_episodes
                p.wall_seconds += time.perf_counter() - start
                start = time.perf_counter()
                if done and self.best is not None:  # budget.select_best: the final policy is the best evaluated one
                    self.learner.policy_network.load_state_dict(self.best["state_dict"])
                if done or crossed(before, p.episodes, budget.checkpoint_every):
                    p.finished = done
                    self._checkpoint()
                bar.update(p.episodes - before)
                bar.set_postfix(**p.postfix(), explore=f"{self.learner.exploration_level:.3f}", refresh=False)
                if done:
                    break
        finally:
            bar.close()
            self.collector.shutdown()

    def grade(self) -> dict:
        """Grade the final greedy sheep and write ``results.json`` and the learning curve."""
        start = time.perf_counter()
        p, cfg = self.progress, self.cfg
        sheep = LearnedSheep(self.learner.policy_network, self.learner.architecture(), self.params)
        # The grade solves the oracle against the scripted dog, or against a dog reading only (rs, Δθ).
        graded = grading.grade(sheep, self.params, self.dog_policy, cfg.budget.eval_episodes, cfg.eval_seed,
                               resolution_error=cfg.budget.resolution_error)
        p.updates = self.learner.updates
        return write_sheep_results(self.run_dir, cfg, self.plain_cfg, self.params, p, graded, self.logger, start,
                                   selected=selection_record(self.best, cfg.budget))

    def run(self) -> dict:
        """Train (unless the checkpoint is of a finished run) and grade."""
        if not self.progress.finished:
            self.train()
        else:
            self.collector.shutdown()
        return self.grade()


def _run(cfg) -> dict:
    """Train and grade the run of a config: a one-member
    :class:`~.population.Population` (``trainer=population``) or a
    :class:`TrainingRun` (TorchRL's collector)."""
    if cfg.get("trainer", "collector") == "population":
        from .population import Population

        return Population([cfg]).run()[0]
    return TrainingRun(cfg).run()


def train(cfg) -> dict:
    """Run the training a config describes and return its results (also written
    to ``results.json`` in the run directory). A finished run with the same
    config is not trained again (unless ``overwrite=true``): its saved results
    are returned."""
    resolved, params = resolve_config(cfg)
    if resolved.env.dog == "scripted":  # the final grade solves the oracle: refuse a huge one before training
        from ..analysis.oracle import check_cost

        check_cost(params)
    done = None if resolved.overwrite else finished_results(resolved)
    if done is not None:
        hashes = done.get("provenance", {}).get("code_hash", {})
        if hashes.get("training") != code_hash("training"):
            print(f"{resolved.run_dir}: finished, but by other training code; training it again")
            return _run(OmegaConf.merge(cfg, {"overwrite": True, "resume": False}))
        if hashes.get("grade") != code_hash("grade"):
            print(f"{resolved.run_dir}: finished, graded by other grading code; grading its checkpoint again")
            return regrade(resolved, done)
        print(f"{resolved.run_dir}: already finished with this config and code (results.json); skipping it "
              "(overwrite=true trains it again)")
        return done
    return _run(cfg)


def regrade(cfg, results: dict) -> dict:
    """Grade a finished run's final policy (its checkpoint) again, keeping
    everything else its ``results.json`` holds."""
    from .checkpoint import load_policy

    run_dir = os.path.abspath(cfg.run_dir)
    sheep = load_policy(os.path.join(run_dir, CHECKPOINT))
    dog = make_dog_policy(cfg.env.dog, sheep.params)
    start = time.perf_counter()
    graded = grading.grade(sheep, sheep.params, dog, cfg.budget.eval_episodes, cfg.eval_seed,
                           resolution_error=cfg.budget.resolution_error)
    results = {**results, "grade": graded, "provenance": provenance(),
               "wall_seconds": results.get("train_wall_seconds", 0.0) + time.perf_counter() - start}
    learning_curve(os.path.join(run_dir, CURVE), results["learning_curve"], graded,
                   f"{results['model']} at speed ratio {sheep.params.speed_ratio:g}, seed {results['seed']}")
    write_json(os.path.join(run_dir, RESULTS), results)
    return results


def summary(results: dict) -> str:
    """The graded result in a few lines, as the training scripts print it
    (the same numbers as ``results.json``, the report and ``dogsheep evaluate``)."""
    params = results["params"]
    lines = [
        f"{results['model']} ({results['algorithm']}, sheep_action={params['sheep_action']}) "
        f"at speed ratio {results['speed_ratio']:g}, seed {results['seed']}: "
        f"{results['train_episodes']} training episodes, {results['train_frames']} frames, "
        f"{results['wall_seconds']:.0f} s",
        *grading.format_grade(results["grade"]),
    ]
    return "\n".join(lines)


def main(cfg) -> dict:
    """What the entry scripts run: train, print the graded summary, and turn a
    bad config or checkpoint into a one-line error instead of a traceback
    (any other error keeps its traceback)."""
    from ..errors import USER_ERRORS  # ConfigError, CheckpointError, OracleTooLarge

    try:
        results = train(cfg)
    except USER_ERRORS as err:
        raise SystemExit(f"error: {err}") from None
    print(summary(results))
    return results
