"""Self-play: a learning dog against a learning sheep, each with its own learner.

One :class:`SelfPlayRun` trains both groups of the TorchRL env of :mod:`.envs`
(either backend) with the learners of :mod:`.learners`: the dog with DQN on its
discrete actions or DDPG on its continuous ones, the sheep with DQN or DDPG, both
on the zero-sum rewards of the rules. Each side sits in a *seat* of the
collector's policy, and what acts in a seat is one of:

* ``learn``: the side's learner, exploring; it stores the frames it acted in
  and takes its gradient steps;
* ``frozen``: the side's current greedy policy; its learner is frozen
  (:meth:`GroupLearner.freeze`: no frames stored, no exploration annealed, no
  gradient step, so nothing of it changes);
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
``periodic_eval_episodes`` starts.
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.collectors import Collector

from .. import evaluation, grading
from ..policies import ScriptedDog
from ..provenance import provenance
from . import loop as training
from .run_base import (
    RESULTS, Progress, crossed, derive_seed, log_scalars, make_logger, prepare_run_dir, progress_bar, seed_everything,
)
from ..atomic import write_json
from .checkpoint import save_checkpoint, start_from_checkpoint
from .dog import CHECKPOINT_PREFIX, make_dog_policy
from .envs import make_env
from .learned import LEARNED_POLICIES
from .learners import make_learner
from .opponent_pool import OpponentPool, snapshot_module
from .selfplay_config import SIDES, resolve_selfplay_config
from .selfplay_plot import selfplay_curve

CHECKPOINTS = {"dog": "dog.pt", "sheep": "sheep.pt"}
CURVE = "selfplay_curve.png"
BEST_RESPONSE_DIR = "best_response"
OWNED = (*CHECKPOINTS.values(), RESULTS, CURVE, "logs", BEST_RESPONSE_DIR)  # what overwrite=true removes
ROLES = ("learn", "frozen", "past")


def other(side: str) -> str:
    return "sheep" if side == "dog" else "dog"


class Seat(TensorDictModuleBase):
    """One side's place in the collector's policy: whatever acts for its group now."""

    def __init__(self, side: str, actor):
        super().__init__()
        self.in_keys = [(side, "observation")]
        self.out_keys = [(side, "action")]
        self.actor = actor

    def forward(self, tensordict):
        return self.actor(tensordict)


class SelfPlayRun:
    """A configured self-play run; :meth:`run` trains and grades it."""

    def __init__(self, cfg):
        self.cfg, self.params = resolve_selfplay_config(cfg)
        self.plain_cfg = OmegaConf.to_container(self.cfg)
        torch.set_num_threads(self.cfg.num_threads)
        self.run_dir = os.path.abspath(self.cfg.run_dir)
        prepare_run_dir(self.run_dir, self.cfg.overwrite, False, marks=OWNED, owned=OWNED, resumable=False)
        seed_everything(self.cfg.seed)
        self.rng = np.random.default_rng(derive_seed(self.cfg.seed, "opponents"))
        env_cfg, sp = self.cfg.env, self.cfg.selfplay
        self.env = make_env(self.params, env_cfg.backend, env_cfg.num_envs, derive_seed(self.cfg.seed, "env"))
        models = {"dog": self.cfg.dog_model, "sheep": self.cfg.model}
        self.learners = {side: make_learner(models[side], side, self.env) for side in SIDES}
        for side in SIDES:
            init = sp[f"{side}_init"]
            if init is not None:
                start_from_checkpoint(self.learners[side], init, self.params)
        self.pools = {side: OpponentPool(side, sp.pool_size) for side in SIDES}
        self.seats = {side: Seat(side, self.learners[side].explore_policy) for side in SIDES}
        self.roles = {side: "learn" for side in SIDES}
        self.opponents = {side: None for side in SIDES}  # when the snapshot in a "past" seat was taken (episodes)
        self.trained_episodes = {side: 0 for side in SIDES}
        self.progress = Progress()
        self.logger = make_logger(self.cfg.logger.backend, self.run_dir)
        self.reference_dog = make_dog_policy(env_cfg.dog, self.params)
        self._reference_grades: dict[int, dict] = {}
        self.collector = Collector(self.env, TensorDictSequential(self.seats["sheep"], self.seats["dog"]),
                                   frames_per_batch=self.cfg.collector.frames_per_batch, total_frames=-1,
                                   track_traj_ids=False, auto_register_policy_transforms=False)
        self._draw_roles()

    # -- who plays --------------------------------------------------------------------------
    def _phase_learner(self) -> str:
        """The side that learns in the current alternating phase."""
        sp = self.cfg.selfplay
        phase = self.progress.episodes // sp.phase_episodes
        return sp.first if phase % 2 == 0 else other(sp.first)

    def _draw_roles(self) -> None:
        """Draw what acts in each seat (module docstring) and seat it."""
        sp = self.cfg.selfplay
        if sp.schedule == "alternating":
            learner = self._phase_learner()
            roles = {learner: "learn", other(learner): "frozen"}
        else:
            roles = {side: "learn" for side in SIDES}
        # The sides that could meet a past opponent: those learning whose opponent's pool is not empty.
        could = [side for side in SIDES if roles[side] == "learn" and len(self.pools[other(side)])]
        if could and self.rng.random() < sp.pool_probability:
            side = could[int(self.rng.integers(len(could)))]
            roles[other(side)] = "past"
        for side, role in roles.items():
            self._seat(side, role)

    def _seat(self, side: str, role: str) -> None:
        learner = self.learners[side]
        learner.freeze(role != "learn")
        self.opponents[side] = None
        if role == "learn":
            actor = learner.explore_policy
        elif role == "frozen":
            actor = learner.policy
        else:
            taken, state = self.pools[side].draw(self.rng)
            self.opponents[side] = taken
            actor = snapshot_module(side, state, self.params, self.env)
        self.seats[side].actor = actor
        self.roles[side] = role

    # -- one batch --------------------------------------------------------------------------
    def _learn_from(self, data) -> dict:
        finished = data["next", "done"].reshape(-1)
        episodes = int(finished.sum())
        self.progress.record(data["next", "sheep", "info", "outcome"].reshape(-1)[finished], data.numel())
        losses = {}
        for side in SIDES:
            learner = self.learners[side]
            if learner.frozen:
                continue
            learner.add(data)
            learner.exploration_step(episodes)
            self.trained_episodes[side] += episodes
            for name, value in (learner.learn(data.numel()) or {}).items():
                losses[f"{side}/{name}"] = value
        return losses

    def _after_batch(self, before: int, losses: dict) -> None:
        """Snapshots, opponent draws, gradings and log rows due after a batch
        that began at ``before`` episodes."""
        p, sp, budget = self.progress, self.cfg.selfplay, self.cfg.budget
        if crossed(before, p.episodes, sp.pool_every):
            for side in SIDES:
                self.pools[side].add(self.learners[side].policy_state(), p.episodes)
        new_phase = sp.schedule == "alternating" and crossed(before, p.episodes, sp.phase_episodes)
        if new_phase or crossed(before, p.episodes, sp.opponent_every):
            self._draw_roles()
        for name, value in losses.items():
            p.losses.setdefault(name, []).append(value)
        if crossed(before, p.episodes, budget.eval_every):
            row = self._grade_row(budget.periodic_eval_episodes)
            p.history["eval"].append(row)
            # The curve so far, at every periodic grading (the final one adds the final grades).
            selfplay_curve(os.path.join(self.run_dir, CURVE), p.history,
                           {"reference_dog": {"dog": self.cfg.env.dog, **self.reference_grade(budget.periodic_eval_episodes)},
                            "game_value": self.game_value(), "oracle_escape_rate": self.scripted_oracle()},
                           f"self-play at speed ratio {self.params.speed_ratio:g}, seed {self.cfg.seed} "
                           f"({p.episodes} episodes so far)")
            log_scalars(self.logger, {f"eval/{name}": row[name] for name in ("dog_best_response", "sheep_escape_rate")
                                      if row[name] is not None}, p.episodes)
        if crossed(before, p.episodes, budget.log_every):
            p.history["train"].append({"episodes": p.episodes, "escape_rate": p.recent_escape_rate,
                                       "roles": dict(self.roles), "past_opponents": dict(self.opponents)})
            scalars = {"train/escape_rate": p.recent_escape_rate, "train/frames": p.frames}
            for side in SIDES:
                scalars[f"train/{side}/exploration"] = self.learners[side].exploration_level
                scalars[f"train/{side}/updates"] = self.learners[side].updates
            scalars.update({f"train/{k}": sum(v) / len(v) for k, v in p.losses.items() if v})
            log_scalars(self.logger, scalars, p.episodes)
            p.losses = {}

    # -- policies, grades, checkpoints ------------------------------------------------------
    def greedy(self, side: str):
        """The side's current greedy policy, as a plain policy callable."""
        learner = self.learners[side]
        return LEARNED_POLICIES[side](learner.policy_network, learner.architecture(), self.params)

    def reference_grade(self, n_episodes: int) -> dict:
        """The reference dog (``env.dog``) graded like the learned one."""
        if n_episodes not in self._reference_grades:
            self._reference_grades[n_episodes] = grading.grade_dog(self.reference_dog, self.params, n_episodes,
                                                                   self.cfg.eval_seed)
        return self._reference_grades[n_episodes]

    def game_value(self) -> float | None:
        """The game's value: what the min-max dog (:func:`~dogsheep_marl.analysis.oracle.solve_best_dog`)
        concedes to a best-responding sheep, the floor of every dog's exploitability
        (``None`` where the cost guard refuses the solve). Solved once, cached on disk."""
        if not hasattr(self, "_game_value"):
            from ..analysis.oracle import solve_best_dog
            from ..errors import OracleTooLarge

            try:
                self._game_value = float(solve_best_dog(self.params).escape_probability())
            except OracleTooLarge:
                self._game_value = None
        return self._game_value

    def scripted_oracle(self) -> float:
        """The oracle's escape probability against the scripted dog (the sheep panel's ceiling line)."""
        from ..analysis.oracle import solve

        return float(solve(self.params).escape_probability())

    def _grade_row(self, n_episodes: int) -> dict:
        seed = self.cfg.eval_seed
        dog = grading.grade_dog(self.greedy("dog"), self.params, n_episodes, seed)
        sheep = evaluation.evaluate(self.greedy("sheep"), ScriptedDog(self.params), self.params, n_episodes, seed)
        return {"episodes": self.progress.episodes, "dog_best_response": grading.conceded(dog),
                "dog_against_named_sheep": dog["against_named_sheep"],
                **{f"sheep_{k}": sheep[k] for k in ("escape_rate", "ci_low", "ci_high")}}

    def checkpoint(self) -> None:
        """Write ``dog.pt`` and ``sheep.pt``, each a training checkpoint of one side."""
        for side in SIDES:
            learner = self.learners[side]
            save_checkpoint(os.path.join(self.run_dir, CHECKPOINTS[side]), {
                "group": side,
                "model": (self.cfg.dog_model if side == "dog" else self.cfg.model).name,
                "params": self.params.as_dict(),
                "config": self.plain_cfg,
                "policy": learner.policy_state(),
                "learner": learner.state_dict(),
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
                data = training.frames_within_budget(training.TrainingRun._time_major(data),
                                                     budget.train_episodes - p.episodes)
                before = p.episodes
                losses = self._learn_from(data)
                self._after_batch(before, losses)
                done = p.episodes >= budget.train_episodes
                p.wall_seconds += time.perf_counter() - start
                start = time.perf_counter()
                if done or crossed(before, p.episodes, budget.checkpoint_every):
                    p.finished = done
                    self.checkpoint()
                bar.update(p.episodes - before)
                bar.set_postfix(escape=f"{p.recent_escape_rate:.2f}", dog=self.roles["dog"],
                                sheep=self.roles["sheep"], refresh=False)
                if done:
                    break
        finally:
            bar.close()
            self.collector.shutdown()

    def _trained_best_response(self) -> dict:
        """A sheep of the run's sheep model trained afresh against the frozen final
        dog (``dog.pt``) by the scripted-dog training: the best response to a dog
        that reads more than ``(rs, Δθ)``, bounded from below."""
        cfg = self.plain_cfg
        budget = dict(cfg["budget"], train_episodes=cfg["selfplay"]["best_response_episodes"], eval_every=0,
                      checkpoint_every=0)
        run = {
            **{k: cfg[k] for k in ("seed", "eval_seed", "num_threads", "model", "collector")},
            "run_dir": os.path.join(self.run_dir, BEST_RESPONSE_DIR), "resume": False, "overwrite": True,
            "env": dict(cfg["env"], dog=CHECKPOINT_PREFIX + os.path.join(self.run_dir, CHECKPOINTS["dog"])),
            "budget": budget, "logger": {"backend": "none", "progress_bar": cfg["logger"]["progress_bar"]},
        }
        trained = training.TrainingRun(run).run()
        ev = trained["grade"]
        return {"method": f"trained {cfg['model']['algorithm']} sheep ({budget['train_episodes']} episodes)",
                "escape_rate": ev["escape_rate"], "ci_low": ev["escape_ci_low"], "ci_high": ev["escape_ci_high"],
                "run_dir": BEST_RESPONSE_DIR}

    def grade(self) -> dict:
        """Grade the final greedy dog and sheep beside the reference dog; write
        ``results.json`` and the curve."""
        start = time.perf_counter()
        p, cfg, n, seed = self.progress, self.cfg, self.cfg.budget.eval_episodes, self.cfg.eval_seed
        dog = grading.grade_dog(self.greedy("dog"), self.params, n, seed)
        if dog["best_response"] is None:
            dog["best_response"] = self._trained_best_response()
        sheep = grading.grade(self.greedy("sheep"), self.params, None, n, seed,
                              resolution_error=cfg.budget.resolution_error)
        reference = self.reference_grade(n)
        results = {
            "kind": "selfplay",
            "speed_ratio": self.params.speed_ratio,
            "seed": cfg.seed,
            "schedule": cfg.selfplay.schedule,
            "train_episodes": p.episodes,
            "train_frames": p.frames,
            "train_escape_rate": p.escapes / p.episodes if p.episodes else None,
            "wall_seconds": p.wall_seconds + time.perf_counter() - start,
            "train_wall_seconds": p.wall_seconds,
            "dog": {"model": cfg.dog_model.name, "algorithm": cfg.dog_model.algorithm,
                    "observation": cfg.dog_model.observation, "updates": self.learners["dog"].updates,
                    "trained_episodes": self.trained_episodes["dog"],
                    "checkpoint": CHECKPOINTS["dog"], **dog},
            "sheep": {"model": cfg.model.name, "algorithm": cfg.model.algorithm, "updates": self.learners["sheep"].updates,
                      "trained_episodes": self.trained_episodes["sheep"],
                      "checkpoint": CHECKPOINTS["sheep"], "grade": sheep},
            "reference_dog": {"dog": cfg.env.dog, **reference},
            "targets": grading.selfplay_targets(dog, reference, sheep),
            "game_value": self.game_value(),
            "learning_curve": p.history,
            "params": self.params.as_dict(),
            "config": self.plain_cfg,
            "provenance": provenance(),
        }
        selfplay_curve(os.path.join(self.run_dir, CURVE), p.history, results,
                       f"self-play at speed ratio {self.params.speed_ratio:g}, seed {cfg.seed}")
        write_json(os.path.join(self.run_dir, RESULTS), results)
        return results

    def run(self) -> dict:
        self.train()
        return self.grade()


def train(cfg) -> dict:
    """Run the self-play a config describes and return its results (also
    written to ``results.json`` in the run directory)."""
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
    if tg["dog_extra_escapes"] is not None:
        lines.append(f"  dog concedes {100 * tg['dog_extra_escapes']:+.1f} points vs the reference "
                     f"(target <= {100 * tg['dog_target']:.0f}: {'met' if tg['dog_target_met'] else 'not met'})")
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
