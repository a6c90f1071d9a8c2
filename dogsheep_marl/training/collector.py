"""TorchRL's collector as a driver of the learning core: the same learner, fed by a ``Collector``.

The design card's path: a TorchRL ``Collector`` steps the game as a TorchRL env
(``PettingZooWrapper`` around the parallel PettingZoo env, or the batched env;
:mod:`.envs`) with a policy made of one module per agent group. Where a group
learns, its module is a :class:`LearnerActor` of a one-member
:class:`~.learner.StackedLearner`, and what the collector returns goes into that
learner's own replay (:func:`store_frames`) and its own update
(:class:`CollectorLearning`). There is no second copy of an algorithm here:
the networks, the losses, the optimiser and the replay are the learner's, and the
same transitions give the same weights through either driver
(``tests/test_collector_driver.py``).
"""

from __future__ import annotations

import time

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ..rules import N_OBS
from .learner import LossMeans, StackedLearner, UpdateCredit
from .run_base import crossed


def time_major(data: TensorDictBase) -> TensorDictBase:
    """A collector's batch as a flat sequence of frames in the order they happened
    (TorchRL puts a batched env's dimension before time)."""
    if data.ndim > 1:
        data = data.transpose(0, data.ndim - 1)
    return data.reshape(-1)


def frames_within_budget(data: TensorDictBase, remaining: int) -> TensorDictBase:
    """The frames of a time-major batch up to the one that finishes the ``remaining``-th
    episode (all of them if fewer finish): every run trains on exactly its budget's episodes."""
    ends = data["next", "done"].reshape(-1).cumsum(0)
    if int(ends[-1]) <= remaining:
        return data
    last = int((ends >= remaining).nonzero()[0])
    return data[: last + 1]


def drive(collector, progress, budget, bar, learn, after_batch, finish, checkpoint, postfix) -> None:
    """Both collector trainers' loop: collect and learn until ``budget.train_episodes``
    episodes have finished. Per batch (time-major, cut at the budget's last episode):
    ``learn(data)`` (store, count, update), ``after_batch(before)`` (the schedule due since
    ``before`` episodes); at every ``budget.checkpoint_every`` episodes ``checkpoint()``,
    and at the end ``finish()`` (the selected policy into the learner) and
    ``checkpoint()``. ``bar``: the progress bar, its postfix ``postfix()``."""
    start = time.perf_counter()
    try:
        for data in collector:
            data = frames_within_budget(time_major(data), budget.train_episodes - progress.episodes)
            before = progress.episodes
            learn(data)
            after_batch(before)
            done = progress.episodes >= budget.train_episodes
            progress.wall_seconds += time.perf_counter() - start
            start = time.perf_counter()
            if done or crossed(before, progress.episodes, budget.checkpoint_every):
                progress.finished = done
                if done:
                    finish()
                checkpoint()
            bar.update(progress.episodes - before)
            bar.set_postfix(**postfix(), refresh=False)
            if done:
                break
    finally:
        bar.close()
        collector.shutdown()


class LearnerActor(TensorDictModuleBase):
    """A one-member learner's policy as the collector's module for its group:
    ``(group, "observation") → (group, "action")``, exploring at the level ``level()``
    (its ε or σ, ``[1]``) with draws from ``generator``, or greedy with ``explore=False``."""

    def __init__(self, learner: StackedLearner, group: str, level=None, generator=None, explore: bool = True):
        super().__init__()
        if learner.net.members != 1:
            raise ValueError("the collector drives a one-member learner")
        self.in_keys, self.out_keys = [(group, "observation")], [(group, "action")]
        self.learner, self.group = learner, group
        self.level, self.generator, self.explore = level, generator, explore

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get((self.group, "observation"))
        lead = obs.shape[:-1]  # the env's batch and the group's agent dimensions
        flat = obs.reshape(1, -1, N_OBS).float()
        if self.explore:
            action = self.learner.act(flat, self.level(), self.generator)
        else:
            action = self.learner.greedy(flat)
        per_agent = () if self.learner.algo.discrete else (1,)
        tensordict.set((self.group, "action"), action.reshape(*lead, *per_agent))
        return tensordict


def store_frames(learner: StackedLearner, data: TensorDictBase, group: str, frozen: bool = False) -> None:
    """Every frame of a time-major batch into the learner's memory, in order (through its
    n-step window, where it has one), with the group's own reward; nothing if ``frozen``. An
    n-step window and a PPO rollout read the games that ended (``ended``, the time-out included)."""
    if frozen:
        return
    obs = data[group, "observation"].reshape(-1, N_OBS)
    next_obs = data["next", group, "observation"].reshape(-1, N_OBS)
    action = data[group, "action"].reshape(obs.shape[0], -1)
    reward = data["next", group, "reward"].reshape(-1).float()
    terminated = data["next", group, "terminated"].reshape(-1).float()
    ended = data["next", "done"].reshape(-1)
    for t in range(obs.shape[0]):
        s = slice(t, t + 1)
        learner.store(obs[s], next_obs[s], action[s].squeeze(-1) if learner.algo.discrete else action[s],
                      reward[s], terminated[s], ended=ended[s] if learner.window is not None or learner.rollout is not None else None)


class CollectorLearning:
    """A one-member learner's gradient steps as the collector feeds it: ``updates_per_frame``
    per new frame (:class:`~.learner.UpdateCredit`) once its memory holds
    ``learning_starts`` frames; the losses averaged since the last log row (:meth:`take_losses`)."""

    def __init__(self, learner: StackedLearner, generator: torch.Generator):
        self.learner, self.generator = learner, generator
        self.credit = UpdateCredit(learner.mcfg.updates_per_frame)
        self.losses = LossMeans()

    def learn(self, new_frames: int) -> int:
        """The steps owed for ``new_frames`` frames; returns how many were taken."""
        if not bool(self.learner.ready()):
            return 0
        n = self.credit.owed(new_frames)
        for _ in range(n):
            self.losses.add(self.learner.update(self.generator))
        return n

    def take_losses(self) -> dict[str, float]:
        """The mean of each loss since the last call (empty where no step was taken)."""
        return self.losses.take(0)

    def state_dict(self) -> dict:
        return {"learner": self.learner.state_dict(), "credit": self.credit.credit,
                "generator": self.generator.get_state(), "losses": self.losses.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.learner.load_state_dict(state["learner"])
        self.credit.credit = state["credit"]
        self.generator.set_state(state["generator"])
        self.losses.load_state_dict(state["losses"])
