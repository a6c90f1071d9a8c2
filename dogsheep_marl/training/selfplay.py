"""Self-play: a learning dog against a learning sheep, each with its own learner.

Both self-play trainers give each side a learner of the learning core
(:class:`~.learner.StackedLearner`): :class:`SelfPlayPopulation` (the default,
``trainer=population``) steps the batched env itself, :class:`SelfPlayRun`
(``trainer=collector``) has TorchRL's ``Collector`` drive one-member learners over
the TorchRL env of :mod:`.envs` (either backend). The dog learns with DQN on its
discrete actions or DDPG on its continuous ones, the sheep with DQN or DDPG, both
on the zero-sum rewards of the rules. Each side sits in a *seat* of the
collector's policy, and what acts in a seat is one of:

* ``learn``: the side's learner, exploring; it stores the frames it acted in
  and takes its gradient steps;
* ``frozen``: the side's current greedy policy; its learner is frozen (no frames
  stored, no exploration annealed, no gradient step, so nothing of it changes);
* ``past``: a greedy snapshot drawn from the side's :class:`OpponentPool`; its
  learner is frozen too.

The schedule (``selfplay.schedule``):

* ``simultaneous``: both sides learn, from the same frames;
* ``alternating``: phases of ``phase_episodes`` episodes; in each one side
  learns (``first`` in the first phase) while the other is frozen.

Every ``opponent_every`` episodes the opponents are drawn again: with
probability ``pool_probability`` a learning side meets a past policy of the
other side (in simultaneous play one side, drawn at random, learns against a
past opponent while its own learner rests), else the other side's current one.
Opponents change between collector batches, so a game in progress may see its
opponent change; episodes are counted as in :mod:`.loop`.

Either side may start from a checkpoint (``selfplay.dog_init``,
``selfplay.sheep_init``): the networks of, say, a sheep trained by
``train/dqn.py`` against the scripted dog. The run writes ``dog.pt`` and
``sheep.pt`` (training checkpoints, loadable by :func:`.checkpoint.load_policy`,
as ``env.dog=checkpoint:PATH`` of the scripted-dog training and as its ``init``),
``results.json`` and ``selfplay_curve.png`` (:mod:`dogsheep_marl.grading`). Every
``eval_every`` episodes both greedy policies are graded on
``periodic_eval_episodes`` starts, and the run ends with the sheep that
:class:`SheepSelection` names (``selfplay.sheep_selection``).
"""

from __future__ import annotations

import json
import os
import time
from types import SimpleNamespace

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.collectors import Collector

from .. import evaluation, grading, runlock
from ..atomic import atomic_write
from ..envs.batched import STATE_ATTRIBUTES, BatchedDogSheepEnv
from ..errors import ConfigError
from ..policies import ScriptedDog
from ..rules import Outcome
from ..runfiles import DOG_CHECKPOINT, POPULATION_STATE, SELFPLAY_CURVE, SHEEP_CHECKPOINT
from ..provenance import provenance
from . import loop as training
from .collector import CollectorLearning, LearnerActor, frames_within_budget, store_frames, time_major
from .loop import models_policy, one_member_learner
from .run_base import (
    RESULTS, Progress, crossed, derive_seed, log_scalars, make_logger, prepare_run_dir, progress_bar, restore_logger,
    seed_everything,
    validation_seed,
)
from ..atomic import write_json
from .checkpoint import read_state, save_checkpoint, start_from_checkpoint
from .dog import CHECKPOINT_PREFIX, make_dog_policy
from .envs import make_env
from .learned import LEARNED_POLICIES, LearnedSheep
from .opponent_pool import OpponentPool, snapshot_module
from .learner import StackedLearner
from .population import lean_arithmetic
from .config import trainer_of
from .selfplay_config import SIDES, resolve_selfplay_config
from .selfplay_plot import selfplay_curve

CHECKPOINTS = {"dog": DOG_CHECKPOINT, "sheep": SHEEP_CHECKPOINT}
CURVE = SELFPLAY_CURVE
BEST_RESPONSE_DIR = "best_response"
OWNED = (*CHECKPOINTS.values(), RESULTS, CURVE, "logs", BEST_RESPONSE_DIR, POPULATION_STATE)  # what overwrite=true removes
ROLES = ("learn", "frozen", "past")
SELFPLAY_STATE_FORMAT = "dogsheep-marl/selfplay-population-state/1"


def other(side: str) -> str:
    return "sheep" if side == "dog" else "dog"


def draw_roles(sp, episodes: int, has_past: dict, rng: np.random.Generator) -> dict:
    """What acts in each seat for the next episode (module docstring), both
    trainers' rule: under ``alternating`` the phase's learner learns and the other
    side is frozen, under ``simultaneous`` both learn; then, with probability
    ``sp.pool_probability``, one learning side whose opponent has a past snapshot
    (``has_past[opponent]``) meets one: that opponent's seat is ``"past"``.
    Returns ``{side: "learn" | "frozen" | "past"}``."""
    if sp.schedule == "alternating":
        learner = sp.first if (episodes // sp.phase_episodes) % 2 == 0 else other(sp.first)
        roles = {learner: "learn", other(learner): "frozen"}
    else:
        roles = {side: "learn" for side in SIDES}
    could = [side for side in SIDES if roles[side] == "learn" and has_past[other(side)]]
    if could and rng.random() < sp.pool_probability:
        side = could[int(rng.integers(len(could)))]
        roles[other(side)] = "past"
    return roles


class Seat(TensorDictModuleBase):
    """One side's place in the collector's policy: whatever acts for its group now."""

    def __init__(self, side: str, actor):
        super().__init__()
        self.in_keys = [(side, "observation")]
        self.out_keys = [(side, "action")]
        self.actor = actor

    def forward(self, tensordict):
        return self.actor(tensordict)


class SheepSelection:
    """Which of its sheep a self-play run ends with (``selfplay.sheep_selection``).

    * ``last``: the final policy.
    * ``least_exploitable``: at every periodic grading the greedy sheep also
      plays ``periodic_eval_episodes`` validation starts
      (:func:`.run_base.validation_seed`, never the final grade's) against the
      strongest dog the rules give for it (:func:`dogsheep_marl.grading.worst_case`:
      the stronger of the dog's DP best response to this sheep and the game's
      min-max dog); the run ends with the sheep that kept the most, its least
      exploitable iterate. No sheep can keep more than the game's value, and
      one that keeps the value plays the game's equilibrium. The choice sees
      only the sheep and the rules: the learned dog, the pools and the final
      grade's starts play no part. (Where eq. 11 is the min-max dog, at every
      η ≤ 4 to the grid's resolution, ``docs/game_value.md``, a sheep's worst
      case is then never above its play against eq. 11: the game makes the
      least exploitable sheep one that plays the scripted dog well.)
    """

    def __init__(self, rule: str, n_episodes: int, eval_seed: int):
        self.rule, self.n_episodes, self.seed = rule, n_episodes, validation_seed(eval_seed)
        self.best = None  # {"episodes", "worst_case", "policy"}

    @property
    def on(self) -> bool:
        return self.rule == "least_exploitable"

    def worst_case(self, sheep, params) -> float | None:
        """The sheep's worst case (:func:`grading.worst_case`) on the validation starts (``None`` for ``last``)."""
        return grading.worst_case(sheep, params, self.n_episodes, self.seed)["escape_rate"] if self.on else None

    def offer(self, row: dict, policy_state: dict) -> None:
        """A periodic grading's row and the graded sheep's policy state: kept if it is the best so far."""
        worst = row.get("sheep_worst_case")
        if worst is not None and (self.best is None or worst > self.best["worst_case"]):
            self.best = {"episodes": row["episodes"], "worst_case": worst,
                         "policy": {"architecture": policy_state["architecture"],
                                    "state_dict": {k: v.detach().clone() for k, v in policy_state["state_dict"].items()}}}

    def final(self, last_policy_state: dict) -> dict:
        """The policy state the run ends with."""
        return self.best["policy"] if self.best is not None else last_policy_state

    def selected(self) -> dict | None:
        """``{"episodes", "validation_worst_case", "validation_episodes"}`` of the chosen sheep, or ``None``."""
        if self.best is None:
            return None
        return {"episodes": self.best["episodes"], "validation_worst_case": self.best["worst_case"],
                "validation_episodes": self.n_episodes}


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
        self.selection = SheepSelection(sp.sheep_selection, self.cfg.budget.periodic_eval_episodes, self.cfg.eval_seed)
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
        p, sp, budget = self.progress, self.cfg.selfplay, self.cfg.budget
        if crossed(before, p.episodes, sp.pool_every):
            for side in SIDES:
                self.pools[side].add(self.policy_state(side), p.episodes)
        new_phase = sp.schedule == "alternating" and crossed(before, p.episodes, sp.phase_episodes)
        if new_phase or crossed(before, p.episodes, sp.opponent_every):
            self._draw_roles()
        if crossed(before, p.episodes, budget.eval_every):
            row = self._grade_row(budget.periodic_eval_episodes)
            self.selection.offer(row, self.policy_state("sheep"))
            p.history["eval"].append(row)
            # The curve so far, at every periodic grading (the final one adds the final grades).
            curve_so_far(self.run_dir, self.cfg, self.params, p, self._reference_grades)
            log_scalars(self.logger, {f"eval/{name}": row[name] for name in EVAL_SCALARS if row[name] is not None},
                        p.episodes)
        if crossed(before, p.episodes, budget.log_every):
            p.history["train"].append({"episodes": p.episodes, "escape_rate": p.recent_escape_rate,
                                       "roles": dict(self.roles), "past_opponents": dict(self.opponents)})
            scalars = {"train/escape_rate": p.recent_escape_rate, "train/frames": p.frames}
            for side in SIDES:
                scalars[f"train/{side}/exploration"] = float(self._level(side)[0])
                scalars[f"train/{side}/updates"] = self.learners[side].updates
                scalars.update({f"train/{side}/{k}": v for k, v in self.learning[side].take_losses().items()})
            log_scalars(self.logger, scalars, p.episodes)

    # -- policies, grades, checkpoints ------------------------------------------------------
    def policy_state(self, side: str) -> dict:
        """The side's current greedy policy: its architecture and plain network's weights."""
        learner = self.learners[side]
        return {"architecture": learner.architecture, "state_dict": learner.export(0).state_dict()}

    def greedy(self, side: str):
        """The side's current greedy policy, as a plain policy callable."""
        learner = self.learners[side]
        return LEARNED_POLICIES[side](learner.export(0), learner.architecture, self.params)

    def _grade_row(self, n_episodes: int) -> dict:
        return grade_row(self.greedy("dog"), self.greedy("sheep"), self.params, n_episodes, self.cfg.eval_seed,
                         self.progress.episodes, self.selection)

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
        """Collect and learn until the budget's episodes have finished."""
        p, budget = self.progress, self.cfg.budget
        bar = progress_bar(budget.train_episodes, 0, "selfplay", self.cfg.logger.progress_bar)
        start = time.perf_counter()
        try:
            for data in self.collector:
                data = frames_within_budget(time_major(data), budget.train_episodes - p.episodes)
                before = p.episodes
                self._learn_from(data)
                self._after_batch(before)
                done = p.episodes >= budget.train_episodes
                p.wall_seconds += time.perf_counter() - start
                start = time.perf_counter()
                if done or crossed(before, p.episodes, budget.checkpoint_every):
                    p.finished = done
                    if done:  # the sheep the run ends with (SheepSelection), in its learner and checkpoint
                        chosen = self.selection.final(self.policy_state("sheep"))
                        self.learners["sheep"].net.load_member(0, models_policy(chosen["architecture"],
                                                                                chosen["state_dict"]))
                    self.checkpoint()
                bar.update(p.episodes - before)
                bar.set_postfix(escape=f"{p.recent_escape_rate:.2f}", dog=self.roles["dog"],
                                sheep=self.roles["sheep"], refresh=False)
                if done:
                    break
        finally:
            bar.close()
            self.collector.shutdown()

    def grade(self) -> dict:
        """Grade the final greedy dog and sheep beside the reference dog; write
        ``results.json`` and the curve."""
        stats = {side: {"updates": self.learners[side].updates, "trained_episodes": self.trained_episodes[side]}
                 for side in SIDES}
        return grade_selfplay(self.run_dir, self.cfg, self.plain_cfg, self.params,
                              {side: self.greedy(side) for side in SIDES}, self.progress, stats,
                              self._reference_grades, self.selection)

    def run(self) -> dict:
        self.train()
        return self.grade()


def side_seed(seed: int, side: str) -> int:
    """The seed of a side's initial networks in a self-play run of ``seed``: the run's seed
    for the sheep (as its scripted-dog run of that seed), a derived one for the dog.
    Both self-play trainers seed this way."""
    return seed if side == "sheep" else derive_seed(seed, "dog")


# -- self-play on the population trainer ---------------------------------------------------------
class SelfPlayPopulation:
    """Self-play runs trained together, on the population trainer (``trainer:
    population``, the default): each member is one self-play run (its seed, its
    game, its budget), both of its sides learners of :class:`.population.StackedLearner`,
    stacked over members, in one :class:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv`.

    One step of every member's game (:meth:`train`):

    1. **act**: each side acts by its seat's role (module docstring): ``learn``,
       its learner exploring; ``frozen``, its greedy policy; ``past``, the greedy
       policy of the snapshot drawn from its pool;
    2. **step** the games by the rules; the sheep's reward is the rules', the dog's its
       negative (zero-sum);
    3. **store**: each side that learns stores its transition in its own memory;
    4. **update**: each side's learners that learn (and hold ``learning_starts``
       frames) take ``updates_per_frame`` gradient steps; the others change in
       nothing (no gradient, no Adam step, no target update, no annealing);
    5. at a member's episode ends, its schedule: snapshots join the pools every
       ``pool_every`` episodes, the roles are drawn again every ``opponent_every``
       episodes and at each alternating phase, every ``eval_every`` episodes both
       greedy policies are graded (and the curve rewritten), every
       ``checkpoint_every`` episodes and at the end ``dog.pt`` and ``sheep.pt``
       are written;
    6. at the end each member is graded (:func:`grade_selfplay`).

    The results, checkpoints and curve are the collector trainer's
    (:class:`SelfPlayRun`, ``trainer=collector``); starting from checkpoints
    (``selfplay.*_init``) is the collector trainer's. Like it, a population of
    self-play runs resumes after a kill (``resume=true``): every
    ``budget.checkpoint_every`` episodes of its leading member its whole state goes
    atomically to ``population.pt`` in the first member's run directory, and a resumed
    population ends exactly where an unkilled one ends (``tests/test_faults.py``).
    Finished members keep their slots (frozen) until the last one finishes.
    """

    def __init__(self, cfgs, device="cpu", progress_bar: bool | None = None):
        resolved = [resolve_selfplay_config(c) for c in cfgs]
        if not resolved:
            raise ConfigError("invalid population: no members")
        self.cfgs, self.params = [r[0] for r in resolved], [r[1] for r in resolved]
        _selfplay_compatible(self.cfgs)
        first, self.M = self.cfgs[0], len(self.cfgs)
        self.device = torch.device(device)
        torch.set_num_threads(first.num_threads)
        self.run_dirs = [os.path.abspath(c.run_dir) for c in self.cfgs]
        self.plain = [OmegaConf.to_container(c) for c in self.cfgs]
        self.state_path = os.path.join(self.run_dirs[0], POPULATION_STATE)
        saved = self._prepare()
        self.progress_bar = first.logger.progress_bar if progress_bar is None else progress_bar
        seed = first.seed
        self.gen = {k: torch.Generator(device=self.device).manual_seed(derive_seed(seed, k))
                    for k in ("env", "explore", "sample")}
        self.rngs = [np.random.default_rng(derive_seed(c.seed, "opponents")) for c in self.cfgs]
        self.env = BatchedDogSheepEnv(games=self.params, device=self.device, seed=seed)
        spec = self.env.full_action_spec_unbatched
        models_cfg = {"sheep": first.model, "dog": first.dog_model}
        self.mcfg, self.learners = {}, {}
        for side in SIDES:
            c = SimpleNamespace(**OmegaConf.to_container(models_cfg[side]))
            n_actions = int(spec[side, "action"].space.n) if c.algorithm == "dqn" else 1
            seeds = [side_seed(cfg.seed, side) for cfg in self.cfgs]
            self.mcfg[side] = c
            self.learners[side] = StackedLearner(c, n_actions, seeds, self.device, uneven=True)
        self.progress = [Progress() for _ in range(self.M)]
        self.trained = {side: [0] * self.M for side in SIDES}  # episodes each side learned in
        self.updates = {side: [0] * self.M for side in SIDES}
        self.credit = {side: 0.0 for side in SIDES}
        self.pools = {side: [[] for _ in range(self.M)] for side in SIDES}  # (episodes, policy row)
        self.roles = {side: ["learn"] * self.M for side in SIDES}
        self.opponents = {side: [None] * self.M for side in SIDES}  # when a past seat's snapshot was taken
        self.past = {side: None for side in SIDES}  # a policy network holding each member's past snapshot
        self.active = [True] * self.M
        self.loggers = [make_logger(c.logger.backend, d) for c, d in zip(self.cfgs, self.run_dirs)]
        self.reference_grades = [{} for _ in range(self.M)]
        self.selections = [SheepSelection(c.selfplay.sheep_selection, c.budget.periodic_eval_episodes, c.eval_seed)
                           for c in self.cfgs]
        self.wall_seconds = 0.0
        self.obs = None
        if saved is None:
            for m in range(self.M):
                self._draw_roles(m)
        else:
            self._restore(saved)
        self._masks()

    # -- resuming ---------------------------------------------------------------------------
    def _prepare(self) -> dict | None:
        """The saved state to resume (``population.pt`` in the first member's run directory),
        if any, after locking the members' directories and refusing to overwrite anything
        not asked to (:func:`.run_base.prepare_run_dir`); a refused population holds no lock."""
        for d in self.run_dirs:
            runlock.acquire(d)
        try:
            exists = os.path.isfile(self.state_path)
            if exists and any(c.overwrite for c in self.cfgs):
                os.unlink(self.state_path)  # a member trained afresh restarts its population
                exists = False
            for d, cfg in zip(self.run_dirs, self.cfgs):
                prepare_run_dir(d, cfg.overwrite, cfg.resume, marks=OWNED, owned=OWNED, resumable=exists)
            if not exists:
                return None
            if not self.cfgs[0].resume:
                raise ConfigError(f"invalid config resume=False: {self.state_path!r} holds a self-play population "
                                  "in training; pass resume=true to continue it or overwrite=true to start again")
            return read_state(self.state_path, SELFPLAY_STATE_FORMAT, self.plain, self.device)
        except BaseException:
            for d in self.run_dirs:
                runlock.release(d)
            raise

    def state_dict(self) -> dict:
        """Everything a killed self-play population needs to go on exactly."""
        return {
            "format": SELFPLAY_STATE_FORMAT, "configs": self.plain,
            "learners": {side: learner.state_dict() for side, learner in self.learners.items()},
            "progress": [p.state_dict() for p in self.progress],
            "trained": self.trained, "updates": self.updates, "credit": self.credit,
            "pools": {side: [[[episodes, row.clone()] for episodes, row in pool] for pool in pools]
                      for side, pools in self.pools.items()},
            "roles": self.roles, "opponents": self.opponents, "active": list(self.active),
            "rngs": [json.dumps(rng.bit_generator.state) for rng in self.rngs],  # 128-bit integers, as text
            "generators": {k: g.get_state() for k, g in self.gen.items()},
            "env": {name: getattr(self.env, name).clone() for name in STATE_ATTRIBUTES},
            "obs": self.obs.clone(),
            "selections": [sel.best for sel in self.selections],
            "loggers": [None if lg is None else lg.state_dict() for lg in self.loggers],
            "wall_seconds": self.wall_seconds,
        }

    def _restore(self, saved: dict) -> None:
        for side, learner in self.learners.items():
            learner.load_state_dict(saved["learners"][side])
        for p, state in zip(self.progress, saved["progress"]):
            p.load_state_dict(state)
        self.trained, self.updates, self.credit = saved["trained"], saved["updates"], saved["credit"]
        self.pools = {side: [[(int(e), row) for e, row in pool] for pool in pools] for side, pools in saved["pools"].items()}
        self.roles, self.opponents, self.active = saved["roles"], saved["opponents"], list(saved["active"])
        for rng, state in zip(self.rngs, saved["rngs"]):
            rng.bit_generator.state = json.loads(state)
        for k, g in self.gen.items():
            g.set_state(saved["generators"][k].cpu())
        for name, value in saved["env"].items():
            setattr(self.env, name, value.to(self.device))
        self.obs = saved["obs"].to(self.device)
        for sel, best in zip(self.selections, saved["selections"]):
            sel.best = best
        for lg, state, cfg, d in zip(self.loggers, saved["loggers"], self.cfgs, self.run_dirs):
            restore_logger(lg, state, cfg.logger.backend, d)
        self.wall_seconds = saved["wall_seconds"]

    def _save_state(self) -> None:
        state = self.state_dict()
        atomic_write(self.state_path, lambda fh: torch.save(state, fh))

    # -- who plays --------------------------------------------------------------------------
    def _draw_roles(self, m: int) -> None:
        """Draw what acts in member ``m``'s seats (:func:`draw_roles`)."""
        rng = self.rngs[m]
        roles = draw_roles(self.cfgs[m].selfplay, self.progress[m].episodes,
                           {side: len(self.pools[side][m]) > 0 for side in SIDES}, rng)
        for side, role in roles.items():
            self.roles[side][m] = role
            self.opponents[side][m] = None
            if role == "past":
                pool = self.pools[side][m]
                self.opponents[side][m], _ = pool[int(rng.integers(len(pool)))]

    def _masks(self) -> None:
        """The stacked tensors of who learns, who plays a past snapshot, and the exploration levels."""
        dev = self.device
        self.learning, self.level = {}, {}
        for side, learner in self.learners.items():
            learning = [self.active[m] and self.roles[side][m] == "learn" for m in range(self.M)]
            self.learning[side] = torch.tensor(learning, device=dev)
            level = learner.level(torch.tensor(self.trained[side], device=dev))
            self.level[side] = level * self.learning[side]  # 0: greedy
            past = [self.roles[side][m] == "past" for m in range(self.M)]
            self.past[side] = None
            if any(past):
                rows = [dict(self.pools[side][m])[self.opponents[side][m]] if past[m] else learner.net.flat[m]
                        for m in range(self.M)]
                self.past[side] = (learner.net.with_rows(torch.stack(rows).to(dev)), torch.tensor(past, device=dev))

    # -- one step ---------------------------------------------------------------------------
    def _act(self, side: str, obs: torch.Tensor) -> torch.Tensor:
        learner = self.learners[side]
        action = learner.act(obs, self.level[side], self.gen["explore"])
        if self.past[side] is not None:
            net, rows = self.past[side]
            past = learner.greedy(obs, net)
            action = torch.where(rows if action.dim() == 1 else rows[:, None], past, action)
        return action

    def _step(self) -> list[tuple[int, int]]:
        obs = self.obs
        actions = {side: self._act(side, obs) for side in SIDES}
        flat = {side: a.squeeze(-1) if a.dim() > 1 else a for side, a in actions.items()}
        reward, code = self.env.advance(flat["sheep"], flat["dog"])
        next_obs = self.env.observe()
        terminated = (code == int(Outcome.CAPTURED)) | (code == int(Outcome.ESCAPED))
        for side, sign in (("sheep", 1.0), ("dog", -1.0)):
            self.learners[side].store(obs, next_obs, actions[side], sign * reward, terminated, mask=self.learning[side])
        ended = (code != int(Outcome.RUNNING)).nonzero().squeeze(-1)
        finished = [(s, o) for s, o in zip(ended.tolist(), code[ended].tolist())] if ended.numel() else []
        if finished:
            u = torch.rand((3, ended.numel()), generator=self.gen["env"], dtype=torch.float64, device=self.device)
            self.obs = next_obs.clone()
            self.obs[ended] = self.env.restart(ended, u)
        else:
            self.obs = next_obs
        for side, learner in self.learners.items():
            rows = self.learning[side] & learner.ready()
            if not bool(rows.any()):
                continue
            self.credit[side] += learner.mcfg.updates_per_frame
            n = int(self.credit[side])
            self.credit[side] -= n
            for _ in range(n):
                learner.update(self.gen["sample"], rows)
            for m in rows.nonzero().squeeze(-1).tolist():
                self.updates[side][m] += n
        for m in range(self.M):
            if self.active[m]:
                self.progress[m].frames += 1
        return finished

    # -- a member's schedule ----------------------------------------------------------------
    def greedy(self, side: str, m: int):
        """Member ``m``'s current greedy policy of ``side``, as a plain policy callable."""
        learner = self.learners[side]
        return LEARNED_POLICIES[side](learner.export(m), learner.architecture, self.params[m])

    def _policy_state(self, side: str, m: int) -> dict:
        """Member ``m``'s policy of ``side`` for its checkpoint: the current one, or for
        the sheep of a finished member the one :class:`SheepSelection` chose."""
        learner = self.learners[side]
        state = {"architecture": learner.architecture, "state_dict": learner.export(m).state_dict()}
        return self.selections[m].final(state) if side == "sheep" and self.progress[m].finished else state

    def _checkpoint(self, m: int) -> None:
        cfg = self.cfgs[m]
        for side in SIDES:
            save_checkpoint(os.path.join(self.run_dirs[m], CHECKPOINTS[side]), {
                "group": side,
                "model": (cfg.dog_model if side == "dog" else cfg.model).name,
                "params": self.params[m].as_dict(),
                "config": self.plain[m],
                "policy": self._policy_state(side, m),
                "progress": self.progress[m].state_dict(),
                "trainer": "population",
            })

    def _finish_episode(self, m: int, outcome: int) -> bool:
        """Count member ``m``'s finished episode and do what its schedule says is due;
        returns whether the roles changed."""
        p, cfg = self.progress[m], self.cfgs[m]
        sp, budget = cfg.selfplay, cfg.budget
        before = p.episodes
        p.record([outcome], 0)
        for side in SIDES:
            if self.roles[side][m] == "learn":
                self.trained[side][m] += 1
        changed = True  # the levels anneal with the trained episodes
        if crossed(before, p.episodes, sp.pool_every) and sp.pool_size > 0:
            for side in SIDES:
                pool = self.pools[side][m]
                pool.append((p.episodes, self.learners[side].net.flat[m].clone()))
                del pool[: max(0, len(pool) - sp.pool_size)]
        new_phase = sp.schedule == "alternating" and crossed(before, p.episodes, sp.phase_episodes)
        if new_phase or crossed(before, p.episodes, sp.opponent_every):
            self._draw_roles(m)
        if crossed(before, p.episodes, budget.eval_every):
            row = grade_row(self.greedy("dog", m), self.greedy("sheep", m), self.params[m],
                            budget.periodic_eval_episodes, cfg.eval_seed, p.episodes, self.selections[m])
            self.selections[m].offer(row, self._policy_state("sheep", m))
            p.history["eval"].append(row)
            curve_so_far(self.run_dirs[m], cfg, self.params[m], p, self.reference_grades[m])
            log_scalars(self.loggers[m], {f"eval/{k}": row[k] for k in EVAL_SCALARS if row[k] is not None}, p.episodes)
        if crossed(before, p.episodes, budget.log_every):
            p.history["train"].append({"episodes": p.episodes, "escape_rate": p.recent_escape_rate,
                                       "roles": {s: self.roles[s][m] for s in SIDES},
                                       "past_opponents": {s: self.opponents[s][m] for s in SIDES}})
            scalars = {"train/escape_rate": p.recent_escape_rate, "train/frames": p.frames}
            for side in SIDES:
                scalars[f"train/{side}/exploration"] = float(self.level[side][m])
                scalars[f"train/{side}/updates"] = self.updates[side][m]
            log_scalars(self.loggers[m], scalars, p.episodes)
        if p.episodes >= budget.train_episodes:
            p.finished = True
            self.active[m] = False
            self._checkpoint(m)
        elif crossed(before, p.episodes, budget.checkpoint_every):
            self._checkpoint(m)
        return changed

    # -- the run ----------------------------------------------------------------------------
    def train(self) -> None:
        """Step every member's game until each has finished its episodes."""
        if self.obs is None:  # a resumed population goes on with its games in progress
            self.env.restart(torch.arange(self.M, device=self.device),
                             torch.rand((3, self.M), generator=self.gen["env"], dtype=torch.float64, device=self.device))
            self.obs = self.env.observe()
        total = sum(c.budget.train_episodes for c in self.cfgs)
        name = "selfplay" if self.M == 1 else f"selfplay population of {self.M}"
        bar = progress_bar(total, sum(p.episodes for p in self.progress), name, self.progress_bar)
        every = self.cfgs[0].budget.checkpoint_every
        start = time.perf_counter()
        with lean_arithmetic():
            try:
                while any(self.active):
                    ended = self._step()
                    changed = False
                    lead_before = max(p.episodes for p in self.progress)
                    for m, outcome in ended:
                        if self.active[m]:
                            bar.update(1)
                            changed |= self._finish_episode(m, outcome)
                    if changed:
                        self._masks()
                        lead = max(p.episodes for p in self.progress)
                        if crossed(lead_before, lead, every) or not any(self.active):
                            self.wall_seconds += time.perf_counter() - start
                            start = time.perf_counter()
                            self._save_state()
                        if self.M == 1:
                            bar.set_postfix(escape=f"{self.progress[0].recent_escape_rate:.2f}",
                                            dog=self.roles["dog"][0], sheep=self.roles["sheep"][0], refresh=False)
            finally:
                bar.close()
        self.wall_seconds += time.perf_counter() - start

    def run(self) -> list[dict]:
        """Train (what is left), then grade every member (:func:`grade_selfplay`), and drop the state."""
        self.train()
        results = []
        for m in range(self.M):
            p = self.progress[m]
            p.wall_seconds = self.wall_seconds / self.M  # a member's share of the population's time
            stats = {side: {"updates": self.updates[side][m], "trained_episodes": self.trained[side][m]}
                     for side in SIDES}
            greedy = {"dog": self.greedy("dog", m),
                      "sheep": LearnedSheep.from_state(self._policy_state("sheep", m), self.params[m])}
            results.append(grade_selfplay(
                self.run_dirs[m], self.cfgs[m], self.plain[m], self.params[m], greedy, p, stats,
                self.reference_grades[m], self.selections[m],
                trainer="population", population={"members": self.M, "wall_seconds": self.wall_seconds}))
        if os.path.isfile(self.state_path):
            os.unlink(self.state_path)  # every member's checkpoints and results are written
        return results


def _selfplay_compatible(cfgs) -> None:
    """Refuse self-play members that cannot share a population, naming the key that differs."""
    first = cfgs[0]
    for cfg in cfgs:
        for side in SIDES:
            if cfg.selfplay[f"{side}_init"] is not None:
                raise ConfigError(f"invalid config selfplay.{side}_init={cfg.selfplay[f'{side}_init']!r}: starting "
                                  "from a checkpoint is the collector trainer's (add trainer=collector)")
    for cfg in cfgs:
        for section in ("model", "dog_model", "selfplay"):
            for key in sorted(set(first[section]) | set(cfg[section])):
                if key != "name" and first[section].get(key) != cfg[section].get(key):
                    raise ConfigError(f"invalid population: {section}.{key} differs between members "
                                      f"({first[section].get(key)!r}, {cfg[section].get(key)!r}); a population "
                                      "shares its learners and schedule")
        for key in ("sheep_action", "dog_action", "n_deflections", "sheep_spawn"):
            if first.env[key] != cfg.env[key]:
                raise ConfigError(f"invalid population: env.{key} differs between members "
                                  f"({first.env[key]!r}, {cfg.env[key]!r}); a population shares its action sets")
    dirs = [os.path.abspath(c.run_dir) for c in cfgs]
    if len(set(dirs)) != len(dirs):
        raise ConfigError("invalid population: two members share a run_dir")


# -- grading, shared by both self-play trainers -----------------------------------------------
def reference_grade(cfg, params, n_episodes: int, cache: dict) -> dict:
    """The reference dog (``env.dog``) graded like a learned one (kept in ``cache`` by size)."""
    if n_episodes not in cache:
        cache[n_episodes] = grading.grade_dog(make_dog_policy(cfg.env.dog, params), params, n_episodes, cfg.eval_seed)
    return cache[n_episodes]


def game_value(params) -> float | None:
    """The game's value: what the min-max dog (:func:`~dogsheep_marl.analysis.oracle.solve_best_dog`)
    concedes to a best-responding sheep, the floor of every dog's exploitability
    (``None`` where the cost guard refuses the solve). Solved once, cached on disk."""
    from ..analysis.oracle import solve_best_dog
    from ..errors import OracleTooLarge

    try:
        return float(solve_best_dog(params).escape_probability())
    except OracleTooLarge:
        return None


def scripted_oracle(params) -> float:
    """The oracle's escape probability against the scripted dog (the sheep panel's ceiling line)."""
    from ..analysis.oracle import solve

    return float(solve(params).escape_probability())


EVAL_SCALARS = ("dog_best_response", "sheep_escape_rate", "sheep_worst_case")  # the periodic gradings' logged scalars


def grade_row(dog, sheep, params, n_episodes: int, seed: int, episodes: int, selection: SheepSelection) -> dict:
    """A periodic grading: what the greedy dog concedes to its best response and to the
    named sheep, the greedy sheep's escape rate against the scripted dog and, where
    ``selection`` chooses by it, what the sheep keeps against its best dog
    (``sheep_worst_case``, on the validation starts; else ``None``)."""
    graded_dog = grading.grade_dog(dog, params, n_episodes, seed)
    ev = evaluation.evaluate(sheep, ScriptedDog(params), params, n_episodes, seed)
    return {"episodes": episodes, "dog_best_response": grading.conceded(graded_dog),
            "dog_against_named_sheep": graded_dog["against_named_sheep"],
            **{f"sheep_{k}": ev[k] for k in ("escape_rate", "ci_low", "ci_high")},
            "sheep_worst_case": selection.worst_case(sheep, params)}


def curve_so_far(run_dir: str, cfg, params, progress, reference_cache: dict) -> None:
    """Rewrite the run's curve at a periodic grading (the final one adds the final grades)."""
    n = cfg.budget.periodic_eval_episodes
    selfplay_curve(os.path.join(run_dir, CURVE), progress.history,
                   {"reference_dog": {"dog": cfg.env.dog, **reference_grade(cfg, params, n, reference_cache)},
                    "game_value": game_value(params), "oracle_escape_rate": scripted_oracle(params)},
                   f"self-play at speed ratio {params.speed_ratio:g}, seed {cfg.seed} ({progress.episodes} episodes so far)")


def trained_best_response(run_dir: str, plain_cfg: dict) -> dict:
    """A sheep of the run's sheep model trained afresh against the frozen final
    dog (``dog.pt``) by the scripted-dog training: the best response to a dog
    that reads more than ``(rs, Δθ)``, bounded from below."""
    cfg = plain_cfg
    budget = dict(cfg["budget"], train_episodes=cfg["selfplay"]["best_response_episodes"], eval_every=0,
                  checkpoint_every=0)
    run = {
        **{k: cfg[k] for k in ("seed", "eval_seed", "num_threads", "model", "collector")},
        "run_dir": os.path.join(run_dir, BEST_RESPONSE_DIR), "resume": False, "overwrite": True,
        "env": dict(cfg["env"], dog=CHECKPOINT_PREFIX + os.path.join(run_dir, CHECKPOINTS["dog"])),
        "budget": budget, "logger": {"backend": "none", "progress_bar": cfg["logger"]["progress_bar"]},
    }
    trained = training.TrainingRun(run).run()
    ev = trained["grade"]
    return {"method": f"trained {cfg['model']['algorithm']} sheep ({budget['train_episodes']} episodes)",
            "escape_rate": ev["escape_rate"], "ci_low": ev["escape_ci_low"], "ci_high": ev["escape_ci_high"],
            "run_dir": BEST_RESPONSE_DIR}


DOG_VALUE_TARGET = 0.01  # a learned dog ends within 1 point of the game's value (its exploitability)


def value_targets(targets: dict, graded_dog: dict, value: float | None) -> dict:
    """Self-play's targets plus the dog's *exploitability*: what its best response
    escapes above the game's value (the min-max dog's), against :data:`DOG_VALUE_TARGET`."""
    conceded = grading.conceded(graded_dog)
    above = None if conceded is None or value is None else conceded - value
    return {**targets, "dog_above_game_value": above, "dog_value_target": DOG_VALUE_TARGET,
            "dog_value_target_met": None if above is None else above <= DOG_VALUE_TARGET}


def grade_selfplay(run_dir: str, cfg, plain_cfg: dict, params, greedy: dict, progress, stats: dict,
                   reference_cache: dict, selection: SheepSelection, **extra) -> dict:
    """Grade a self-play run's final greedy dog and sheep (``greedy``: side → policy;
    the sheep the one ``selection`` chose) beside the reference dog; write
    ``results.json`` and the curve. ``stats``: side → its ``updates`` and
    ``trained_episodes``; ``extra`` adds trainer-specific entries. With
    ``least_exploitable`` the sheep's worst case (:func:`grading.worst_case`) is
    also graded, on the final grade's starts."""
    start = time.perf_counter()
    n, seed = cfg.budget.eval_episodes, cfg.eval_seed
    dog = grading.grade_dog(greedy["dog"], params, n, seed)
    if dog["best_response"] is None:
        dog["best_response"] = trained_best_response(run_dir, plain_cfg)
    sheep = grading.grade(greedy["sheep"], params, None, n, seed, resolution_error=cfg.budget.resolution_error)
    worst = grading.worst_case(greedy["sheep"], params, n, seed) if selection.on else None
    reference = reference_grade(cfg, params, n, reference_cache)
    p = progress
    results = {
        "kind": "selfplay",
        "speed_ratio": params.speed_ratio,
        "seed": cfg.seed,
        "schedule": cfg.selfplay.schedule,
        "train_episodes": p.episodes,
        "train_frames": p.frames,
        "train_escape_rate": p.train_escape_rate,
        "wall_seconds": p.wall_seconds + time.perf_counter() - start,
        "train_wall_seconds": p.wall_seconds,
        "dog": {"model": cfg.dog_model.name, "algorithm": cfg.dog_model.algorithm,
                "observation": cfg.dog_model.observation, **stats["dog"],
                "checkpoint": CHECKPOINTS["dog"], **dog},
        "sheep": {"model": cfg.model.name, "algorithm": cfg.model.algorithm, **stats["sheep"],
                  "checkpoint": CHECKPOINTS["sheep"], "selection": selection.rule, "selected": selection.selected(),
                  "worst_case": worst, "grade": sheep},
        "reference_dog": {"dog": cfg.env.dog, **reference},
        "targets": value_targets(grading.selfplay_targets(dog, reference, sheep), dog, game_value(params)),
        "game_value": game_value(params),
        "learning_curve": p.history,
        "params": params.as_dict(),
        "config": plain_cfg,
        **extra,
        "provenance": provenance(),
    }
    selfplay_curve(os.path.join(run_dir, CURVE), p.history, results,
                   f"self-play at speed ratio {params.speed_ratio:g}, seed {cfg.seed}")
    write_json(os.path.join(run_dir, RESULTS), results)
    return results


def train(cfg) -> dict:
    """Run the self-play a config describes and return its results (also
    written to ``results.json`` in the run directory): a one-member
    :class:`SelfPlayPopulation` (``trainer=population``, the default) or a
    :class:`SelfPlayRun` (``trainer=collector``)."""
    if trainer_of(cfg) == "population":
        return SelfPlayPopulation([cfg]).run()[0]
    return SelfPlayRun(cfg).run()


def summary(results: dict) -> str:
    """The graded self-play run in a few lines, as ``train/selfplay.py`` prints it."""
    dog, sheep, ref, tg = results["dog"], results["sheep"], results["reference_dog"], results["targets"]

    def named(graded):
        return ", ".join(f"{k} {v:.3f}" for k, v in graded["against_named_sheep"].items())

    def best(graded):
        b = graded["best_response"]
        value = grading.conceded(graded)
        return f"{value:.3f} ({b['method']})"

    lines = [
        f"self-play ({results['schedule']}) at speed ratio {results['speed_ratio']:g}, seed {results['seed']}: "
        f"{results['train_episodes']} episodes, {results['train_frames']} frames, {results['wall_seconds']:.0f} s",
        f"  dog {dog['model']} ({dog['algorithm']}, observation={dog['observation']}): best response escapes {best(dog)}",
        f"    named sheep escape: {named(dog)}",
        f"  reference dog {ref['dog']}: best response escapes {best(ref)}",
        "  game value (the min-max dog's, the floor): "
        + ("not solved (too large)" if results.get("game_value") is None else f"{results['game_value']:.3f}"),
        f"    named sheep escape: {named(ref)}",
    ]
    if tg.get("dog_above_game_value") is not None:
        lines.append(f"  dog's exploitability: {100 * tg['dog_above_game_value']:+.1f} points above the game value "
                     f"(target <= {100 * tg['dog_value_target']:.0f}: {'met' if tg['dog_value_target_met'] else 'not met'})")
    if tg["dog_extra_escapes"] is not None:
        lines.append(f"  dog concedes {100 * tg['dog_extra_escapes']:+.1f} points vs the reference "
                     f"(target <= {100 * tg['dog_target']:.0f}: {'met' if tg['dog_target_met'] else 'not met'})")
    if sheep.get("selected"):
        chosen = sheep["selected"]
        lines.append(f"  sheep chosen at {chosen['episodes']} episodes (least exploitable: kept "
                     f"{chosen['validation_worst_case']:.3f} against its strongest dog on "
                     f"{chosen['validation_episodes']} validation starts)")
    if sheep.get("worst_case"):
        worst = sheep["worst_case"]
        value = results.get("game_value")
        lines.append(f"  sheep's worst case (the stronger of its best dog and the min-max dog): {worst['escape_rate']:.3f} "
                     f"[{worst['ci_low']:.3f}, {worst['ci_high']:.3f}]"
                     + ("" if value is None else f"; the game value, the most any sheep keeps in probability: {value:.3f}"))
    lines.append(f"  sheep {sheep['model']} ({sheep['algorithm']}) against the scripted dog:")
    lines += grading.format_grade(sheep["grade"], indent="    ")
    return "\n".join(lines)


def main(cfg) -> dict:
    """What ``train/selfplay.py`` runs: train, print the summary, and turn a bad
    config or checkpoint into a one-line error (any other error keeps its
    traceback)."""
    from ..errors import USER_ERRORS  # ConfigError, CheckpointError, OracleTooLarge

    try:
        results = train(cfg)
    except USER_ERRORS as err:
        raise SystemExit(f"error: {err}") from None
    print(summary(results))
    return results
