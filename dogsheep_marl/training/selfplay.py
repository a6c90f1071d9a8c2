"""Self-play: a learning dog against a learning sheep, each with its own learner.

Both self-play trainers give each side a learner of the learning core
(:class:`~.learner.StackedLearner`): :class:`SelfPlayPopulation` (the default,
``trainer=population``) steps the batched env itself, :class:`SelfPlayRun`
(``trainer=collector``) has TorchRL's ``Collector`` drive one-member learners over
the TorchRL env of :mod:`.envs` (either backend; :mod:`.selfplay_collector`). Both
take the seats' roles, the sides' seeds and the sides' selections from
:mod:`.selfplay_roles` and grade through :mod:`.selfplay_grading`. The dog learns with DQN on its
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

Either side may start from a checkpoint (``selfplay.dog_init``,
``selfplay.sheep_init``): the networks of, say, a sheep trained by
``train/dqn.py`` against the scripted dog. The run writes ``dog.pt`` and
``sheep.pt`` (training checkpoints, loadable by :func:`.checkpoint.load_policy`,
as ``env.dog=checkpoint:PATH`` of the scripted-dog training and as its ``init``),
``results.json`` and ``selfplay_curve.png`` (:mod:`dogsheep_marl.grading`). Every
``eval_every`` episodes both greedy policies are graded on
``periodic_eval_episodes`` starts, both sides' exploitability and their sum,
NashConv (:mod:`.selfplay_exploitability`), among the grades, and the run ends
with the sheep and the dog that :class:`SheepSelection` and
:class:`~.selfplay_roles.DogSelection` name (``selfplay.sheep_selection``,
``selfplay.dog_selection``).
:mod:`.selfplay_crossplay` plays finished runs' dogs against each other's sheep.
"""


from __future__ import annotations

import json
import os
from types import SimpleNamespace

import numpy as np
import torch
from omegaconf import OmegaConf

from .checkpoint import save_checkpoint
from .config import trainer_of
from .learned import LEARNED_POLICIES
from .learner import StackedLearner, action_size
from .population import finished_member, train_members
from .run_base import crossed, derive_seed
from .run_loop import RunLoop
from .selfplay_collector import SelfPlayRun
from .selfplay_config import SIDES, resolve_selfplay_config, selfplay_compatible
from .selfplay_grading import CHECKPOINTS, OWNED, grade_selfplay, selfplay_schedule, summary
from .selfplay_roles import SheepSelection, draw_roles, selections, side_seed

__all__ = ["SelfPlayPopulation", "SelfPlayRun", "SheepSelection", "main", "summary", "train", "train_population"]
SELFPLAY_STATE_FORMAT = "dogsheep-marl/selfplay-population-state/3"  # 2: the one run loop (run_loop.py); 3: both sides chosen


class SelfPlayPopulation(RunLoop):
    """Self-play runs trained together on the run loop (:mod:`.run_loop`, ``trainer:
    population``, the default): each member is one self-play run (its seed, its game, its
    budget), both of its sides learners of the learning core, stacked over members.

    The loop's step (act, step, store, update) with this schedule:

    * **act**: each side acts by its seat's role (module docstring): ``learn``, its
      learner exploring; ``frozen``, its greedy policy; ``past``, the greedy policy of
      the snapshot drawn from its pool;
    * **store, update**: only a side that learns stores its frames and takes gradient
      steps; the other changes in nothing (no gradient, no Adam step, no target update,
      no annealing);
    * at a member's episode ends: snapshots join the pools every ``pool_every``
      episodes, the roles are drawn again every ``opponent_every`` episodes and at each
      alternating phase, every ``eval_every`` episodes both greedy policies are graded
      (and the curve rewritten), every ``checkpoint_every`` episodes and at the end
      ``dog.pt`` and ``sheep.pt`` are written;
    * at the end each member is graded (:func:`.selfplay_grading.grade_selfplay`).

    The results, checkpoints and curve are the collector trainer's (:class:`SelfPlayRun`,
    ``trainer=collector``); starting from checkpoints (``selfplay.*_init``) is the
    collector trainer's. A killed population resumes exactly (``resume=true``;
    ``tests/test_faults.py``), as every run of the loop does.
    """

    STATE_FORMAT = SELFPLAY_STATE_FORMAT
    MARKS = OWNED = OWNED
    name = "self-play population"

    def __init__(self, cfgs, device="cpu", progress_bar: bool | None = None, state_dir: str | None = None):
        resolved = [resolve_selfplay_config(c) for c in cfgs]
        if resolved:
            selfplay_compatible([r[0] for r in resolved])
        cfgs, params = [r[0] for r in resolved], [r[1] for r in resolved]
        self.rngs = [np.random.default_rng(derive_seed(c.seed, "opponents")) for c in cfgs]
        self.pools = {side: [[] for _ in cfgs] for side in SIDES}  # (episodes, policy row)
        self.opponents = {side: [None] * len(cfgs) for side in SIDES}  # when a past seat's snapshot was taken
        self.past = {side: None for side in SIDES}  # a policy network holding each slot's past snapshot
        shared: dict = {}  # the reference dog's grades, one cache per game: members of one game share it
        self.reference_grades = [shared.setdefault((p, c.env.dog, c.eval_seed), {}) for p, c in zip(params, cfgs)]
        self.selections = [selections(c.selfplay, c.budget, c.eval_seed) for c in cfgs]
        super().__init__(cfgs, params, state_dir=state_dir, device=device, progress_bar=progress_bar)

    def _learners(self) -> dict[str, StackedLearner]:
        spec, first = self.env.full_action_spec_unbatched, self.cfgs[0]
        learners = {}
        for side, model in (("dog", first.dog_model), ("sheep", first.model)):
            c = SimpleNamespace(**OmegaConf.to_container(model))
            n_actions = action_size(c.algorithm, spec[side, "action"].space)
            learners[side] = StackedLearner(c, n_actions, [side_seed(cfg.seed, side) for cfg in self.cfgs], self.device,
                                            uneven=True)
        return learners

    def label(self) -> str:
        return "selfplay"

    def _postfix(self) -> dict:
        if self.M > 1:
            return super()._postfix()
        return {"escape": f"{self.progress[0].recent_escape_rate:.2f}", "dog": self.roles["dog"][0],
                "sheep": self.roles["sheep"][0]}

    def _extra_state(self) -> dict:
        return {"pools": {side: [[[episodes, row.clone()] for episodes, row in pool] for pool in pools]
                          for side, pools in self.pools.items()},
                "opponents": self.opponents,
                "rngs": [json.dumps(rng.bit_generator.state) for rng in self.rngs],  # 128-bit integers, as text
                "selections": [{side: sel.best for side, sel in chosen.items()} for chosen in self.selections]}

    def _restore_extra(self, saved: dict) -> None:
        self.pools = {side: [[(int(e), row) for e, row in pool] for pool in pools] for side, pools in saved["pools"].items()}
        self.opponents = saved["opponents"]
        for rng, state in zip(self.rngs, saved["rngs"]):
            rng.bit_generator.state = json.loads(state)
        for chosen, best in zip(self.selections, saved["selections"]):
            for side, sel in chosen.items():
                sel.best = best[side]

    # -- who plays ----------------------------------------------------------------------------
    def _started(self) -> None:
        for m in range(self.M):
            self._draw_roles(m)

    def _draw_roles(self, m: int) -> None:
        """Draw what acts in member ``m``'s seats (:func:`.selfplay_roles.draw_roles`)."""
        rng = self.rngs[m]
        roles = draw_roles(self.cfgs[m].selfplay, self.progress[m].episodes,
                           {side: len(self.pools[side][m]) > 0 for side in SIDES}, rng)
        for side, role in roles.items():
            self.roles[side][m] = role
            self.opponents[side][m] = None
            if role == "past":
                pool = self.pools[side][m]
                self.opponents[side][m], _ = pool[int(rng.integers(len(pool)))]

    def _roles_changed(self) -> None:
        """The policy network holding each slot's past snapshot, where a seat plays one."""
        for side, learner in self.learners.items():
            past = [self.roles[side][m] == "past" for m in self.slots]
            self.past[side] = None
            if any(past):
                rows = [dict(self.pools[side][m])[self.opponents[side][m]] if p else learner.net.flat[s]
                        for s, (m, p) in enumerate(zip(self.slots, past))]
                self.past[side] = (learner.net.with_rows(torch.stack(rows).to(self.device)),
                                   torch.tensor(past, device=self.device))

    def _act(self, side: str, obs: torch.Tensor) -> torch.Tensor:
        action = super()._act(side, obs)
        if self.past[side] is not None:
            net, rows = self.past[side]
            past = self.learners[side].greedy(obs, net)
            action = torch.where(rows if action.dim() == 1 else rows[:, None], past, action)
        return action

    # -- a member's schedule ------------------------------------------------------------------
    def greedy(self, side: str, m: int):
        """Member ``m``'s greedy policy of ``side`` (its final one once done), as a plain policy callable."""
        return LEARNED_POLICIES[side].from_state(self.policy_state(side, m), self.params[m])

    def _final_state(self, side: str, m: int) -> dict:
        """The policy of ``side`` its selection (:mod:`.selfplay_roles`) chose."""
        return self.selections[m][side].final(self.policy_state(side, m))

    def _save_member(self, m: int) -> None:
        cfg = self.cfgs[m]
        for side in SIDES:
            save_checkpoint(os.path.join(self.run_dirs[m], CHECKPOINTS[side]), {
                "group": side,
                "model": (cfg.dog_model if side == "dog" else cfg.model).name,
                "params": self.params[m].as_dict(),
                "config": self.plain[m],
                "policy": self.policy_state(side, m),
                "progress": self.progress[m].state_dict(),
                "trainer": "population",
            })

    def _episode_ended(self, m: int, before: int) -> None:
        """Member ``m``'s schedule after an episode (class docstring)."""
        p, cfg = self.progress[m], self.cfgs[m]
        sp, budget = cfg.selfplay, cfg.budget
        if crossed(before, p.episodes, sp.pool_every) and sp.pool_size > 0:
            for side in SIDES:
                pool = self.pools[side][m]
                pool.append((p.episodes, self.learners[side].net.flat[self.slot(m)].clone()))
                del pool[: max(0, len(pool) - sp.pool_size)]
        new_phase = sp.schedule == "alternating" and crossed(before, p.episodes, sp.phase_episodes)
        # A past opponent the pool has just dropped leaves its seat: the opponents are drawn again.
        dropped = any(self.opponents[s][m] is not None and self.opponents[s][m] not in dict(self.pools[s][m]) for s in SIDES)
        if new_phase or dropped or crossed(before, p.episodes, sp.opponent_every):
            self._draw_roles(m)
        seats = {"roles": {s: self.roles[s][m] for s in SIDES}, "past_opponents": {s: self.opponents[s][m] for s in SIDES}}
        slot = self.slot(m)

        def scalars():
            out = {}
            for side in SIDES:
                out[f"train/{side}/exploration"] = float(self.level[side][slot])
                out[f"train/{side}/updates"] = self.updates[side][m]
                out.update({f"train/{side}/{k}": v for k, v in self.losses[side].take(slot).items()})
            return out

        selfplay_schedule(p, cfg, before, self.run_dirs[m], self.params[m], lambda side: self.greedy(side, m),
                          self.selections[m], self.reference_grades[m], self.loggers[m], seats, scalars)
        if p.episodes < budget.train_episodes and crossed(before, p.episodes, budget.checkpoint_every):
            self._save_member(m)

    def grade_member(self, m: int) -> dict:
        """Grade member ``m`` (:func:`.selfplay_grading.grade_selfplay`) and write its results."""
        stats = {side: {"updates": self.updates[side][m], "trained_episodes": self.trained[side][m]} for side in SIDES}
        greedy = {side: self.greedy(side, m) for side in SIDES}
        return grade_selfplay(self.run_dirs[m], self.cfgs[m], self.plain[m], self.params[m], greedy, self.progress[m],
                              stats, self.reference_grades[m], self.selections[m], trainer="population",
                              population={"members": self.M, "wall_seconds": self.wall_seconds})


def train_population(cfgs, state_dir: str, device="cpu", progress_bar: bool = False) -> list[dict]:
    """Train self-play runs as one :class:`SelfPlayPopulation` whose state lives in ``state_dir``
    (``train/population.py``'s ``kind: selfplay``), and return every member's results, in order.
    A member already finished with the same config and the same self-play and grading code (its
    ``results.json``, :func:`.population.finished_member`) is not trained again; a killed
    population (its state file in ``state_dir``) resumes with the members it had
    (:func:`.population.train_members`)."""
    return train_members(cfgs, [resolve_selfplay_config(c)[0] for c in cfgs], state_dir,
                         lambda cfg: finished_member(cfg, trained_by="selfplay"),
                         lambda members: SelfPlayPopulation(members, device, progress_bar, state_dir=state_dir))


def train(cfg) -> dict:
    """Run the self-play a config describes and return its results (also
    written to ``results.json`` in the run directory): a one-member
    :class:`SelfPlayPopulation` (``trainer=population``, the default) or a
    :class:`SelfPlayRun` (``trainer=collector``)."""
    if trainer_of(cfg) == "population":
        return SelfPlayPopulation([cfg]).run()[0]
    return SelfPlayRun(cfg).run()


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
