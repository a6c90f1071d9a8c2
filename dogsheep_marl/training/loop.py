"""The training run on TorchRL's collector: collect, learn, evaluate, checkpoint, resume, grade.

One :class:`TrainingRun` (``trainer=collector``) trains the sheep against a fixed
dog (scripted by default) in the TorchRL env of :mod:`.envs`, with the learning
core's one-member :class:`~.learner.StackedLearner` driven by TorchRL's
``Collector`` (:mod:`.collector`): the same networks, losses, optimiser and
replay as the population trainer's, another driver.

1. The ``Collector`` acts with the learner's exploring policy followed by the
   dog's module, ``frames_per_batch`` frames at a time.
2. The budget is counted in finished episodes (the paper's unit): the frames up
   to the episode that completes ``budget.train_episodes`` are used, those after
   it are dropped, so every run trains on exactly that many episodes.
3. Each batch goes into the learner's replay, frame by frame; exploration is
   annealed by the finished episodes, and the learner takes ``updates_per_frame``
   gradient steps per frame.
4. Every ``eval_every`` episodes the greedy sheep is evaluated by the canonical
   protocol; every ``log_every`` episodes scalars go to the logger (the losses'
   means since the last row); every ``checkpoint_every`` episodes, and at the end,
   a checkpoint is written atomically.
5. At the end, the final greedy sheep is graded (:func:`dogsheep_marl.grading.grade`:
   paired against the oracle of its action set on the same starts) and the run
   directory gets ``results.json``, ``learning_curve.png`` and ``checkpoint.pt``.

**Resuming** (``resume=true``) restores everything a checkpoint holds: networks,
target networks, optimisers, replay, the learner's random streams, the torch,
NumPy and Python random states, the game in progress with the env's generator,
the collector's carried observation, counters, evaluation history and log rows,
so a resumed run is identical to an uninterrupted one.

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
from types import SimpleNamespace

import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector

from .. import grading
from ..atomic import write_json
from ..provenance import code_hash, provenance
from ..compat import collector_carrier
from ..errors import ConfigError
from .checkpoint import read_checkpoint, save_checkpoint, start_from_checkpoint
from .collector import CollectorLearning, LearnerActor, drive, store_frames
from .config import config_differences, resolve_config, trainer_of
from .dog import dog_module, make_dog_policy
from .envs import game_state, make_env, restore_game_state
from .learned import LearnedSheep
from .learner import StackedLearner, action_size
from .plot import learning_curve
from .run_base import (
    CHECKPOINT, CURVE, RESULTS, Progress, derive_seed, finished_results, make_logger, prepare_run_dir,
    progress_bar, restore_logger, rng_state, seed_everything, set_rng_state, selection_record, sheep_schedule,
    write_sheep_results,
)

GROUP = "sheep"


def one_member_learner(model_cfg, group: str, env, seed: int) -> StackedLearner:
    """The learning core's learner of ``model_cfg`` for one group of a TorchRL ``env``, one
    member, initialised from ``seed`` as every run of that seed is."""
    mcfg = SimpleNamespace(**OmegaConf.to_container(model_cfg))
    spec = env.full_action_spec_unbatched[group, "action"]
    n_actions = action_size(mcfg.algorithm, spec.space)
    return StackedLearner(mcfg, n_actions, [seed])


class TrainingRun:
    """A configured training run; :meth:`run` trains (or resumes) and grades it."""

    def __init__(self, cfg):
        self.cfg, self.params = resolve_config(cfg)
        self.plain_cfg = OmegaConf.to_container(self.cfg)
        torch.set_num_threads(self.cfg.num_threads)
        self.run_dir = os.path.abspath(self.cfg.run_dir)
        self.checkpoint_path = os.path.join(self.run_dir, CHECKPOINT)
        saved = self._prepare_run_dir()
        seed, env_cfg = self.cfg.seed, self.cfg.env
        seed_everything(seed)
        self.env = make_env(self.params, env_cfg.backend, env_cfg.num_envs, derive_seed(seed, "env"))
        self.learner = one_member_learner(self.cfg.model, GROUP, self.env, seed)
        self.learning = CollectorLearning(self.learner, torch.Generator().manual_seed(derive_seed(seed, "sample")))
        self.explore_generator = torch.Generator().manual_seed(derive_seed(seed, "explore"))
        if saved is None and self.cfg.get("init") is not None:
            start_from_checkpoint(self.learner, GROUP, self.cfg.init, self.params)
        self.dog = dog_module(env_cfg.dog, self.params, self.env)
        self.dog_policy = self.dog.module.policy
        self.progress = Progress()
        actor = LearnerActor(self.learner, GROUP, self._level, self.explore_generator)
        self.policy = TensorDictSequential(actor, self.dog)
        self.best: dict | None = None  # budget.select_best: the best evaluated policy so far
        self.logger = make_logger(self.cfg.logger.backend, self.run_dir)
        self.collector = Collector(self.env, self.policy, frames_per_batch=self.cfg.collector.frames_per_batch,
                                   total_frames=-1, track_traj_ids=False, auto_register_policy_transforms=False)
        if saved is not None:
            self._restore(saved)

    def _level(self) -> torch.Tensor:
        """The exploration level (ε or σ) after the episodes finished so far, ``[1]``."""
        return self.learner.level(torch.tensor([self.progress.episodes]))

    def policy_network(self) -> torch.nn.Module:
        """The current greedy policy as a plain network (the checkpoints' format)."""
        return self.learner.export(0)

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
        if "learning" not in saved:
            raise ConfigError(f"cannot resume {self.checkpoint_path!r}: it was written by the training code before "
                              "the learning core (no learner state); pass overwrite=true to train it again")
        return saved

    # -- checkpoints ------------------------------------------------------------------------
    def _checkpoint(self) -> None:
        save_checkpoint(self.checkpoint_path, {
            "group": GROUP,
            "model": self.cfg.model.name,
            "params": self.params.as_dict(),
            "config": self.plain_cfg,
            "policy": {"architecture": self.learner.architecture, "state_dict": self.policy_network().state_dict()},
            "learning": self.learning.state_dict(),
            "explore_generator": self.explore_generator.get_state(),
            "progress": self.progress.state_dict(),
            "best": self.best,
            "rng": rng_state(),
            "env": {"game": game_state(self.env), "carrier": collector_carrier(self.collector).to_dict()},
            "logger": None if self.logger is None else self.logger.state_dict(),
        })

    def _restore(self, saved: dict) -> None:
        self.learning.load_state_dict(saved["learning"])
        self.explore_generator.set_state(saved["explore_generator"])
        self.progress.load_state_dict(saved["progress"])
        self.best = saved.get("best")
        set_rng_state(saved["rng"])
        restore_game_state(self.env, saved["env"]["game"])
        # The collector carries the last observation between batches; TorchRL does not
        # save it, so it is put back by hand.
        collector_carrier(self.collector).update_(saved["env"]["carrier"])
        restore_logger(self.logger, saved["logger"], self.cfg.logger.backend, self.run_dir)

    # -- one batch --------------------------------------------------------------------------
    def _periodic(self, before: int) -> None:
        """The evaluation and log rows due after a batch that began at ``before`` episodes
        (:func:`.run_base.sheep_schedule`)."""
        p = self.progress
        scalars = lambda: {"train/frames": p.frames, "train/updates": self.learner.updates,  # noqa: E731
                           "train/exploration": float(self._level()[0]),
                           **{f"train/{k}": v for k, v in self.learning.take_losses().items()}}
        sheep = lambda: LearnedSheep(self.policy_network(), self.learner.architecture, self.params)  # noqa: E731
        self.best = sheep_schedule(p, self.cfg.budget, before, sheep, self.dog_policy, self.params, self.cfg.eval_seed,
                                   self.logger, self.best, scalars)

    # -- the run ----------------------------------------------------------------------------
    def train(self) -> None:
        """Collect and learn until the budget's episodes have finished (:func:`.collector.drive`)."""
        p, budget = self.progress, self.cfg.budget
        bar = progress_bar(budget.train_episodes, p.episodes, self.cfg.model.name, self.cfg.logger.progress_bar)
        drive(self.collector, p, budget, bar, self._learn_from, self._periodic, self._finish, self._checkpoint,
              lambda: {**p.postfix(), "explore": f"{float(self._level()[0]):.3f}"})

    def _learn_from(self, data) -> None:
        finished = data["next", "done"].reshape(-1)
        store_frames(self.learner, data, GROUP)
        self.progress.record(data["next", GROUP, "info", "outcome"].reshape(-1)[finished], data.numel())
        self.learning.learn(data.numel())

    def _finish(self) -> None:
        """budget.select_best: the final policy is the best evaluated one."""
        if self.best is not None:
            self.learner.net.load_member(0, models_policy(self.learner.architecture, self.best["state_dict"]))

    def grade(self) -> dict:
        """Grade the final greedy sheep and write ``results.json`` and the learning curve."""
        start = time.perf_counter()
        p, cfg = self.progress, self.cfg
        sheep = LearnedSheep(self.policy_network(), self.learner.architecture, self.params)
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


def models_policy(architecture: dict, state_dict: dict) -> torch.nn.Module:
    """The plain policy network of ``architecture`` holding ``state_dict``."""
    from . import models

    net = models.policy_network(architecture)
    net.load_state_dict(state_dict)
    return net


def _run(cfg) -> dict:
    """Train and grade the run of a config: a one-member
    :class:`~.population.Population` (``trainer=population``) or a
    :class:`TrainingRun` (TorchRL's collector)."""
    if trainer_of(cfg) == "population":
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
