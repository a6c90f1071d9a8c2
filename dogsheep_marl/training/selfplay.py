"""Self-play: a learning dog against a learning sheep, each with its own learner.

Both self-play trainers give each side a learner of the learning core
(:class:`~.learner.StackedLearner`): :class:`SelfPlayPopulation` (the default,
``trainer=population``) steps the batched env itself, :class:`SelfPlayRun`
(``trainer=collector``) has TorchRL's ``Collector`` drive one-member learners over
the TorchRL env of :mod:`.envs` (either backend; :mod:`.selfplay_collector`). Both
take the seats' roles, the sides' seeds and the sheep's selection from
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

from .. import runlock
from ..atomic import atomic_write
from ..envs.batched import STATE_ATTRIBUTES, BatchedDogSheepEnv
from ..errors import ConfigError
from ..rules import Outcome
from ..runfiles import POPULATION_STATE
from .checkpoint import read_state, save_checkpoint
from .config import trainer_of
from .learned import LEARNED_POLICIES, LearnedSheep
from .learner import StackedLearner
from .population import lean_arithmetic
from .run_base import Progress, crossed, derive_seed, log_scalars, make_logger, prepare_run_dir, progress_bar, restore_logger
from .selfplay_collector import SelfPlayRun
from .selfplay_config import SIDES, resolve_selfplay_config, selfplay_compatible
from .selfplay_grading import CHECKPOINTS, EVAL_SCALARS, OWNED, curve_so_far, grade_row, grade_selfplay, summary
from .selfplay_roles import SheepSelection, draw_roles, side_seed

__all__ = ["SelfPlayPopulation", "SelfPlayRun", "SheepSelection", "main", "summary", "train"]
SELFPLAY_STATE_FORMAT = "dogsheep-marl/selfplay-population-state/1"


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
        selfplay_compatible(self.cfgs)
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
