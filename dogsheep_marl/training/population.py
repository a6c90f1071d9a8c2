"""Population training: many independent runs of one algorithm, trained together.

A *population* is a list of runs (its *members*) that share an algorithm, an
action set and a network shape: seeds × speed ratios × model variants (DQN and
DQN-T, say). Each member is a whole run, as a standalone one is: its own
networks (initialised from its own seed), Adam state, replay memory,
exploration schedule, game parameters and episode budget. It writes its own
``checkpoint.pt``, ``results.json`` and ``learning_curve.png`` in its own run
directory, in the format of :mod:`.loop`, so the report reads it unchanged. A
one-member population is what ``train/dqn.py`` and ``train/ddpg.py`` run.

Only the arithmetic is shared. The members' learner is the learning core's
:class:`~.learner.StackedLearner`: their weights are stacked (a leading member
dimension, :class:`~.networks.StackedMLP`), so one batched matrix product acts for
every member, autograd computes all their gradients at once from the sum of their
losses, and the clip (per member), ``torch.optim.Adam`` (per member) and the soft
target updates act on each member's row alone, so each member's update is its
standalone update (``tests/test_learning_core.py``). Their games are one
:class:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv` with per-game parameters,
one game per member (the paper trains on one game at a time). The random draws
(starts, exploration, replay sampling) come from the population's streams: a
member's statistics do not depend on its population, its exact trajectory does.

The loop that steps them is :mod:`.run_loop`'s, the one every batched trainer runs
(self-play's too, :mod:`.selfplay`); this module gives it the sheep's schedule
(:meth:`Population._episode_ended`): every ``eval_every`` episodes of a member its greedy
policy is evaluated (the canonical protocol, on validation starts: never the final
grade's); with ``budget.select_best`` the best evaluated policy so far is kept, and it is
the member's final policy (model selection on the validation starts, as SB3's
``EvalCallback`` keeps its best model); every ``log_every`` episodes a log row (the
losses' means since the last one); at the end, every member is graded
(:func:`dogsheep_marl.grading.grade`).

Why the batched env and not TorchRL's collector here (measured on this project's
2-core machine with one thread; ``docs/population.md``): TorchRL's ``Collector``
costs about 1.1 ms per step of the batched env and the env's own ``step`` 0.6 ms,
against about 0.1 ms for :meth:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv.advance`.
The collector remains a driver of the same learner (:mod:`.loop`, :mod:`.collector`,
``trainer=collector``), for the PettingZoo backend and any dog.
"""

from __future__ import annotations

import os
import time
from types import SimpleNamespace

import torch
from omegaconf import OmegaConf

from .. import grading
from ..errors import ConfigError
from ..policies import ScriptedDog
from ..runfiles import POPULATION_STATE
from .checkpoint import save_checkpoint
from .config import population_learner, resolve_config
from .learned import LearnedSheep
from .learner import StackedLearner, action_size
from .loop import regrade
from .run_base import CHECKPOINT, OWNED, RESULTS, finished_results, selection_record, sheep_schedule, write_sheep_results
from .run_loop import RunLoop

GROUP = "sheep"
STATE_FILE = POPULATION_STATE
STATE_FORMAT = "dogsheep-marl/population-state/4"  # 4: the one run loop (run_loop.py)
# What every member of a population must share, beside the algorithm: the model
# keys (but its name) and the env keys that fix the action set and the shapes.
SHARED_ENV_KEYS = ("sheep_action", "dog_action", "n_deflections", "sheep_spawn", "dog", "num_envs")


def compatible(cfgs) -> None:
    """Refuse members that cannot share a population, naming the key that differs."""
    first = cfgs[0]
    shared = population_learner(first.model)
    for cfg in cfgs[1:]:
        mine = population_learner(cfg.model)
        for key in sorted(set(shared) | set(mine)):
            if shared.get(key) != mine.get(key):
                raise ConfigError(f"invalid population: model.{key} differs between members "
                                  f"({shared.get(key)!r} in {first.run_dir}, {mine.get(key)!r} in {cfg.run_dir}); "
                                  "a population shares its algorithm and hyper-parameters")
        for key in SHARED_ENV_KEYS:
            if first.env[key] != cfg.env[key]:
                raise ConfigError(f"invalid population: env.{key} differs between members "
                                  f"({first.env[key]!r}, {cfg.env[key]!r}); a population shares its action set")
        for key in ("eval_every", "periodic_eval_episodes", "checkpoint_every", "log_every"):
            if first.budget[key] != cfg.budget[key]:
                raise ConfigError(f"invalid population: budget.{key} differs between members")
    for cfg in cfgs:
        if cfg.get("init") is not None:
            raise ConfigError(f"invalid config init={cfg.init!r}: starting from a checkpoint's networks is the "
                              "collector trainer's (add trainer=collector); population members start afresh")
    dirs = [os.path.abspath(c.run_dir) for c in cfgs]
    if len(set(dirs)) != len(dirs):
        raise ConfigError("invalid population: two members share a run_dir")
    if first.env.dog != "scripted":
        raise ConfigError(f"invalid config env.dog={first.env.dog!r}: population training trains against the "
                          "scripted dog (eq. 11); use trainer=collector for another dog")
    if first.env.num_envs != 1:
        raise ConfigError(f"invalid config env.num_envs={first.env.num_envs!r}: a population member plays one game "
                          "at a time (the paper's way); use trainer=collector for more")


class Population(RunLoop):
    """A population of sheep runs against eq. 11 (module docstring); :meth:`run` trains and grades it.

    ``cfgs``: the members' run configs (each as ``train/dqn.py`` or
    ``train/ddpg.py`` would resolve it); ``state_dir``: where the population's
    state (``population.pt``) is kept while it trains (default: the first
    member's run directory); ``seed``: the population's random streams
    (default: the first member's seed); ``device``: where everything runs.
    """

    STATE_FORMAT = STATE_FORMAT
    MARKS, OWNED = (CHECKPOINT,), OWNED

    def __init__(self, cfgs, state_dir: str | None = None, seed: int | None = None, device="cpu",
                 progress_bar: bool | None = None):
        resolved = [resolve_config(c) for c in cfgs]
        if resolved:
            compatible([r[0] for r in resolved])
        self.best: dict[int, dict] = {}  # budget.select_best: each member's best evaluated policy so far
        super().__init__([r[0] for r in resolved], [r[1] for r in resolved], state_dir, seed, device, progress_bar)

    def _learners(self) -> dict[str, StackedLearner]:
        model = SimpleNamespace(**OmegaConf.to_container(self.cfgs[0].model))  # plain attributes: read per update
        n_actions = action_size(model.algorithm, self.env.full_action_spec_unbatched["sheep", "action"].space)
        return {"sheep": StackedLearner(model, n_actions, [cfg.seed for cfg in self.cfgs], self.device)}

    @property
    def sheep(self) -> StackedLearner:
        return self.learners["sheep"]

    def label(self) -> str:
        return self.cfgs[0].model.name if self.M == 1 else self.cfgs[0].model.algorithm

    def _postfix(self) -> dict:
        return self.progress[0].postfix() if self.M == 1 else super()._postfix()

    def _extra_state(self) -> dict:
        return {"best": {str(m): b for m, b in self.best.items()}}

    def _restore_extra(self, saved: dict) -> None:
        self.best = {int(m): {**b, "state_dict": {k: v.cpu() for k, v in b["state_dict"].items()}}
                     for m, b in saved["best"].items()}

    # -- one member ---------------------------------------------------------------------------
    def member_policy(self, m: int) -> LearnedSheep:
        """Member ``m``'s greedy policy (:meth:`.run_loop.RunLoop.policy_state`) as a plain policy."""
        return LearnedSheep.from_state(self.policy_state("sheep", m), self.params[m])

    def _final_state(self, side: str, m: int) -> dict:
        """Member ``m``'s final policy once it has finished: its last one, or with
        ``budget.select_best`` its best evaluated one."""
        if m in self.best:
            return {"architecture": self.sheep.architecture, "state_dict": self.best[m]["state_dict"]}
        return self.policy_state(side, m)

    def selected(self, m: int) -> dict | None:
        """With ``budget.select_best``, which evaluation member ``m``'s final policy is:
        ``{"episodes", "validation_escape_rate", "validation_episodes"}``."""
        return selection_record(self.best.get(m), self.cfgs[m].budget)

    def _save_member(self, m: int) -> None:
        """Member ``m``'s checkpoint: its policy, game, config and progress (a finished run's)."""
        save_checkpoint(os.path.join(self.run_dirs[m], CHECKPOINT), {
            "group": GROUP,
            "model": self.cfgs[m].model.name,
            "params": self.params[m].as_dict(),
            "config": self.plain[m],
            "policy": self.policy_state("sheep", m),
            "progress": self.progress[m].state_dict(),
            "trainer": "population",
        })

    def _episode_ended(self, m: int, before: int) -> None:
        """Member ``m``'s schedule after an episode (:func:`.run_base.sheep_schedule`)."""
        p, cfg, s = self.progress[m], self.cfgs[m], self.slot(m)
        p.updates = self.updates["sheep"][m]
        scalars = lambda: {"train/frames": p.frames, "train/updates": p.updates,  # noqa: E731
                           "train/exploration": float(self.level["sheep"][s]),
                           **{f"train/{k}": v for k, v in self.losses["sheep"].take(s).items()}}
        best = sheep_schedule(p, cfg.budget, before, lambda: self.member_policy(m), ScriptedDog(self.params[m]),
                              self.params[m], cfg.eval_seed, self.loggers[m], self.best.get(m), scalars)
        if best is not None:
            self.best[m] = best

    def grade_member(self, m: int) -> dict:
        """Grade member ``m``'s final policy and write its results, as :meth:`.loop.TrainingRun.grade` does."""
        start = time.perf_counter()
        cfg, params, p = self.cfgs[m], self.params[m], self.progress[m]
        graded = grading.grade(self.member_policy(m), params, None, cfg.budget.eval_episodes, cfg.eval_seed,
                               resolution_error=cfg.budget.resolution_error)
        return write_sheep_results(
            self.run_dirs[m], cfg, self.plain[m], params, p, graded, self.loggers[m], start,
            population={"members": self.M, "wall_seconds": self.wall_seconds, "frames": self.frames},
            selected=self.selected(m),
            checkpoint_sha256=_sha256(os.path.join(self.run_dirs[m], CHECKPOINT)))


def train_population(cfgs, state_dir: str, device="cpu", progress_bar: bool = False) -> list[dict]:
    """Train the members of ``cfgs`` (run configs) as one population whose state
    lives in ``state_dir``, and return every member's results, in order.

    As :func:`.loop.train` does for one run: a member already finished with the
    same config and training code (its ``results.json``) is not trained again,
    only re-graded if its grade is of other grading code; the others form the
    population. A killed population (its ``population.pt`` in ``state_dir``)
    resumes with the members it had."""
    resolved = [resolve_config(c)[0] for c in cfgs]
    return train_members(resolved, resolved, state_dir, lambda cfg: finished_member(cfg, regrade),
                         lambda members: Population(members, state_dir=state_dir, device=device,
                                                    progress_bar=progress_bar))


def finished_member(cfg, regrade=None, trained_by: str = "training") -> dict | None:
    """The results of the run a resolved config describes, if it finished with this config
    (its ``results.json``, :func:`.run_base.finished_results`) and this training code (the
    code group ``trained_by``, :mod:`dogsheep_marl.provenance`: self-play's is ``selfplay``); one
    graded by other grading code is graded again by ``regrade(cfg, results)`` (a sheep's
    checkpoint, :func:`.loop.regrade`), or trained again where there is none (self-play).
    ``None``: the run is to be trained (again). Each case prints a line saying which."""
    from ..provenance import code_hash

    done = None if cfg.overwrite else finished_results(cfg)
    if done is None:
        return None
    hashes = done.get("provenance", {}).get("code_hash", {})
    if hashes.get(trained_by) != code_hash(trained_by):
        print(f"{cfg.run_dir}: finished, but by other training code; training it again", flush=True)
        return None
    if hashes.get("grade") == code_hash("grade"):
        print(f"{cfg.run_dir}: already finished with this config and code (results.json); skipping it "
              "(overwrite=true trains it again)", flush=True)
        return done
    if regrade is None:
        print(f"{cfg.run_dir}: finished, graded by other grading code; training it again", flush=True)
        return None
    print(f"{cfg.run_dir}: finished, graded by other grading code; grading its checkpoint again", flush=True)
    return regrade(cfg, done)


def train_members(cfgs, resolved, state_dir: str, finished, population) -> list[dict]:
    """What every population trainer does with its members (this module's, and
    self-play's): each member's results, in order. Unless a killed population
    resumes (its ``population.pt`` in ``state_dir``: with the members it had),
    ``finished(resolved_cfg)`` gives a member's results or ``None``; the members
    without them are trained by ``population(their cfgs).run()``, a stale
    ``results.json`` (other code or config) trained over."""
    resuming = os.path.isfile(os.path.join(os.path.abspath(state_dir), STATE_FILE))
    results = [None if resuming else finished(cfg) for cfg in resolved]
    todo = [i for i, r in enumerate(results) if r is None]
    if todo:
        members = [cfgs[i] if resuming or not os.path.isfile(os.path.join(resolved[i].run_dir, RESULTS))
                   else OmegaConf.merge(cfgs[i], {"overwrite": True, "resume": False}) for i in todo]
        for i, r in zip(todo, population(members).run()):
            results[i] = r
    return results


def _sha256(path: str) -> str:
    import hashlib

    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def read_spec(path: str) -> list[dict]:
    """The populations of a spec file (``train/population.py``), checked."""
    import json

    try:
        with open(path) as fh:
            spec = json.load(fh)
    except (OSError, ValueError) as err:
        raise ConfigError(f"invalid config spec={path!r}: cannot read it as JSON ({err})") from None
    pops = spec.get("populations") if isinstance(spec, dict) else None
    if not isinstance(pops, list) or not pops:
        raise ConfigError(f"invalid config spec={path!r}: must hold a non-empty list 'populations'")
    for i, pop in enumerate(pops):
        if not isinstance(pop, dict) or set(pop) - {"kind", "recipe"} != {"name", "state_dir", "members"} \
                or not pop["members"] or pop.get("kind", "population") not in ("population", "imitation", "selfplay"):
            raise ConfigError(f"invalid config spec={path!r}: population {i} must have exactly 'name', "
                              "'state_dir' and a non-empty list 'members' (and optionally 'kind': population, "
                              "imitation or selfplay, and an imitation row's 'recipe', its config's name)")
    return pops


def main(cfg) -> list[dict]:
    """What ``train/population.py`` runs: every population of the spec, one after
    another, each member's grade printed; bad input is a one-line error."""
    from ..errors import USER_ERRORS
    from .loop import summary

    torch.set_num_threads(int(cfg.num_threads))
    results = []
    try:
        for pop in read_spec(str(cfg.spec)):
            print(f"population {pop['name']}: {len(pop['members'])} member(s)", flush=True)
            start = time.perf_counter()
            if pop.get("kind") == "imitation":  # imitation runs of the oracle (not RL), one after another
                from .imitation import train_or_skip

                results.extend(train_or_skip(member) for member in pop["members"])
                print(f"population {pop['name']} took {time.perf_counter() - start:.0f} s", flush=True)
                continue
            if pop.get("kind") == "selfplay":  # self-play runs, both sides learning (training/selfplay.py)
                from .selfplay import summary as selfplay_summary
                from .selfplay import train_population as train_selfplay

                done = train_selfplay(pop["members"], pop["state_dir"], device=str(cfg.device),
                                      progress_bar=bool(cfg.progress_bar))
                print(f"population {pop['name']} took {time.perf_counter() - start:.0f} s", flush=True)
                for r in done:
                    print(selfplay_summary(r).splitlines()[-1], flush=True)
                results.extend(done)
                continue
            done = train_population(pop["members"], pop["state_dir"], device=str(cfg.device),
                                    progress_bar=bool(cfg.progress_bar))
            print(f"population {pop['name']} took {time.perf_counter() - start:.0f} s", flush=True)
            for r in done:
                print(summary(r).splitlines()[0] + f"; escape {r['grade']['escape_rate']:.4f}, "
                      f"{r['grade']['fraction_of_oracle']:.1%} of the oracle", flush=True)
            results.extend(done)
    except USER_ERRORS as err:
        raise SystemExit(f"error: {err}") from None
    return results
