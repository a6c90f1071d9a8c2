"""Self-play on TorchRL's collector (``trainer=collector``): each side a one-member learner the collector drives.

:class:`SelfPlayRun` is one self-play run over the TorchRL env of :mod:`.envs` (either
backend): the collector's policy is one :class:`~.selfplay_roles.Seat` per side, and each
side's learner of the learning core is fed by :mod:`.collector`. The roles, seeds and the
sides' selections are :mod:`.selfplay_roles`'; the grading is :mod:`.selfplay_grading`'.
Unlike the population trainer's self-play (:mod:`.selfplay`), it does not resume.
Opponents change between collector batches, so a game in progress may see its
opponent change; episodes are counted as in :mod:`.loop`.
"""

from __future__ import annotations

import os

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector

from .checkpoint import save_checkpoint, start_from_checkpoint
from .collector import CollectorLearning, LearnerActor, drive, store_frames
from .envs import make_env
from .learned import LEARNED_POLICIES
from .loop import models_policy, one_member_learner
from .opponent_pool import OpponentPool, snapshot_module
from .run_base import Progress, crossed, derive_seed, make_logger, prepare_run_dir, progress_bar, seed_everything
from .selfplay_config import SIDES, resolve_selfplay_config
from .selfplay_grading import CHECKPOINTS, OWNED, grade_selfplay, selfplay_schedule
from .selfplay_roles import Seat, draw_roles, selections, side_seed


class SelfPlayRun:
    """A configured self-play run on TorchRL's collector (``trainer=collector``): each side a
    one-member :class:`~.learner.StackedLearner` (:mod:`.collector` drives it); :meth:`run`
    trains and grades it."""

    def __init__(self, cfg):
        self.cfg, self.params = resolve_selfplay_config(cfg)
        self.plain_cfg = OmegaConf.to_container(self.cfg)
        torch.set_num_threads(self.cfg.num_threads)
        self.run_dir = os.path.abspath(self.cfg.run_dir)
        prepare_run_dir(self.run_dir, self.cfg.overwrite, False, marks=OWNED, owned=OWNED, resumable=False)
        seed = self.cfg.seed
        seed_everything(seed)
        self.rng = np.random.default_rng(derive_seed(seed, "opponents"))
        env_cfg, sp = self.cfg.env, self.cfg.selfplay
        self.env = make_env(self.params, env_cfg.backend, env_cfg.num_envs, derive_seed(seed, "env"))
        models_cfg = {"dog": self.cfg.dog_model, "sheep": self.cfg.model}
        self.learners = {side: one_member_learner(models_cfg[side], side, self.env, side_seed(seed, side))
                         for side in SIDES}
        self.learning = {side: CollectorLearning(self.learners[side], torch.Generator().manual_seed(
            derive_seed(seed, f"{side}-sample"))) for side in SIDES}
        self.explore = {side: torch.Generator().manual_seed(derive_seed(seed, f"{side}-explore")) for side in SIDES}
        for side in SIDES:
            init = sp[f"{side}_init"]
            if init is not None:
                start_from_checkpoint(self.learners[side], side, init, self.params)
        self.pools = {side: OpponentPool(side, sp.pool_size) for side in SIDES}
        self.trained_episodes = {side: 0 for side in SIDES}
        self.seats = {side: Seat(side, self._actor(side, "learn")) for side in SIDES}
        self.roles = {side: "learn" for side in SIDES}
        self.opponents = {side: None for side in SIDES}  # when the snapshot in a "past" seat was taken (episodes)
        self.progress = Progress()
        self.logger = make_logger(self.cfg.logger.backend, self.run_dir)
        self._reference_grades: dict[int, dict] = {}
        self.selections = selections(sp, self.cfg.budget, self.cfg.eval_seed)
        self.collector = Collector(self.env, TensorDictSequential(self.seats["sheep"], self.seats["dog"]),
                                   frames_per_batch=self.cfg.collector.frames_per_batch, total_frames=-1,
                                   track_traj_ids=False, auto_register_policy_transforms=False)
        self._draw_roles()

    # -- who plays --------------------------------------------------------------------------
    def _level(self, side: str) -> torch.Tensor:
        """The side's exploration level after the episodes it learned in, ``[1]``."""
        return self.learners[side].level(torch.tensor([self.trained_episodes[side]]))

    def _actor(self, side: str, role: str):
        learner = self.learners[side]
        return LearnerActor(learner, side, lambda: self._level(side), self.explore[side], explore=role == "learn")

    def _draw_roles(self) -> None:
        """Draw what acts in each seat (:func:`draw_roles`) and seat it."""
        roles = draw_roles(self.cfg.selfplay, self.progress.episodes,
                           {side: len(self.pools[side]) > 0 for side in SIDES}, self.rng)
        for side, role in roles.items():
            self._seat(side, role)

    def _seat(self, side: str, role: str) -> None:
        self.opponents[side] = None
        if role == "past":
            taken, state = self.pools[side].draw(self.rng)
            self.opponents[side] = taken
            actor = snapshot_module(side, state, self.params, self.env)
        else:
            actor = self._actor(side, role)
        self.seats[side].actor = actor
        self.roles[side] = role

    # -- one batch --------------------------------------------------------------------------
    def _learn_from(self, data) -> None:
        finished = data["next", "done"].reshape(-1)
        episodes = int(finished.sum())
        self.progress.record(data["next", "sheep", "info", "outcome"].reshape(-1)[finished], data.numel())
        for side in SIDES:
            if self.roles[side] != "learn":
                continue  # a frozen side stores nothing, anneals nothing, takes no step
            store_frames(self.learners[side], data, side)
            self.trained_episodes[side] += episodes
            self.learning[side].learn(data.numel())

    def _after_batch(self, before: int) -> None:
        """Snapshots, opponent draws, gradings and log rows due after a batch
        that began at ``before`` episodes."""
        p, sp = self.progress, self.cfg.selfplay
        if crossed(before, p.episodes, sp.pool_every):
            for side in SIDES:
                self.pools[side].add(self.policy_state(side), p.episodes)
        new_phase = sp.schedule == "alternating" and crossed(before, p.episodes, sp.phase_episodes)
        if new_phase or crossed(before, p.episodes, sp.opponent_every):
            self._draw_roles()
        def scalars():
            out = {}
            for side in SIDES:
                out[f"train/{side}/exploration"] = float(self._level(side)[0])
                out[f"train/{side}/updates"] = self.learners[side].updates
                out.update({f"train/{side}/{k}": v for k, v in self.learning[side].take_losses().items()})
            return out

        selfplay_schedule(p, self.cfg, before, self.run_dir, self.params, self.greedy, self.selections,
                          self._reference_grades, self.logger,
                          {"roles": dict(self.roles), "past_opponents": dict(self.opponents)}, scalars)

    # -- policies, grades, checkpoints ------------------------------------------------------
    def policy_state(self, side: str) -> dict:
        """The side's current greedy policy: its architecture and plain network's weights."""
        learner = self.learners[side]
        return {"architecture": learner.architecture, "state_dict": learner.export(0).state_dict()}

    def greedy(self, side: str):
        """The side's current greedy policy, as a plain policy callable."""
        learner = self.learners[side]
        return LEARNED_POLICIES[side](learner.export(0), learner.architecture, self.params)

    def checkpoint(self) -> None:
        """Write ``dog.pt`` and ``sheep.pt``, each a training checkpoint of one side."""
        for side in SIDES:
            save_checkpoint(os.path.join(self.run_dir, CHECKPOINTS[side]), {
                "group": side,
                "model": (self.cfg.dog_model if side == "dog" else self.cfg.model).name,
                "params": self.params.as_dict(),
                "config": self.plain_cfg,
                "policy": self.policy_state(side),
                "learning": self.learning[side].state_dict(),
                "progress": self.progress.state_dict(),
            })

    # -- the run ----------------------------------------------------------------------------
    def train(self) -> None:
        """Collect and learn until the budget's episodes have finished (:func:`.collector.drive`)."""
        p, budget = self.progress, self.cfg.budget
        bar = progress_bar(budget.train_episodes, 0, "selfplay", self.cfg.logger.progress_bar)
        drive(self.collector, p, budget, bar, self._learn_from, self._after_batch, self._finish, self.checkpoint,
              lambda: {"escape": f"{p.recent_escape_rate:.2f}", "dog": self.roles["dog"], "sheep": self.roles["sheep"]})

    def _finish(self) -> None:
        """The sheep and the dog the run ends with (:mod:`.selfplay_roles`' selections), in their learners."""
        for side, selection in self.selections.items():
            chosen = selection.final(self.policy_state(side))
            self.learners[side].net.load_member(0, models_policy(chosen["architecture"], chosen["state_dict"]))

    def grade(self) -> dict:
        """Grade the final greedy dog and sheep beside the reference dog; write
        ``results.json`` and the curve."""
        stats = {side: {"updates": self.learners[side].updates, "trained_episodes": self.trained_episodes[side]}
                 for side in SIDES}
        return grade_selfplay(self.run_dir, self.cfg, self.plain_cfg, self.params,
                              {side: self.greedy(side) for side in SIDES}, self.progress, stats,
                              self._reference_grades, self.selections)

    def run(self) -> dict:
        self.train()
        return self.grade()
