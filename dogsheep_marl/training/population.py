"""Population training: many independent runs of one algorithm, trained together.

A *population* is a list of runs (its *members*) that share an algorithm, an
action set and a network shape: seeds × speed ratios × model variants (DQN and
DQN-T, say). Each member is a whole run, as a standalone one is: its own
networks (initialised from its own seed), Adam state, replay memory,
exploration schedule, game parameters and episode budget. It writes its own
``checkpoint.pt``, ``results.json`` and ``learning_curve.png`` in its own run
directory, in the format of :mod:`.loop`, so the report reads it unchanged. A
one-member population is what ``train/dqn.py`` and ``train/ddpg.py`` run.

Only the arithmetic is shared. The members' weights are stacked (a leading
member dimension, :class:`StackedMLP`), so one batched matrix product acts for
every member and one backward pass updates them all; their games are one
:class:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv` with per-game
parameters, one game per member (the paper trains on one game at a time).
Member ``m``'s loss reaches only member ``m``'s weights, the losses are summed
over members (each its own mean over its own batch), and Adam, gradient clipping
(per member) and the soft target updates are element-wise, so each member's
update is its standalone update. The random draws (starts, exploration, replay
sampling) come from the population's streams: a member's statistics do not
depend on its population, its exact trajectory does.

The algorithm, one step of every member's game at a time (:meth:`Population.train`):

1. **act**: each member's policy network reads its observation; DQN acts
   ε-greedily, DDPG adds Gaussian noise, each with the member's own schedule,
   annealed per finished episode (the paper's unit);
2. **step**: every game advances by the rules; a finished game restarts;
3. **store**: each member's transition ``(s, a, r, s', terminated)`` goes into
   its own replay memory (:class:`StackedReplay`);
4. **update**: once ``learning_starts`` frames are stored, ``updates_per_frame``
   gradient steps: each member samples its own batch, TD(0) targets from its
   target networks (:func:`dqn_losses`, :func:`ddpg_losses`), Adam, soft target
   updates;
5. **count**: a member that finishes its ``budget.train_episodes``-th episode is
   done: its final policy is saved to its run directory and it stops learning
   (its slot keeps computing, unread, until the population ends);
6. every ``eval_every`` episodes of a member, its greedy policy is evaluated
   (the canonical protocol); every ``log_every``, a log row; every
   ``checkpoint_every`` episodes of the leading member, the whole population is
   saved atomically (``population.pt``), and a killed population resumes from
   it exactly;
7. at the end, every member is graded (:func:`dogsheep_marl.grading.grade`).

Why not TorchRL's components here (measured on this project's 2-core machine
with one thread; ``docs/population.md``): TorchRL's ``Collector`` costs about
1.1 ms per step of the batched env and the env's own ``step`` 0.6 ms, against
about 0.1 ms for :meth:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv.advance`;
``DQNLoss`` takes 1.9 ms per update of one member against 0.7 ms for
:func:`dqn_losses` with the same network; ``MultiAgentMLP`` (members as agents,
``share_params=False``, through ``vmap``) 1.7 ms against 0.7 ms for
:class:`StackedMLP`; and a ``ReplayBuffer`` samples the same rows for every
member of a stacked storage. The collector path (:mod:`.loop`, TorchRL's
``Collector``, ``DQNLoss`` and ``DDPGLoss``) stays, for the PettingZoo backend
and self-play: ``trainer=collector``.
"""

from __future__ import annotations

import os
import time
from types import SimpleNamespace

import torch
import torch.nn.functional as F
from omegaconf import OmegaConf
from torch import nn
from tqdm import tqdm

from .. import evaluation, grading
from ..atomic import atomic_write, write_json
from ..envs.batched import STATE_ATTRIBUTES, BatchedDogSheepEnv
from ..errors import CheckpointError, ConfigError
from ..policies import ScriptedDog, scripted_dog_discrete, scripted_dog_fraction
from ..ops import torch_ops
from ..provenance import provenance
from ..rules import N_OBS, Outcome
from . import models
from .checkpoint import save_checkpoint
from .config import resolve_config
from .learned import LearnedSheep
from .logs import make_logger, restore_logger
from .loop import CHECKPOINT, CURVE, RESULTS, _crossed, finished_results, regrade, remove_outputs
from .loop import Progress as RunProgress
from .plot import learning_curve

GROUP = "sheep"
STATE_FILE = "population.pt"
STATE_FORMAT = "dogsheep-marl/population-state"
ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh, "elu": F.elu}
LOSSES = {"l2": F.mse_loss, "smooth_l1": F.smooth_l1_loss, "l1": F.l1_loss}
# What every member of a population must share, beside the algorithm: the model
# keys (but its name) and the env keys that fix the action set and the shapes.
SHARED_ENV_KEYS = ("sheep_action", "dog_action", "n_deflections", "sheep_spawn", "dog", "num_envs")


# -- the networks ---------------------------------------------------------------------------
class StackedMLP(nn.Module):
    """``M`` independent MLPs of one shape, their weights stacked: input
    ``[M, B, n_in]`` → output ``[M, B, n_out]``, member ``m`` computed by its
    own weights only (``torch.baddbmm``). Each member is initialised as
    :func:`dogsheep_marl.training.models.mlp` initialises one (PyTorch's
    ``nn.Linear`` default), and :meth:`load_member` / :meth:`export_member`
    move one member's weights in and out of that plain network."""

    def __init__(self, members: int, n_in: int, n_out: int, hidden, activation: str, squash: bool = False):
        super().__init__()
        widths = [n_in, *hidden, n_out]
        self.weights = nn.ParameterList(nn.Parameter(torch.zeros(members, a, b)) for a, b in zip(widths, widths[1:]))
        self.biases = nn.ParameterList(nn.Parameter(torch.zeros(members, 1, b)) for b in widths[1:])
        self.activation = ACTIVATIONS[activation]
        self.squash = squash  # tanh on the output: DDPG's actor, actions in (-1, 1)

    def forward(self, x: torch.Tensor, detach: bool = False) -> torch.Tensor:
        """``detach``: use the weights without letting gradients reach them
        (DDPG's actor loss reads the critic this way)."""
        layers = self.flat_parameters()
        last = len(layers) // 2 - 1
        for i, (w, b) in enumerate(zip(layers[: last + 1], layers[last + 1 :])):
            if detach:
                w, b = w.detach(), b.detach()
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = self.activation(x)
        return torch.tanh(x) if self.squash else x

    def flat_parameters(self) -> list[torch.Tensor]:
        """The weights and biases, layer by layer (cached: ``parameters()`` walks the modules)."""
        if not hasattr(self, "_flat"):
            self._flat = [*self.weights, *self.biases]
        return self._flat

    @staticmethod
    def _linears(net: nn.Module) -> list[nn.Linear]:
        return [m for m in net.modules() if isinstance(m, nn.Linear)]

    @torch.no_grad()
    def load_member(self, m: int, net: nn.Module) -> None:
        """Member ``m`` takes the weights of a plain network of the same shape."""
        for w, b, linear in zip(self.weights, self.biases, self._linears(net), strict=True):
            w[m].copy_(linear.weight.T)
            b[m, 0].copy_(linear.bias)

    @torch.no_grad()
    def export_member(self, m: int, net: nn.Module) -> nn.Module:
        """``net`` (a plain network of the same shape) with member ``m``'s weights."""
        for w, b, linear in zip(self.weights, self.biases, self._linears(net), strict=True):
            linear.weight.copy_(w[m].T)
            linear.bias.copy_(b[m, 0])
        return net


def clip_per_member(params, max_norm: float | None) -> None:
    """``torch.nn.utils.clip_grad_norm_`` for each member on its own: member
    ``m``'s gradients (the slices ``[m]``) are scaled so their joint norm is at
    most ``max_norm``."""
    if max_norm is None:
        return
    if params[0].shape[0] == 1:  # one member: the same clip in TorchRL's and PyTorch's own (fewer ops)
        torch.nn.utils.clip_grad_norm_(params, max_norm, foreach=True)
        return
    norms = torch.stack([p.grad.flatten(1).square().sum(1) for p in params]).sum(0).sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for p in params:
        p.grad.mul_(scale.view(-1, *[1] * (p.dim() - 1)))


def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """``target ← (1 − τ)·target + τ·online`` (TorchRL's ``SoftUpdate``)."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), tau)


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam (element-wise, so each member's slice is its own optimiser), fused where the device has it."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr)


# -- the replay memories --------------------------------------------------------------------
class StackedReplay:
    """One circular replay memory per member, ``capacity`` transitions each,
    sampled uniformly with replacement (as TorchRL's ``RandomSampler``), each
    member its own rows. Members step together, so they fill alike. A
    transition is one float32 row (the fields side by side: one gather samples
    them all); :meth:`sample` splits it back into the fields."""

    def __init__(self, members: int, capacity: int, fields: dict, device):
        self.capacity = capacity
        self.size = 0
        self.cursor = 0
        self.fields = dict(fields)  # name -> width
        self.slices, start = {}, 0
        for name, width in self.fields.items():
            self.slices[name] = slice(start, start + width)
            start += width
        self.data = torch.zeros((members, capacity, start), dtype=torch.float32, device=device)
        self._rows = torch.arange(members, device=device)[:, None]

    def add(self, **transition) -> None:
        """Store one transition per member (each value ``[M, width]``)."""
        row = self.data[:, self.cursor]
        for name, value in transition.items():
            row[:, self.slices[name]] = value
        self.cursor = (self.cursor + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch: int, generator: torch.Generator) -> dict:
        """``batch`` rows per member, drawn independently: ``[M, batch, width]`` per field."""
        members = self._rows.shape[0]
        idx = torch.randint(self.size, (members, batch), generator=generator, device=self.data.device)
        rows = self.data[self._rows, idx]
        return {name: rows[..., sl] for name, sl in self.slices.items()}

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the memories of the members ``idx``."""
        self.data = self.data[idx]
        self._rows = torch.arange(idx.numel(), device=self.data.device)[:, None]

    def state_dict(self) -> dict:
        return {"size": self.size, "cursor": self.cursor, "data": self.data[:, : self.size].clone()}

    def load_state_dict(self, state: dict) -> None:
        self.size, self.cursor = state["size"], state["cursor"]
        self.data[:, : self.size] = state["data"].to(self.data.device)


# -- the losses -----------------------------------------------------------------------------
def dqn_losses(net: StackedMLP, target: StackedMLP, batch: dict, cfg) -> torch.Tensor:
    """DQN's TD(0) loss (paper Algorithm 1), per member ``[M]``: the
    ``cfg.loss`` distance between ``Q(s, a)`` and
    ``y = r + γ·(1 − terminated)·max_a' Q_target(s', a')`` (double DQN:
    ``Q_target(s', argmax_a' Q(s', a'))``), averaged over the member's batch.
    A truncated game (the time-out) bootstraps; an escape or a capture does not."""
    q = net(batch["features"]).gather(-1, batch["action"].long()).squeeze(-1)
    with torch.no_grad():
        next_q = target(batch["next_features"])
        if cfg.double_dqn:
            best = net(batch["next_features"]).argmax(-1, keepdim=True)
            next_value = next_q.gather(-1, best).squeeze(-1)
        else:
            next_value = next_q.max(-1).values
        y = batch["reward"].squeeze(-1) + cfg.gamma * (1.0 - batch["terminated"].squeeze(-1)) * next_value
    return LOSSES[cfg.loss](q, y, reduction="none").mean(-1)


def ddpg_losses(actor, critic, actor_target, critic_target, batch: dict, cfg) -> tuple[torch.Tensor, torch.Tensor]:
    """DDPG's losses (paper Algorithm 2), per member ``[M]``: the critic's
    squared TD(0) error against ``y = r + γ·(1 − terminated)·Q'(s', μ'(s'))``
    and the actor's ``−Q(s, μ(s))``, read through the critic without letting
    its gradient reach the critic (as TorchRL's ``DDPGLoss``)."""
    obs, nxt = batch["observation"], batch["next_observation"]
    with torch.no_grad():
        next_action = actor_target(batch["next_features"])
        y = batch["reward"].squeeze(-1) + cfg.gamma * (1.0 - batch["terminated"].squeeze(-1)) * critic_target(
            torch.cat([nxt, next_action], -1)).squeeze(-1)
    q = critic(torch.cat([obs, batch["action"]], -1)).squeeze(-1)
    value_loss = (q - y).square().mean(-1)
    actor_loss = -critic(torch.cat([obs, actor(batch["features"])], -1), detach=True).squeeze(-1).mean(-1)
    return value_loss, actor_loss


def linear_schedule(start: float, end: float, episodes: torch.Tensor, over: int) -> torch.Tensor:
    """The exploration level after ``episodes`` finished episodes: linear from
    ``start`` to ``end`` over ``over`` episodes, then ``end`` (TorchRL's
    ``EGreedyModule`` and ``AdditiveGaussianModule`` annealing)."""
    return start + (end - start) * (episodes.double() / over).clamp(max=1.0)


def compatible(cfgs) -> None:
    """Refuse members that cannot share a population, naming the key that differs."""
    first = cfgs[0]
    for cfg in cfgs[1:]:
        for key in sorted(set(first.model) | set(cfg.model)):
            if key != "name" and first.model.get(key) != cfg.model.get(key):
                raise ConfigError(f"invalid population: model.{key} differs between members "
                                  f"({first.model.get(key)!r} in {first.run_dir}, {cfg.model.get(key)!r} in {cfg.run_dir}); "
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


class Progress(RunProgress):
    """One member's counters and histories, as a standalone run's, plus its gradient
    steps (all saved in the population's state)."""

    def __init__(self):
        super().__init__()
        self.updates = 0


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
        self.features = models.features_of(vars(self.mcfg))
        self.n_features = N_OBS if self.features is None else len(self.features)
        self._build()
        saved = self._prepare()
        if saved is not None:
            self._compact(saved["slots"])
            self._restore(saved)

    # -- set-up -----------------------------------------------------------------------------
    def _build(self) -> None:
        M, c, dev = self.M, self.mcfg, self.device
        self.gen = {k: torch.Generator(device=dev).manual_seed(self.seed * 7919 + i)
                    for i, k in enumerate(("env", "explore", "sample"))}
        self.env = BatchedDogSheepEnv(games=self.params, device=dev, seed=self.seed)
        self.n_actions = int(self.env.full_action_spec_unbatched["sheep", "action"].space.n) \
            if self.algorithm == "dqn" else 1
        arch = models.architecture(vars(c), N_OBS, self.n_actions)
        self.architecture = arch
        if self.algorithm == "dqn":
            self.net = StackedMLP(M, self.n_features, self.n_actions, c.hidden, c.activation).to(dev)
            self.nets = {"q": self.net}
        else:
            self.net = StackedMLP(M, self.n_features, 1, c.actor_hidden, c.activation, squash=True).to(dev)
            self.critic = StackedMLP(M, N_OBS + 1, 1, c.hidden, c.activation).to(dev)
            self.nets = {"actor": self.net, "critic": self.critic}
        for m, cfg in enumerate(self.cfgs):  # member m starts from the weights its own seed gives
            torch.manual_seed(cfg.seed)
            self.net.load_member(m, models.policy_network(arch))
            if self.algorithm == "ddpg":
                self.critic.load_member(m, models.critic_network(N_OBS, 1, c.hidden, c.activation))
        self.targets = {k: _copy(net) for k, net in self.nets.items()}
        self._params = {k: net.flat_parameters() for k, net in self.nets.items()}
        if self.algorithm == "dqn":
            self.optimisers = {"q": adam(self.net.parameters(), c.lr)}
        else:
            self.optimisers = {"actor": adam(self.net.parameters(), c.actor_lr),
                               "critic": adam(self.critic.parameters(), c.critic_lr)}
        fields = {"observation": N_OBS, "next_observation": N_OBS, "action": 1, "reward": 1, "terminated": 1}
        self.replay = StackedReplay(M, c.buffer_size, fields, dev)
        self.reward_scale = c.reward_scale
        self.progress = [Progress() for _ in range(M)]
        self.active = [True] * M  # members still training
        self.frames = 0  # steps of the population: each member took this many frames (until it finished)
        self.updates = 0  # gradient steps of the population (each active member took each)
        self.update_credit = 0.0
        self.wall_seconds = 0.0
        self.loggers = [make_logger(cfg.logger.backend, d) for cfg, d in zip(self.cfgs, self.run_dirs)]
        self.obs = None  # the observation each member's next action reads
        self._losses = None  # the last update's, per member (for the log rows)
        self.final: dict[int, dict] = {}  # the finished members' final policy networks
        self.slots = list(range(M))  # the member in each slot of the stacked tensors (see _compact)

    def _prepare(self) -> dict | None:
        """The saved state to resume, if any, after refusing to overwrite anything not asked to."""
        first = self.cfgs[0]
        exists = os.path.isfile(self.state_path)
        if exists and any(c.overwrite for c in self.cfgs):
            os.unlink(self.state_path)  # a member trained afresh restarts its population
            exists = False
        for d, cfg in zip(self.run_dirs, self.cfgs):
            if cfg.overwrite:
                remove_outputs(d)
            elif os.path.isfile(os.path.join(d, CHECKPOINT)) and not (cfg.resume and exists):
                raise ConfigError(f"invalid config resume={cfg.resume}: run_dir {d!r} already holds a checkpoint; "
                                  "pass resume=true to continue it, overwrite=true to start again, or another run_dir")
            os.makedirs(d, exist_ok=True)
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
            "nets": {k: n.state_dict() for k, n in self.nets.items()},
            "targets": {k: n.state_dict() for k, n in self.targets.items()},
            "optimisers": {k: o.state_dict() for k, o in self.optimisers.items()},
            "replay": self.replay.state_dict(),
            "progress": [p.state_dict() for p in self.progress],
            "active": list(self.active),
            "slots": list(self.slots),
            "final": {str(m): sd for m, sd in self.final.items()},
            "frames": self.frames,
            "updates": self.updates,
            "update_credit": self.update_credit,
            "wall_seconds": self.wall_seconds,
            "generators": {k: g.get_state() for k, g in self.gen.items()},
            "env": {name: getattr(env, name).clone() for name in STATE_ATTRIBUTES},
            "loggers": [None if lg is None else lg.state_dict() for lg in self.loggers],
        }

    def _restore(self, saved: dict) -> None:
        for k, n in self.nets.items():
            n.load_state_dict(saved["nets"][k])
            self.targets[k].load_state_dict(saved["targets"][k])
            self.optimisers[k].load_state_dict(saved["optimisers"][k])
        self.replay.load_state_dict(saved["replay"])
        for p, s in zip(self.progress, saved["progress"]):
            p.load_state_dict(s)
        self.active = list(saved["active"])
        self.final = {int(m): {k: v.cpu() for k, v in sd.items()} for m, sd in saved["final"].items()}
        self.updates = saved["updates"]
        self.frames, self.update_credit, self.wall_seconds = saved["frames"], saved["update_credit"], saved["wall_seconds"]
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
        idx = torch.tensor(keep, dtype=torch.long, device=self.device)
        with torch.no_grad():
            for k, net in self.nets.items():
                for p in net.flat_parameters() + self.targets[k].flat_parameters():
                    p.data = p.data[idx]
                for state in self.optimisers[k].state.values():
                    for name in ("exp_avg", "exp_avg_sq"):
                        state[name] = state[name][idx]
        self.replay.keep(idx)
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
        net = models.policy_network(self.architecture)
        if m in self.final:
            net.load_state_dict(self.final[m])
        else:
            self.net.export_member(self.slots.index(m), net)
        return LearnedSheep(net.eval(), self.architecture, self.params[m])

    def _save_member(self, m: int) -> None:
        """Member ``m``'s checkpoint: its policy, game, config and progress (a finished run's)."""
        policy = self.member_policy(m)
        save_checkpoint(os.path.join(self.run_dirs[m], CHECKPOINT), {
            "group": GROUP,
            "model": self.cfgs[m].model.name,
            "params": self.params[m].as_dict(),
            "config": self.plain[m],
            "policy": {"architecture": self.architecture, "state_dict": policy.network.state_dict()},
            "progress": self.progress[m].state_dict(),
            "trainer": "population",
        })

    # -- the algorithm ----------------------------------------------------------------------
    def _features(self, obs: torch.Tensor) -> torch.Tensor:
        return obs if self.features is None else obs[..., list(self.features)]

    def _act(self, obs: torch.Tensor) -> torch.Tensor:
        """Every member's exploring action for its observation ``[M, 7]``."""
        S = len(self.slots)
        with torch.no_grad():
            out = self.net(self._features(obs).unsqueeze(1)).squeeze(1)  # [S, n_actions]
        if self.algorithm == "dqn":  # ε-greedy
            u = torch.rand((2, S), generator=self.gen["explore"], device=self.device)
            random_action = (u[1] * self.n_actions).long().clamp(max=self.n_actions - 1)
            return torch.where(u[0] < self._level, random_action, out.argmax(-1))
        noise = torch.randn((S, 1), generator=self.gen["explore"], device=self.device)  # Gaussian noise
        return (out + self._level[:, None] * noise).clamp(-1.0, 1.0)

    def _levels(self) -> None:
        """Every slot's exploration level (ε or σ) for its member's finished episodes."""
        c = self.mcfg
        episodes = torch.tensor([self.progress[m].episodes for m in self.slots], device=self.device)
        if self.algorithm == "dqn":
            level = linear_schedule(c.eps_init, c.eps_end, episodes, c.eps_annealing_episodes)
        else:
            level = linear_schedule(c.sigma_init, c.sigma_end, episodes, c.noise_annealing_episodes)
        self._level = level.float()
        self._active_mask = torch.tensor([self.active[m] for m in self.slots], dtype=torch.float32,
                                         device=self.device)

    def _dog(self) -> torch.Tensor:
        """Eq. 11's dog, in every game at once."""
        _, dtheta = self.env.relative_state()
        rule = scripted_dog_fraction if self.params[0].dog_action == "continuous" else scripted_dog_discrete
        return rule(dtheta, self.env.params, torch_ops())

    def _update(self) -> dict:
        """One gradient step of every member; returns the losses' means over active members."""
        c = self.mcfg
        batch = self.replay.sample(c.batch_size, self.gen["sample"])
        batch["features"] = self._features(batch["observation"])
        batch["next_features"] = self._features(batch["next_observation"])
        active = self._active_mask
        if self.algorithm == "dqn":
            losses = {"loss": dqn_losses(self.net, self.targets["q"], batch, c)}
            total = (losses["loss"] * active).sum()
        else:
            value, actor = ddpg_losses(self.net, self.critic, self.targets["actor"], self.targets["critic"], batch, c)
            losses = {"loss_value": value, "loss_actor": actor}
            total = ((value + actor) * active).sum()
        for o in self.optimisers.values():
            o.zero_grad()
        total.backward()
        for k, o in self.optimisers.items():
            clip_per_member(self._params[k], c.max_grad_norm)
            o.step()
        for k, net in self.nets.items():
            soft_update(self.targets[k], net, c.tau)
        return {k: v.detach() for k, v in losses.items()}

    def _step(self) -> list[tuple[int, int]]:
        """One step of every game, stored and learned from; returns ``(member, outcome)``
        for each episode that ended."""
        c = self.mcfg
        obs = self.obs
        action = self._act(obs)
        reward, code = self.env.advance(action.squeeze(-1) if action.dim() > 1 else action, self._dog())
        next_obs = self.env.observe()
        terminated = (code == int(Outcome.CAPTURED)) | (code == int(Outcome.ESCAPED))
        self.replay.add(observation=obs, next_observation=next_obs, action=action.reshape(-1, 1),
                        reward=(reward * self.reward_scale).unsqueeze(-1), terminated=terminated.unsqueeze(-1))
        self.frames += 1
        ended = (code != int(Outcome.RUNNING)).nonzero().squeeze(-1)
        if ended.numel():
            u = torch.rand((3, ended.numel()), generator=self.gen["env"], dtype=torch.float64, device=self.device)
            self.obs = next_obs.clone()
            self.obs[ended] = self.env.restart(ended, u)
        else:
            self.obs = next_obs
        losses = None
        if self.replay.size >= max(c.learning_starts, c.batch_size):
            self.update_credit += c.updates_per_frame
            n = int(self.update_credit)
            self.update_credit -= n
            for _ in range(n):
                losses = self._update()
            self.updates += n
        self._losses = losses
        if not ended.numel():
            return []
        return [(self.slots[s], c) for s, c in zip(ended.tolist(), code[ended].tolist())]

    def _finish_episode(self, m: int, outcome: int) -> bool:
        """Count member ``m``'s finished episode; returns whether it reached its budget."""
        p, cfg = self.progress[m], self.cfgs[m]
        p.frames, p.updates = self.frames, self.updates
        before = p.episodes
        escaped = int(outcome == int(Outcome.ESCAPED))
        p.episodes += 1
        p.escapes += escaped
        p.recent.append(escaped)
        budget = cfg.budget
        if _crossed(before, p.episodes, budget.eval_every):
            ev = evaluation.evaluate(self.member_policy(m), ScriptedDog(self.params[m]), self.params[m],
                                     budget.periodic_eval_episodes, cfg.eval_seed)
            p.history["eval"].append({"episodes": p.episodes, "frames": p.frames,
                                      **{k: ev[k] for k in ("escape_rate", "ci_low", "ci_high", "mean_return")}})
            self._log(m, {"eval/escape_rate": ev["escape_rate"], "eval/mean_return": ev["mean_return"]})
        if _crossed(before, p.episodes, budget.log_every):
            p.history["train"].append({"episodes": p.episodes, "escape_rate": p.recent_escape_rate})
            scalars = {"train/escape_rate": p.recent_escape_rate, "train/frames": p.frames, "train/updates": p.updates}
            if self._losses is not None:
                slot = self.slots.index(m)
                scalars.update({f"train/{k}": float(v[slot]) for k, v in self._losses.items()})
            self._log(m, scalars)
        return p.episodes >= budget.train_episodes

    def _log(self, m: int, scalars: dict) -> None:
        if self.loggers[m] is not None:
            for name, value in scalars.items():
                self.loggers[m].log_scalar(name, value, step=self.progress[m].episodes)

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
        bar = tqdm(total=total, initial=done_before, unit="ep", dynamic_ncols=True, disable=not self.progress_bar,
                   desc=name)
        every = self.cfgs[0].budget.checkpoint_every
        start = time.perf_counter()
        try:
            while any(self.active):
                lead_before = max(p.episodes for p in self.progress)
                ended = self._step()
                for m, outcome in ended:
                    if not self.active[m]:
                        continue
                    bar.update(1)
                    if self._finish_episode(m, outcome):
                        self.progress[m].finished = True
                        self.active[m] = False
                        self.final[m] = self.member_policy(m).network.state_dict()
                        self._save_member(m)
                if ended:
                    finished = sum(not self.active[m] for m in self.slots)
                    if finished and any(self.active) and finished >= len(self.slots) / 4:
                        self._compact([s for s, m in enumerate(self.slots) if self.active[m]])
                    self._levels()
                lead = max(p.episodes for p in self.progress)
                if _crossed(lead_before, lead, every) or not any(self.active):
                    self.wall_seconds += time.perf_counter() - start
                    start = time.perf_counter()
                    self._save_state()
                if self.M == 1:
                    p = self.progress[0]
                    last = p.history["eval"][-1]["escape_rate"] if p.history["eval"] else float("nan")
                    bar.set_postfix(escape=f"{p.recent_escape_rate:.2f}", eval=f"{last:.2f}", refresh=False)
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
        results = {
            "model": cfg.model.name,
            "algorithm": cfg.model.algorithm,
            "speed_ratio": params.speed_ratio,
            "seed": cfg.seed,
            "train_episodes": p.episodes,
            "train_frames": p.frames,
            "train_escape_rate": p.escapes / p.episodes if p.episodes else None,
            "updates": p.updates,
            # A member's share of the population's training time, plus its own grading.
            "wall_seconds": self.wall_seconds / self.M + time.perf_counter() - start,
            "train_wall_seconds": self.wall_seconds / self.M,
            "population": {"members": self.M, "wall_seconds": self.wall_seconds, "frames": self.frames},
            "grade": graded,
            "dog": cfg.env.dog,
            "params": params.as_dict(),
            "config": self.plain[m],
            "learning_curve": p.history,
            "checkpoint": CHECKPOINT,
            "checkpoint_sha256": _sha256(os.path.join(self.run_dirs[m], CHECKPOINT)),
            "provenance": provenance(),
        }
        learning_curve(os.path.join(self.run_dirs[m], CURVE), p.history, graded,
                       f"{cfg.model.name} at speed ratio {params.speed_ratio:g}, seed {cfg.seed}")
        write_json(os.path.join(self.run_dirs[m], RESULTS), results)
        if self.loggers[m] is not None:
            self.loggers[m].log_scalar("final/escape_rate", graded["escape_rate"], step=p.episodes)
        return results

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


def _copy(net: StackedMLP) -> StackedMLP:
    import copy

    target = copy.deepcopy(net)
    target.__dict__.pop("_flat", None)
    for p in target.parameters():
        p.requires_grad_(False)
    return target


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
