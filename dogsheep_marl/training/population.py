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

The algorithm, one step of every member's game at a time (:meth:`Population.train`):

1. **act**: each member's policy network reads its observation; DQN acts
   ε-greedily, DDPG adds Gaussian noise, each with the member's own schedule,
   annealed per finished episode (the paper's unit);
2. **step**: every game advances by the rules; a finished game restarts;
3. **store**: each member's transition ``(s, a, r, s', terminated)`` goes into
   its own replay memory (:class:`~.replay.StackedReplay`); with ``model.n_step > 1``, the
   n-step transitions its last steps complete (:class:`~.replay.NStepWindow`);
4. **update**: once ``learning_starts`` frames are stored, ``updates_per_frame``
   gradient steps (:meth:`~.learner.StackedLearner.update`): each member samples its
   own batch, the algorithm's loss (:mod:`.dqn`, :mod:`.ddpg`), autograd, the clip,
   Adam, the soft target updates; a member that has finished takes none;
5. **count**: a member that finishes its ``budget.train_episodes``-th episode is
   done: its final policy is saved to its run directory and it stops learning
   (its slot keeps computing, unread, until the population ends);
6. every ``eval_every`` episodes of a member, its greedy policy is evaluated
   (the canonical protocol, on validation starts: never the final grade's); with
   ``budget.select_best`` the best evaluated policy so far is kept, and it is
   the member's final policy (model selection on the validation starts, as
   SB3's ``EvalCallback`` keeps its best model); every ``log_every``, a log row; every
   ``checkpoint_every`` episodes of the leading member, the whole population is
   saved atomically (``population.pt``), and a killed population resumes from
   it exactly;
7. at the end, every member is graded (:func:`dogsheep_marl.grading.grade`).

Why the batched env and not TorchRL's collector here (measured on this project's
2-core machine with one thread; ``docs/population.md``): TorchRL's ``Collector``
costs about 1.1 ms per step of the batched env and the env's own ``step`` 0.6 ms,
against about 0.1 ms for :meth:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv.advance`.
The collector remains a driver of the same learner (:mod:`.loop`, :mod:`.collector`,
``trainer=collector``), for the PettingZoo backend and any dog.
"""

from __future__ import annotations

import contextlib
import os
import time
from types import SimpleNamespace

import torch
from omegaconf import OmegaConf

from .. import evaluation, grading, runlock
from ..atomic import atomic_write
from ..envs.batched import STATE_ATTRIBUTES, BatchedDogSheepEnv
from ..errors import CheckpointError, ConfigError
from ..policies import ScriptedDog, scripted_dog_discrete, scripted_dog_fraction
from ..ops import torch_ops
from ..runfiles import POPULATION_STATE
from ..rules import N_OBS, Outcome
from . import models
from .learner import LossMeans, StackedLearner, UpdateCredit
from .checkpoint import save_checkpoint
from .config import population_learner, resolve_config
from .learned import LearnedSheep
from .loop import regrade
from .run_base import (
    CHECKPOINT, RESULTS, Progress, crossed, derive_seed, finished_results, log_scalars, make_logger, prepare_run_dir, progress_bar,
    keep_if_best, restore_logger, selection_record, validation_seed, write_sheep_results,
)

GROUP = "sheep"
STATE_FILE = POPULATION_STATE
STATE_FORMAT = "dogsheep-marl/population-state/3"  # 3: the learning core (per-member Adam steps, loss means)
# What every member of a population must share, beside the algorithm: the model
# keys (but its name) and the env keys that fix the action set and the shapes.
SHARED_ENV_KEYS = ("sheep_action", "dog_action", "n_deflections", "sheep_spawn", "dog", "num_envs")


@contextlib.contextmanager
def lean_arithmetic():
    """How a population's training loop runs: in ``torch.inference_mode`` (no autograd
    bookkeeping on the acting, stepping and storing, about a quarter of a one-member step;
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


class Population:
    """A population of runs (module docstring); :meth:`run` trains and grades it.

    ``cfgs``: the members' run configs (each as ``train/dqn.py`` or
    ``train/ddpg.py`` would resolve it); ``state_dir``: where the population's
    state (``population.pt``) is kept while it trains (default: the first
    member's run directory); ``seed``: the population's random streams
    (default: the first member's seed); ``device``: where everything runs.
    """

    def __init__(self, cfgs, state_dir: str | None = None, seed: int | None = None, device="cpu",
                 progress_bar: bool | None = None):
        resolved = [resolve_config(c) for c in cfgs]
        if not resolved:
            raise ConfigError("invalid population: no members")
        self.cfgs = [r[0] for r in resolved]
        self.params = [r[1] for r in resolved]
        compatible(self.cfgs)
        self.M = len(self.cfgs)
        first = self.cfgs[0]
        # The model's hyper-parameters as plain attributes (an OmegaConf lookup costs
        # about 10 µs, several per update).
        self.mcfg = SimpleNamespace(**OmegaConf.to_container(first.model))
        self.algorithm = self.mcfg.algorithm
        self.device = torch.device(device)
        torch.set_num_threads(first.num_threads)
        self.run_dirs = [os.path.abspath(c.run_dir) for c in self.cfgs]
        self.state_dir = os.path.abspath(state_dir or self.run_dirs[0])
        self.state_path = os.path.join(self.state_dir, STATE_FILE)
        self.seed = first.seed if seed is None else seed
        self.progress_bar = first.logger.progress_bar if progress_bar is None else progress_bar
        self.plain = [OmegaConf.to_container(c) for c in self.cfgs]
        self._build()
        saved = self._prepare()
        if saved is not None:
            self._compact(saved["slots"])
            self._restore(saved)

    # -- set-up -----------------------------------------------------------------------------
    def _build(self) -> None:
        M, c, dev = self.M, self.mcfg, self.device
        self.gen = {k: torch.Generator(device=dev).manual_seed(derive_seed(self.seed, k))
                    for k in ("env", "explore", "sample")}
        self.env = BatchedDogSheepEnv(games=self.params, device=dev, seed=self.seed)
        n_actions = int(self.env.full_action_spec_unbatched["sheep", "action"].space.n) if self.algorithm == "dqn" else 1
        self.sheep = StackedLearner(c, n_actions, [cfg.seed for cfg in self.cfgs], dev)
        self.progress = [Progress() for _ in range(M)]
        self.active = [True] * M  # members still training
        self.frames = 0  # steps of the population: each member took this many frames (until it finished)
        self.updates = 0  # gradient steps of the population (each active member took each)
        self.credit = UpdateCredit(c.updates_per_frame)
        self.wall_seconds = 0.0
        self.loggers = [make_logger(cfg.logger.backend, d) for cfg, d in zip(self.cfgs, self.run_dirs)]
        self.obs = None  # the observation each member's next action reads
        self.losses = LossMeans()  # each member's losses since its last log row
        self.final: dict[int, dict] = {}  # the finished members' final policy networks
        self.best: dict[int, dict] = {}  # budget.select_best: each member's best evaluated policy so far
        self.slots = list(range(M))  # the member in each slot of the stacked tensors (see _compact)

    def _prepare(self) -> dict | None:
        """The saved state to resume, if any, after locking the population's directories (one
        writer: before anything there is read or removed) and refusing to overwrite anything
        not asked to; a refused population holds no lock."""
        held = [self.state_dir, *self.run_dirs]
        for d in held:
            runlock.acquire(d)
        try:
            return self._saved_state()
        except BaseException:
            for d in held:
                runlock.release(d)
            raise

    def _saved_state(self) -> dict | None:
        first = self.cfgs[0]
        exists = os.path.isfile(self.state_path)
        if exists and any(c.overwrite for c in self.cfgs):
            os.unlink(self.state_path)  # a member trained afresh restarts its population
            exists = False
        for d, cfg in zip(self.run_dirs, self.cfgs):  # a member resumes with its population's state
            prepare_run_dir(d, cfg.overwrite, cfg.resume, resumable=exists)
        os.makedirs(self.state_dir, exist_ok=True)
        if not exists:
            return None
        if not first.resume:
            raise ConfigError(f"invalid config resume=False: {self.state_path!r} holds a population in training; "
                              "pass resume=true to continue it or overwrite=true to start again")
        try:
            saved = torch.load(self.state_path, map_location=self.device, weights_only=True)
        except Exception as err:
            raise CheckpointError(f"population state {self.state_path!r} is corrupt ({type(err).__name__}: {err})") from None
        if not isinstance(saved, dict) or saved.get("format") != STATE_FORMAT:
            raise CheckpointError(f"{self.state_path!r} is not a population state ({STATE_FORMAT!r})")
        from .config import config_differences

        if len(saved["configs"]) != self.M or any(config_differences(a, b) for a, b in zip(saved["configs"], self.plain)):
            raise ConfigError(f"cannot resume {self.state_path!r}: it was made with other members or configs; "
                              "use another run_dir for a different population")
        return saved

    # -- state ------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        env = self.env
        return {
            "format": STATE_FORMAT,
            "configs": self.plain,
            "sheep": self.sheep.state_dict(),
            "progress": [p.state_dict() for p in self.progress],
            "active": list(self.active),
            "slots": list(self.slots),
            "final": {str(m): sd for m, sd in self.final.items()},
            "best": {str(m): b for m, b in self.best.items()},
            "frames": self.frames,
            "updates": self.updates,
            "update_credit": self.credit.credit,
            "losses": self.losses.state_dict(),
            "wall_seconds": self.wall_seconds,
            "generators": {k: g.get_state() for k, g in self.gen.items()},
            "env": {name: getattr(env, name).clone() for name in STATE_ATTRIBUTES},
            "loggers": [None if lg is None else lg.state_dict() for lg in self.loggers],
        }

    def _restore(self, saved: dict) -> None:
        self.sheep.load_state_dict(saved["sheep"])
        for p, s in zip(self.progress, saved["progress"]):
            p.load_state_dict(s)
        self.active = list(saved["active"])
        self.final = {int(m): {k: v.cpu() for k, v in sd.items()} for m, sd in saved["final"].items()}
        self.best = {int(m): {**b, "state_dict": {k: v.cpu() for k, v in b["state_dict"].items()}}
                     for m, b in saved.get("best", {}).items()}
        self.updates = saved["updates"]
        self.frames, self.credit.credit, self.wall_seconds = saved["frames"], saved["update_credit"], saved["wall_seconds"]
        self.losses.load_state_dict(saved["losses"])
        for k, g in self.gen.items():
            g.set_state(saved["generators"][k].cpu())
        for name, value in saved["env"].items():
            setattr(self.env, name, value.to(self.device))
        for lg, state, cfg, d in zip(self.loggers, saved["loggers"], self.cfgs, self.run_dirs):
            restore_logger(lg, state, cfg.logger.backend, d)
        self.obs = self.env.observe()
        self._levels()

    def _save_state(self) -> None:
        state = self.state_dict()
        atomic_write(self.state_path, lambda fh: torch.save(state, fh))

    def _compact(self, keep) -> None:
        """Keep only the slots ``keep`` (positions in :attr:`slots`) in every stacked
        tensor: weights, target weights, Adam's moments, replay memories and games.
        Finished members stop costing anything (their final policy is kept apart)."""
        keep = list(keep)
        if keep == list(range(len(self.slots))):
            return
        with torch.inference_mode(False):  # what the learner keeps takes part in its autograd updates
            self._keep(keep)

    def _keep(self, keep: list) -> None:
        idx = torch.tensor(keep, dtype=torch.long, device=self.device)
        self.sheep.keep(idx)
        self.losses.keep(idx)
        old = self.env
        self.env = BatchedDogSheepEnv(games=[self.params[self.slots[s]] for s in keep], device=self.device, seed=self.seed)
        for name in STATE_ATTRIBUTES:
            setattr(self.env, name, getattr(old, name)[idx].clone())
        if self.obs is not None:
            self.obs = self.obs[idx]
        self.slots = [self.slots[s] for s in keep]
        self._levels()

    # -- one member as a plain policy -------------------------------------------------------
    def member_policy(self, m: int) -> LearnedSheep:
        """Member ``m``'s greedy policy as a plain network (the format of every checkpoint):
        its final one once it has finished (its slot goes on computing, unread, and Adam's
        momentum moves it even with no gradient), else its current one."""
        if m in self.final:
            net = models.policy_network(self.sheep.architecture)
            net.load_state_dict(self.final[m])
        else:
            net = self.sheep.export(self.slots.index(m))
        return LearnedSheep(net.eval(), self.sheep.architecture, self.params[m])

    def _final_policy(self, m: int) -> dict:
        """Member ``m``'s final policy network (a state dict) once it has finished: its
        last one, or with ``budget.select_best`` its best evaluated one."""
        if m in self.best:
            return self.best[m]["state_dict"]
        return self.member_policy(m).network.state_dict()

    def selected(self, m: int) -> dict | None:
        """With ``budget.select_best``, which evaluation member ``m``'s final policy is:
        ``{"episodes", "validation_escape_rate", "validation_episodes"}``."""
        return selection_record(self.best.get(m), self.cfgs[m].budget)

    def _save_member(self, m: int) -> None:
        """Member ``m``'s checkpoint: its policy, game, config and progress (a finished run's)."""
        policy = self.member_policy(m)
        save_checkpoint(os.path.join(self.run_dirs[m], CHECKPOINT), {
            "group": GROUP,
            "model": self.cfgs[m].model.name,
            "params": self.params[m].as_dict(),
            "config": self.plain[m],
            "policy": {"architecture": self.sheep.architecture, "state_dict": policy.network.state_dict()},
            "progress": self.progress[m].state_dict(),
            "trainer": "population",
        })

    # -- the algorithm ----------------------------------------------------------------------
    def _act(self, obs: torch.Tensor) -> torch.Tensor:
        """Every member's exploring action for its observation ``[M, 7]``."""
        return self.sheep.act(obs, self._level, self.gen["explore"])

    def _levels(self) -> None:
        """Every slot's exploration level (ε or σ) for its member's finished episodes."""
        episodes = torch.tensor([self.progress[m].episodes for m in self.slots], device=self.device)
        self._level = self.sheep.level(episodes)
        active = [self.active[m] for m in self.slots]
        self._training_rows = None if all(active) else torch.tensor(active, device=self.device)

    def _dog(self) -> torch.Tensor:
        """Eq. 11's dog, in every game at once."""
        _, dtheta = self.env.relative_state()
        rule = scripted_dog_fraction if self.params[0].dog_action == "continuous" else scripted_dog_discrete
        return rule(dtheta, self.env.params, torch_ops())

    def _update(self) -> dict:
        """One gradient step of every member still training; returns the loss's dict."""
        return self.sheep.update(self.gen["sample"], self._training_rows)

    def _step(self) -> list[tuple[int, int]]:
        """One step of every game, stored and learned from; returns ``(member, outcome)``
        for each episode that ended."""
        c = self.mcfg
        obs = self.obs
        action = self._act(obs)
        reward, code = self.env.advance(action.squeeze(-1) if action.dim() > 1 else action, self._dog())
        next_obs = self.env.observe()
        terminated = (code == int(Outcome.CAPTURED)) | (code == int(Outcome.ESCAPED))
        self.sheep.store(obs, next_obs, action, reward, terminated, ended=code != int(Outcome.RUNNING))
        self.frames += 1
        ended = (code != int(Outcome.RUNNING)).nonzero().squeeze(-1)
        # Read before the restart: it resets the env's outcome codes, which ``code`` shares.
        finished = [(self.slots[s], o) for s, o in zip(ended.tolist(), code[ended].tolist())] if ended.numel() else []
        if ended.numel():
            u = torch.rand((3, ended.numel()), generator=self.gen["env"], dtype=torch.float64, device=self.device)
            self.obs = next_obs.clone()
            self.obs[ended] = self.env.restart(ended, u)
        else:
            self.obs = next_obs
        ready = self.sheep.ready()
        if ready.all() if torch.is_tensor(ready) else ready:
            n = self.credit.owed(1)
            for _ in range(n):
                self.losses.add(self._update(), self._training_rows)
            self.updates += n
        return finished

    def _finish_episode(self, m: int, outcome: int) -> bool:
        """Count member ``m``'s finished episode; returns whether it reached its budget."""
        p, cfg = self.progress[m], self.cfgs[m]
        before = p.episodes
        p.record([outcome], 0)
        p.frames, p.updates = self.frames, self.updates
        budget = cfg.budget
        if crossed(before, p.episodes, budget.eval_every):
            policy = self.member_policy(m)
            row = p.add_evaluation(evaluation.evaluate(policy, ScriptedDog(self.params[m]), self.params[m],
                                                       budget.periodic_eval_episodes, validation_seed(cfg.eval_seed)),
                                   self.loggers[m])
            best = keep_if_best(self.best.get(m), budget, p.episodes, row, policy.network)
            if best is not None:
                self.best[m] = best
        if crossed(before, p.episodes, budget.log_every):
            p.history["train"].append({"episodes": p.episodes, "escape_rate": p.recent_escape_rate})
            scalars = {"train/escape_rate": p.recent_escape_rate, "train/frames": p.frames, "train/updates": p.updates}
            scalars.update({f"train/{k}": v for k, v in self.losses.take(self.slots.index(m)).items()})
            log_scalars(self.loggers[m], scalars, p.episodes)
        return p.episodes >= budget.train_episodes

    def train(self) -> None:
        """Step every member until each has finished its episodes."""
        self._levels()
        if self.obs is None:
            self.env.restart(torch.arange(len(self.slots), device=self.device),
                             torch.rand((3, len(self.slots)), generator=self.gen["env"], dtype=torch.float64, device=self.device))
            self.obs = self.env.observe()
        total = sum(c.budget.train_episodes for c in self.cfgs)
        done_before = sum(p.episodes for p in self.progress)
        name = self.mcfg.name if self.M == 1 else f"{self.algorithm} population of {self.M}"
        bar = progress_bar(total, done_before, name, self.progress_bar)
        every = self.cfgs[0].budget.checkpoint_every
        start = time.perf_counter()
        with lean_arithmetic():
            try:
                while any(self.active):
                    ended = self._step()
                    if not ended:
                        continue
                    lead_before = max(p.episodes for p in self.progress)
                    for m, outcome in ended:
                        if not self.active[m]:
                            continue
                        bar.update(1)
                        if self._finish_episode(m, outcome):
                            self.progress[m].finished = True
                            self.active[m] = False
                            self.final[m] = self._final_policy(m)
                            self._save_member(m)
                    finished = sum(not self.active[m] for m in self.slots)
                    if finished and any(self.active) and finished >= len(self.slots) / 4:
                        self._compact([s for s, m in enumerate(self.slots) if self.active[m]])
                    self._levels()
                    lead = max(p.episodes for p in self.progress)
                    if crossed(lead_before, lead, every) or not any(self.active):
                        self.wall_seconds += time.perf_counter() - start
                        start = time.perf_counter()
                        self._save_state()
                    if self.M == 1:
                        bar.set_postfix(**self.progress[0].postfix(), refresh=False)
                    else:
                        bar.set_postfix(training=sum(self.active), refresh=False)
            finally:
                bar.close()
        self.wall_seconds += time.perf_counter() - start

    # -- grading ----------------------------------------------------------------------------
    def grade_member(self, m: int) -> dict:
        """Grade member ``m``'s final policy and write its results, as :meth:`.loop.TrainingRun.grade` does."""
        start = time.perf_counter()
        cfg, params, p = self.cfgs[m], self.params[m], self.progress[m]
        sheep = self.member_policy(m)
        graded = grading.grade(sheep, params, None, cfg.budget.eval_episodes, cfg.eval_seed,
                               resolution_error=cfg.budget.resolution_error)
        p.wall_seconds = self.wall_seconds / self.M  # a member's share of the population's training time
        return write_sheep_results(
            self.run_dirs[m], cfg, self.plain[m], params, p, graded, self.loggers[m], start,
            population={"members": self.M, "wall_seconds": self.wall_seconds, "frames": self.frames},
            selected=self.selected(m),
            checkpoint_sha256=_sha256(os.path.join(self.run_dirs[m], CHECKPOINT)))

    def run(self) -> list[dict]:
        """Train (what is left), grade every member, and drop the population's state."""
        self.train()
        results = [self.grade_member(m) for m in range(self.M)]
        if os.path.isfile(self.state_path):
            os.unlink(self.state_path)  # every member's checkpoint and results are written
        return results


def train_population(cfgs, state_dir: str, device="cpu", progress_bar: bool = False) -> list[dict]:
    """Train the members of ``cfgs`` (run configs) as one population whose state
    lives in ``state_dir``, and return every member's results, in order.

    As :func:`.loop.train` does for one run: a member already finished with the
    same config and training code (its ``results.json``) is not trained again,
    only re-graded if its grade is of other grading code; the others form the
    population. A killed population (its ``population.pt`` in ``state_dir``)
    resumes with the members it had."""
    from ..provenance import code_hash
    resolved = [resolve_config(c)[0] for c in cfgs]
    state_path = os.path.join(os.path.abspath(state_dir), STATE_FILE)
    results: list[dict | None] = [None] * len(resolved)
    if not os.path.isfile(state_path):
        for i, cfg in enumerate(resolved):
            done = None if cfg.overwrite else finished_results(cfg)
            if done is None:
                continue
            hashes = done.get("provenance", {}).get("code_hash", {})
            if hashes.get("training") != code_hash("training"):
                print(f"{cfg.run_dir}: finished, but by other training code; training it again", flush=True)
                continue  # trained again (below, with overwrite)
            if hashes.get("grade") == code_hash("grade"):
                print(f"{cfg.run_dir}: already finished with this config and code (results.json); skipping it "
                      "(overwrite=true trains it again)", flush=True)
                results[i] = done
            else:
                print(f"{cfg.run_dir}: finished, graded by other grading code; grading its checkpoint again", flush=True)
                results[i] = regrade(cfg, done)
    todo = [i for i, r in enumerate(results) if r is None]
    if todo:
        members = []
        for i in todo:
            cfg = resolved[i]
            if not os.path.isfile(state_path) and os.path.isfile(os.path.join(cfg.run_dir, RESULTS)):
                cfg = OmegaConf.merge(cfg, {"overwrite": True, "resume": False})  # stale: other code or config
            members.append(cfg)
        trained = Population(members, state_dir=state_dir, device=device, progress_bar=progress_bar).run()
        for i, r in zip(todo, trained):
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
        if not isinstance(pop, dict) or set(pop) != {"name", "state_dir", "members"} or not pop["members"]:
            raise ConfigError(f"invalid config spec={path!r}: population {i} must have exactly 'name', "
                              "'state_dir' and a non-empty list 'members'")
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
