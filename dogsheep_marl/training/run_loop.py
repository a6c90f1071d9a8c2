"""The one run loop: every member's game stepped at once, with one or two learning sides.

Every trainer of the batched env is this loop. A *member* is one whole run (its
seed, its game, its budget, its run directory); the members' games are one
:class:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv` (one game per member, as
the paper trains), and each learning *side* (the sheep; in self-play the dog too)
is one :class:`~.learner.StackedLearner` over all members. What is not learned is
the scripted dog, eq. 11 (:func:`~dogsheep_marl.policies.scripted_dog_fraction`).
Two schedules use it: :class:`.population.Population` (a sheep against eq. 11) and
:class:`.selfplay.SelfPlayPopulation` (both sides learn); they say what a member does
when an episode of its game ends.

One step of every member's game (:meth:`RunLoop.train`):

1. **act**: each side acts for its observation: a learning side by its learner,
   exploring at its member's level (a schedule may seat a greedy or past policy), the
   scripted dog by eq. 11;
2. **step**: every game advances by the rules (the dog's reward is the sheep's, negated:
   zero-sum); a finished game restarts from a fresh start;
3. **store**: each learning side stores its transition in its member's own replay memory
   (:class:`~.replay.StackedReplay`; with ``model.n_step > 1`` through the
   :class:`~.replay.NStepWindow`);
4. **update**: each side's members that learn and hold ``learning_starts`` frames take
   ``updates_per_frame`` gradient steps; the others change in nothing;
5. **episode ends**: the member's episode is counted and its schedule runs (evaluation,
   selection, log rows, checkpoints); a member at ``budget.train_episodes`` is done: its
   final policies are kept apart and written, it is graded at once (its ``results.json``,
   so a sweep reports each run as it finishes, not when its population does; the loop's
   clock stops meanwhile), and its slot goes on unread (exploring, storing, never updated)
   until a quarter of the slots are done, when the stacked tensors keep only the members
   still training (:meth:`RunLoop._compact`);
6. every ``budget.checkpoint_every`` episodes of the leading member the whole loop goes
   atomically to ``population.pt``, and a killed run resumes from it exactly
   (``resume=true``; ``tests/test_faults.py``);
7. at the end the state file goes (a loop resumed after its last member finished grades
   the members it has no results of).

The random draws come from three streams of the loop's seed (:func:`.run_base.derive_seed`):
``env`` (the starts), ``explore`` (the exploring actions) and ``sample`` (the replay's
batches). A member's statistics do not depend on its population; its exact trajectory does.

The loop runs in ``torch.inference_mode`` with denormal floats flushed to zero
(:func:`lean_arithmetic`); the learner leaves it for its loss. Its process keeps freed
memory for the next step's tensors (:func:`.allocator.keep_freed_memory`).
"""

from __future__ import annotations

import contextlib
import os
import time

import torch
from omegaconf import OmegaConf

from ..atomic import atomic_write
from ..envs.batched import STATE_ATTRIBUTES, BatchedDogSheepEnv
from ..errors import ConfigError
from ..ops import torch_ops
from ..policies import scripted_dog_discrete, scripted_dog_fraction
from ..rules import Outcome
from ..runfiles import POPULATION_STATE
from .allocator import keep_freed_memory
from .learner import LossMeans, StackedLearner, UpdateCredit
from .run_base import Progress, crossed, derive_seed, make_logger, progress_bar
from .run_state import LoopState

SIDES = ("dog", "sheep")  # the order the sides act in
SIGN = {"sheep": 1.0, "dog": -1.0}  # zero-sum: the dog's reward is the sheep's, negated


@contextlib.contextmanager
def lean_arithmetic():
    """How the loop runs: in ``torch.inference_mode`` (no autograd bookkeeping on the
    acting, stepping and storing, about a quarter of a one-member step;
    :meth:`.learner.StackedLearner.update` leaves it for its loss) with denormal floats
    flushed to zero (Adam's moments of dead units decay into them, and each operation on
    one costs several times a normal one on the CPU). The flush is the process's
    floating-point state, so it is switched off again on the way out."""
    torch.set_flush_denormal(True)
    try:
        with torch.inference_mode():
            yield
    finally:
        torch.set_flush_denormal(False)


@contextlib.contextmanager
def ordinary_arithmetic():
    """Inside :func:`lean_arithmetic`, the process's ordinary arithmetic again (no flush, no
    inference mode): a member graded while the loop runs is graded as after it, bit for bit."""
    torch.set_flush_denormal(False)
    try:
        with torch.inference_mode(False):
            yield
    finally:
        torch.set_flush_denormal(True)


class RunLoop(LoopState):
    """The loop (module docstring). A schedule subclasses it and gives:

    * :attr:`STATE_FORMAT`, :attr:`MARKS` and :attr:`OWNED` (what marks a run directory
      as holding a run, what ``overwrite=true`` removes);
    * :meth:`_learners`: ``{side: StackedLearner}`` for the sides that learn;
    * :meth:`_episode_ended` (the member's schedule), :meth:`_final_state`,
      :meth:`_save_member` and :meth:`grade_member`;
    * optionally :meth:`_roles_changed` (who learns, who plays a past policy) and the
      extra state (:meth:`_extra_state`, :meth:`_restore_extra`).

    ``cfgs`` and ``params``: the members' resolved configs and games; ``state_dir``:
    where ``population.pt`` is kept while the loop runs (default: the first member's
    run directory); ``seed``: the loop's random streams (default: the first member's).
    """

    STATE_FORMAT = ""
    MARKS: tuple = ()
    OWNED: tuple = ()
    name = "population"

    def __init__(self, cfgs, params, state_dir: str | None = None, seed: int | None = None, device="cpu",
                 progress_bar: bool | None = None):
        if not cfgs:
            raise ConfigError("invalid population: no members")
        self.cfgs, self.params, self.M = list(cfgs), list(params), len(cfgs)
        first = self.cfgs[0]
        self.device = torch.device(device)
        torch.set_num_threads(first.num_threads)
        keep_freed_memory()
        self.run_dirs = [os.path.abspath(c.run_dir) for c in self.cfgs]
        self.state_dir = os.path.abspath(state_dir or self.run_dirs[0])
        self.state_path = os.path.join(self.state_dir, POPULATION_STATE)
        self.seed = first.seed if seed is None else seed
        self.progress_bar = first.logger.progress_bar if progress_bar is None else progress_bar
        self.plain = [OmegaConf.to_container(c) for c in self.cfgs]
        self.gen = {k: torch.Generator(device=self.device).manual_seed(derive_seed(self.seed, k))
                    for k in ("env", "explore", "sample")}
        self.env = BatchedDogSheepEnv(games=self.params, device=self.device, seed=self.seed)
        self.learners: dict[str, StackedLearner] = self._learners()
        self.progress = [Progress() for _ in range(self.M)]
        self.active = [True] * self.M  # members still training
        self.slots = list(range(self.M))  # the member in each slot of the stacked tensors (see _compact)
        self.roles = {side: ["learn"] * self.M for side in self.learners}  # what acts in each member's seats
        self.trained = {side: [0] * self.M for side in self.learners}  # episodes each member's side learned in
        self.updates = {side: [0] * self.M for side in self.learners}  # gradient steps of each member's side
        self.credit = {side: UpdateCredit(l.mcfg.updates_per_frame) for side, l in self.learners.items()}
        self.losses = {side: LossMeans() for side in self.learners}  # since each member's last log row
        self.final: dict[int, dict] = {}  # a finished member's final policy states, by side
        self.graded: dict[int, dict] = {}  # a finished member's results (graded as it finished)
        self.frames = 0  # steps of the loop: each member took this many frames (until it finished)
        self.wall_seconds = 0.0
        self.obs = None  # the observation each slot's next action reads
        saved = self._prepare()
        self.loggers = [make_logger(c.logger.backend, d) for c, d in zip(self.cfgs, self.run_dirs)]
        if saved is None:
            self._started()
        else:
            self._compact(saved["slots"])
            self._restore(saved)

    # -- what a schedule gives ----------------------------------------------------------------
    def _learners(self) -> dict[str, StackedLearner]:
        raise NotImplementedError

    def _started(self) -> None:
        """A fresh loop's first draws (self-play: the roles)."""

    def _episode_ended(self, m: int, before: int) -> None:
        raise NotImplementedError

    def _final_state(self, side: str, m: int) -> dict:
        """Member ``m``'s final policy state of ``side`` once it is done (default: its current one)."""
        return self.policy_state(side, m)

    def _save_member(self, m: int) -> None:
        raise NotImplementedError

    def grade_member(self, m: int) -> dict:
        raise NotImplementedError

    def _roles_changed(self) -> None:
        """The stacked tensors that follow the roles (self-play: the past policies in the seats)."""

    def _extra_state(self) -> dict:
        return {}

    def _restore_extra(self, saved: dict) -> None:
        pass

    def _postfix(self) -> dict:
        return {"training": sum(self.active)}

    def _save_state(self) -> None:
        state = self.state_dict()
        atomic_write(self.state_path, lambda fh: torch.save(state, fh))

    # -- members and slots --------------------------------------------------------------------
    def slot(self, m: int) -> int:
        return self.slots.index(m)

    def policy_state(self, side: str, m: int) -> dict:
        """Member ``m``'s policy of ``side`` in the checkpoints' format: its final one once it
        is done (its slot goes on unread), else its current greedy one."""
        if m in self.final:
            return self.final[m][side]
        learner = self.learners[side]
        return {"architecture": learner.architecture, "state_dict": learner.export(self.slot(m)).state_dict()}

    def _compact(self, keep) -> None:
        """Keep only the slots ``keep`` (positions in :attr:`slots`) in every stacked
        tensor: weights, target weights, Adam's moments, replay memories and games.
        Finished members stop costing anything (their final policies are kept apart)."""
        keep = list(keep)
        if keep == list(range(len(self.slots))):
            return
        idx = torch.tensor(keep, dtype=torch.long, device=self.device)
        with torch.inference_mode(False):  # what the learners keep takes part in their autograd updates
            for side, learner in self.learners.items():
                learner.keep(idx)
                self.losses[side].keep(idx)
        old = self.env
        self.env = BatchedDogSheepEnv(games=[self.params[self.slots[s]] for s in keep], device=self.device, seed=self.seed)
        for name in STATE_ATTRIBUTES:
            setattr(self.env, name, getattr(old, name)[idx].clone())
        if self.obs is not None:
            self.obs = self.obs[idx]
        self.slots = [self.slots[s] for s in keep]

    def _masks(self) -> None:
        """Per slot and side: who learns (``None``: every slot), the exploration levels, and
        what follows the roles."""
        dev = self.device
        self.learning, self.level, self.seated = {}, {}, {}
        for side, learner in self.learners.items():
            learns = [self.roles[side][m] == "learn" for m in self.slots]
            seat = torch.tensor(learns, device=dev)
            self.level[side] = learner.level(torch.tensor([self.trained[side][m] for m in self.slots], device=dev))
            if not all(learns):
                self.level[side] = self.level[side] * seat  # 0: greedy
            self.seated[side] = None if all(learns) else seat  # who stores its frames
            rows = [learns[s] and self.active[m] for s, m in enumerate(self.slots)]
            self.learning[side] = None if all(rows) else torch.tensor(rows, device=dev)
        self._roles_changed()

    # -- one step -----------------------------------------------------------------------------
    def _act(self, side: str, obs: torch.Tensor) -> torch.Tensor:
        """Every slot's action of ``side`` for its observation ``[M, 7]``."""
        if side not in self.learners:  # eq. 11's dog, in every game at once
            _, dtheta = self.env.relative_state()
            rule = scripted_dog_fraction if self.params[0].dog_action == "continuous" else scripted_dog_discrete
            return rule(dtheta, self.env.params, torch_ops())
        return self.learners[side].act(obs, self.level[side], self.gen["explore"])

    def _step(self) -> list[tuple[int, int]]:
        """One step of every game, stored and learned from; returns ``(member, outcome)``
        for each episode that ended."""
        obs = self.obs
        actions = {side: self._act(side, obs) for side in SIDES}
        flat = {side: a.squeeze(-1) if a.dim() > 1 else a for side, a in actions.items()}
        reward, code = self.env.advance(flat["sheep"], flat["dog"])
        next_obs = self.env.observe()
        terminated = (code == int(Outcome.CAPTURED)) | (code == int(Outcome.ESCAPED))
        running = code == int(Outcome.RUNNING)
        for side, learner in self.learners.items():
            learner.store(obs, next_obs, actions[side], SIGN[side] * reward, terminated, mask=self.seated[side],
                          ended=~running)
        self.frames += 1
        ended = (~running).nonzero().squeeze(-1)
        # Read before the restart: it resets the env's outcome codes, which ``code`` shares.
        finished = [(self.slots[s], o) for s, o in zip(ended.tolist(), code[ended].tolist())] if ended.numel() else []
        if ended.numel():
            u = torch.rand((3, ended.numel()), generator=self.gen["env"], dtype=torch.float64, device=self.device)
            self.obs = next_obs.clone()
            self.obs[ended] = self.env.restart(ended, u)
        else:
            self.obs = next_obs
        for side, learner in self.learners.items():
            self._learn(side, learner)
        return finished

    def _learn(self, side: str, learner: StackedLearner) -> None:
        """The gradient steps owed to ``side``'s members that learn and are ready."""
        ready, rows = learner.ready(), self.learning[side]
        if torch.is_tensor(ready):
            if not bool(ready.all()):
                rows = ready if rows is None else rows & ready
        elif not ready:
            return
        if rows is not None and not bool(rows.any()):
            return
        n = self.credit[side].owed(1)
        for _ in range(n):
            self.losses[side].add(learner.update(self.gen["sample"], rows), rows)
        if n:
            counts = self.updates[side]
            for s in range(len(self.slots)) if rows is None else rows.nonzero().squeeze(-1).tolist():
                counts[self.slots[s]] += n

    # -- the run ------------------------------------------------------------------------------
    def _count(self, m: int, outcome: int) -> int:
        """Count member ``m``'s finished episode; returns its episodes before it."""
        p = self.progress[m]
        before = p.episodes
        p.record([outcome], 0)
        p.frames = self.frames
        for side in self.learners:
            if self.roles[side][m] == "learn":
                self.trained[side][m] += 1
        return before

    def _done(self, m: int) -> None:
        """Member ``m`` reached its budget: its final policies are kept and written."""
        self.progress[m].finished = True
        self.active[m] = False
        self.final[m] = {side: self._final_state(side, m) for side in self.learners}
        self._save_member(m)

    def _grade_finished(self, members: list[int]) -> None:
        """Grade the members that just finished, in the process's ordinary arithmetic; a
        member's time is its share of the loop's so far (the loop's clock is stopped)."""
        with ordinary_arithmetic():
            for m in members:
                self.progress[m].wall_seconds = self.wall_seconds / self.M
                self.graded[m] = self.grade_member(m)

    def train(self) -> None:
        """Step every member's game until each has finished its episodes, grading each as it finishes."""
        self._masks()
        if self.obs is None:
            n = len(self.slots)
            self.env.restart(torch.arange(n, device=self.device),
                             torch.rand((3, n), generator=self.gen["env"], dtype=torch.float64, device=self.device))
            self.obs = self.env.observe()
        total = sum(c.budget.train_episodes for c in self.cfgs)
        label = self.label() if self.M == 1 else f"{self.label()} population of {self.M}"
        bar = progress_bar(total, sum(p.episodes for p in self.progress), label, self.progress_bar)
        every = self.cfgs[0].budget.checkpoint_every
        start = time.perf_counter()
        with lean_arithmetic():
            try:
                while any(self.active):
                    ended = [(m, o) for m, o in self._step() if self.active[m]]
                    if not ended:
                        continue
                    lead_before = max(p.episodes for p in self.progress)
                    newly = []
                    for m, outcome in ended:
                        bar.update(1)
                        self._episode_ended(m, self._count(m, outcome))
                        if self.progress[m].episodes >= self.cfgs[m].budget.train_episodes:
                            self._done(m)
                            newly.append(m)
                    done = sum(not self.active[m] for m in self.slots)
                    if done and any(self.active) and done >= len(self.slots) / 4:
                        self._compact([s for s, m in enumerate(self.slots) if self.active[m]])
                    self._masks()
                    lead = max(p.episodes for p in self.progress)
                    if crossed(lead_before, lead, every) or not any(self.active):
                        self.wall_seconds += time.perf_counter() - start
                        start = time.perf_counter()
                        self._save_state()
                    if newly:  # after this step's state write, if any: a kill while the last one grades retrains nothing
                        self.wall_seconds += time.perf_counter() - start
                        self._grade_finished(newly)
                        start = time.perf_counter()
                    bar.set_postfix(**self._postfix(), refresh=False)
            finally:
                bar.close()
        self.wall_seconds += time.perf_counter() - start

    def label(self) -> str:
        return self.name

    def run(self) -> list[dict]:
        """Train (what is left; each member is graded as it finishes), and drop the loop's state;
        returns every member's results."""
        self.train()
        for m in range(self.M):
            if m not in self.graded:  # a loop resumed after its last member finished, before it was graded
                self.progress[m].wall_seconds = self.wall_seconds / self.M  # a member's share of the loop's time
                self.graded[m] = self.grade_member(m)
        results = [self.graded[m] for m in range(self.M)]
        if os.path.isfile(self.state_path):
            os.unlink(self.state_path)  # every member's checkpoints and results are written
        return results
