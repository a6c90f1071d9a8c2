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
every member, and the chain rule, written out, computes all their gradients at
once (no autograd: the loop runs in ``torch.inference_mode``); their games are one
:class:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv` with per-game
parameters, one game per member (the paper trains on one game at a time).
Member ``m``'s gradient is its own loss's (its mean over its own batch) and
reaches only its own weights, and Adam, gradient clipping (per member) and the
soft target updates are element-wise, so each member's update is its
standalone update (``tests/test_population.py`` checks the gradients against
autograd on the plain networks, and Adam against ``torch.optim.Adam``). The random draws (starts, exploration, replay
sampling) come from the population's streams: a member's statistics do not
depend on its population, its exact trajectory does.

The algorithm, one step of every member's game at a time (:meth:`Population.train`):

1. **act**: each member's policy network reads its observation; DQN acts
   ε-greedily, DDPG adds Gaussian noise, each with the member's own schedule,
   annealed per finished episode (the paper's unit);
2. **step**: every game advances by the rules; a finished game restarts;
3. **store**: each member's transition ``(s, a, r, s', terminated)`` goes into
   its own replay memory (:class:`StackedReplay`); with ``model.n_step > 1``, the
   n-step transitions its last steps complete (:class:`NStepWindow`);
4. **update**: once ``learning_starts`` frames are stored, ``updates_per_frame``
   gradient steps: each member samples its own batch, TD(0) targets (n-step ones
   with ``model.n_step``) from its target networks and their gradients (:func:`dqn_update`,
   :func:`ddpg_update`), the clip, Adam, soft target updates;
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

Why not TorchRL's components here (measured on this project's 2-core machine
with one thread; ``docs/population.md``): TorchRL's ``Collector`` costs about
1.1 ms per step of the batched env and the env's own ``step`` 0.6 ms, against
about 0.1 ms for :meth:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv.advance`;
``DQNLoss`` with Adam and ``SoftUpdate`` takes 1.9 ms per update of one member
against 0.2 ms for :func:`dqn_update` with the same network, clip, Adam and
target update (0.75 ms with the same arithmetic through autograd and
``torch.optim.Adam``); ``MultiAgentMLP`` (members as agents,
``share_params=False``, through ``vmap``) 1.7 ms per update; and a ``ReplayBuffer`` samples the same rows for every
member of a stacked storage. The collector path (:mod:`.loop`, TorchRL's
``Collector``, ``DQNLoss`` and ``DDPGLoss``) stays, for the PettingZoo backend
and self-play: ``trainer=collector``.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from types import SimpleNamespace

import torch
import torch.nn.functional as F
from omegaconf import OmegaConf
from torch import nn

from .. import evaluation, grading
from ..atomic import atomic_write
from ..envs.batched import STATE_ATTRIBUTES, BatchedDogSheepEnv
from ..errors import CheckpointError, ConfigError
from ..policies import ScriptedDog, scripted_dog_discrete, scripted_dog_fraction
from ..ops import torch_ops
from ..rules import N_OBS, Outcome
from . import models
from .checkpoint import save_checkpoint
from .config import population_learner, resolve_config
from .learned import LearnedSheep
from .loop import regrade
from .run_base import (
    CHECKPOINT, RESULTS, Progress, crossed, finished_results, log_scalars, make_logger, prepare_run_dir, progress_bar,
    keep_if_best, restore_logger, selection_record, validation_seed, write_sheep_results,
)

GROUP = "sheep"
STATE_FILE = "population.pt"
STATE_FORMAT = "dogsheep-marl/population-state/2"
ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh, "elu": F.elu}
# Each activation's derivative, read from its output h (ELU's α = 1).
DERIVATIVES = {"relu": lambda h: h > 0, "tanh": lambda h: 1.0 - h.square(),
               "elu": lambda h: torch.where(h > 0, 1.0, h + 1.0)}
# What every member of a population must share, beside the algorithm: the model
# keys (but its name) and the env keys that fix the action set and the shapes.
SHARED_ENV_KEYS = ("sheep_action", "dog_action", "n_deflections", "sheep_spawn", "dog", "num_envs")


@contextlib.contextmanager
def lean_arithmetic():
    """How a population's training loop runs: in ``torch.inference_mode`` (no autograd
    anywhere, the gradients being written out: it skips autograd's bookkeeping on every
    operation, about a quarter of a one-member step) with denormal floats flushed to
    zero (Adam's moments of dead units decay into them, and each operation on one costs
    several times a normal one on the CPU). The flush is the process's floating-point
    state, so it is switched off again on the way out."""
    torch.set_flush_denormal(True)
    try:
        with torch.inference_mode():
            yield
    finally:
        torch.set_flush_denormal(False)


# -- the networks ---------------------------------------------------------------------------
class StackedMLP:
    """``M`` independent MLPs of one shape: input ``[M, B, n_in]`` → output
    ``[M, B, n_out]``, member ``m`` computed by its own weights only
    (``torch.baddbmm``). Member ``m``'s parameters are row ``m`` of one tensor
    :attr:`flat` ``[M, P]`` (the layers' weights and biases are views of it), its
    gradient row ``m`` of :attr:`grad`, so that Adam, the clip, the soft target
    update, compaction and checkpoints each act on one tensor.

    The gradient is written out (:meth:`backward`, the chain rule of an MLP,
    three matrix products per layer) instead of left to autograd, whose
    bookkeeping costs several times the arithmetic of a 64-unit network: a
    one-member update is 0.2 ms this way against 0.75 ms through autograd on this
    project's 2-core machine (``docs/population.md``). ``tests/test_population.py``
    checks it against autograd on the plain networks. Each member is initialised as
    :func:`dogsheep_marl.training.models.mlp` initialises one (PyTorch's
    ``nn.Linear`` default), and :meth:`load_member` / :meth:`export_member` move
    one member's weights in and out of that plain network."""

    def __init__(self, members: int, n_in: int, n_out: int, hidden, activation: str, squash: bool = False,
                 device="cpu"):
        if activation not in ACTIVATIONS:
            raise ConfigError(f"invalid config activation={activation!r}: must be one of {sorted(ACTIVATIONS)}")
        widths = [n_in, *hidden, n_out]
        self.shapes = list(zip(widths, widths[1:]))
        self.activation = activation
        self.squash = squash  # tanh on the output: DDPG's actor, actions in (-1, 1)
        size = sum(a * b + b for a, b in self.shapes)
        self.flat = torch.zeros(members, size, device=device)
        self.grad = torch.zeros_like(self.flat)
        self._views()

    def _views(self) -> None:
        """The layers' weights ``[M, a, b]`` and biases ``[M, 1, b]``, as views of :attr:`flat` (and of :attr:`grad`)."""
        self.weights, self.biases, self.weight_grads, self.bias_grads = [], [], [], []
        M, start = self.flat.shape[0], 0
        for a, b in self.shapes:
            for flat, out in ((self.flat, self.weights), (self.grad, self.weight_grads)):
                out.append(flat[:, start : start + a * b].view(M, a, b))
            start += a * b
            for flat, out in ((self.flat, self.biases), (self.grad, self.bias_grads)):
                out.append(flat[:, start : start + b].view(M, 1, b))
            start += b

    @property
    def members(self) -> int:
        return self.flat.shape[0]

    def forward(self, x: torch.Tensor, cache: list | None = None) -> torch.Tensor:
        """The members' outputs for ``x`` ``[M, B, n_in]``; ``cache``, a list, receives
        every layer's input, the pre-activation of a squashed output, and the output,
        for :meth:`backward`."""
        act, last = ACTIVATIONS[self.activation], len(self.shapes) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if cache is not None:
                cache.append(x)
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = act(x)
        if self.squash:
            if cache is not None:
                cache.append(x)
            x = torch.tanh(x)
        if cache is not None:
            cache.append(x)
        return x

    __call__ = forward

    def backward(self, cache: list, d_out: torch.Tensor, grads: bool = True,
                 input_grad: bool = False, d_pre: torch.Tensor | None = None) -> torch.Tensor | None:
        """The chain rule through the network of a :meth:`forward` whose ``cache``
        this is: ``d_out`` is ∂loss/∂output ``[M, B, n_out]`` (and ``d_pre``, for a
        squashed output, ∂loss/∂pre-activation of a term on the pre-activation); with
        ``grads`` the parameters' gradients are written into :attr:`grad` (replacing
        what was there); with ``input_grad`` returns ∂loss/∂input ``[M, B, n_in]``."""
        derivative = DERIVATIVES[self.activation]
        d = d_out * (1.0 - cache[-1].square()) if self.squash else d_out
        if d_pre is not None:
            d = d + d_pre
        for i in range(len(self.shapes) - 1, -1, -1):
            x = cache[i]  # the layer's input: the previous layer's activation (or the network's input)
            if grads:
                self.weight_grads[i].baddbmm_(x.transpose(1, 2), d, beta=0.0)
                self.bias_grads[i].copy_(d.sum(1, keepdim=True))
            if i == 0:
                return torch.bmm(d, self.weights[0].transpose(1, 2)) if input_grad else None
            d = torch.bmm(d, self.weights[i].transpose(1, 2)) * derivative(x)

    def copy(self) -> "StackedMLP":
        """An independent copy (a target network)."""
        other = object.__new__(StackedMLP)
        other.shapes, other.activation, other.squash = self.shapes, self.activation, self.squash
        other.flat, other.grad = self.flat.clone(), torch.zeros_like(self.grad)
        other._views()
        return other

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the members ``idx``."""
        self.flat, self.grad = self.flat[idx].contiguous(), self.grad[idx].contiguous()
        self._views()

    def state_dict(self) -> dict:
        return {"flat": self.flat.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.flat.copy_(state["flat"])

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


def clip_per_member(net: StackedMLP, max_norm: float | None) -> None:
    """``torch.nn.utils.clip_grad_norm_`` for each member on its own: member
    ``m``'s gradient (row ``m`` of :attr:`StackedMLP.grad`) is scaled so its norm
    is at most ``max_norm``."""
    if max_norm is not None:
        norms = torch.linalg.vector_norm(net.grad, dim=1, keepdim=True)
        net.grad.mul_((max_norm / (norms + 1e-6)).clamp_(max=1.0))


def soft_update(target: StackedMLP, online: StackedMLP, tau: float, rows: torch.Tensor | None = None) -> None:
    """``target ← (1 − τ)·target + τ·online`` (TorchRL's ``SoftUpdate``); with
    ``rows`` (``[M]`` booleans) only those members' targets move."""
    if rows is None:
        target.flat.lerp_(online.flat, tau)
    else:
        target.flat = torch.where(rows[:, None], target.flat.lerp(online.flat, tau), target.flat)
        target._views()


class Adam:
    """``torch.optim.Adam`` (PyTorch's defaults: β = (0.9, 0.999), ε = 1e-8, no
    weight decay), on a :class:`StackedMLP`'s one parameter tensor. It is
    element-wise, so each member's row is its own optimiser; the step count is
    the population's (its members update together). Written out because
    ``torch.optim``'s per-call overhead is about 0.1 ms, half a one-member update;
    ``tests/test_population.py`` checks it against ``torch.optim.Adam``."""

    def __init__(self, net: StackedMLP, lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.net, self.lr, self.betas, self.eps = net, lr, betas, eps
        self.exp_avg, self.exp_avg_sq = torch.zeros_like(net.flat), torch.zeros_like(net.flat)
        self.steps = 0  # the population's steps; per member ([M]) once a step has skipped some (``rows``)

    def step(self, rows: torch.Tensor | None = None) -> None:
        """One Adam step of every member, or, with ``rows`` (``[M]`` booleans), of
        those members only: the others' weights, moments and step counts stay as they
        are (a self-play side that does not learn now changes in nothing)."""
        (b1, b2), g = self.betas, self.net.grad
        if rows is None and isinstance(self.steps, int):
            self.steps += 1
            self.exp_avg.lerp_(g, 1.0 - b1)
            self.exp_avg_sq.mul_(b2).addcmul_(g, g, value=1.0 - b2)
            denom = self.exp_avg_sq.sqrt().div_(math.sqrt(1.0 - b2 ** self.steps)).add_(self.eps)
            self.net.flat.addcdiv_(self.exp_avg, denom, value=-self.lr / (1.0 - b1 ** self.steps))
            return
        if isinstance(self.steps, int):
            self.steps = torch.full((g.shape[0],), self.steps, dtype=torch.float64, device=g.device)
        on = torch.ones(g.shape[0], dtype=torch.bool, device=g.device) if rows is None else rows
        steps = self.steps + on
        exp_avg = torch.where(on[:, None], self.exp_avg.lerp(g, 1.0 - b1), self.exp_avg)
        exp_avg_sq = torch.where(on[:, None], self.exp_avg_sq * b2 + (1.0 - b2) * g * g, self.exp_avg_sq)
        correction1 = (1.0 - b1 ** steps).float()[:, None]
        correction2 = (1.0 - b2 ** steps).float().sqrt()[:, None]
        change = self.lr / correction1 * exp_avg / (exp_avg_sq.sqrt() / correction2 + self.eps)
        self.net.flat.sub_(torch.where(on[:, None], change, 0.0))
        self.exp_avg, self.exp_avg_sq, self.steps = exp_avg, exp_avg_sq, steps

    def keep(self, idx: torch.Tensor) -> None:
        self.exp_avg, self.exp_avg_sq = self.exp_avg[idx].contiguous(), self.exp_avg_sq[idx].contiguous()
        if not isinstance(self.steps, int):
            self.steps = self.steps[idx]

    def state_dict(self) -> dict:
        steps = self.steps if isinstance(self.steps, int) else self.steps.clone()
        return {"exp_avg": self.exp_avg.clone(), "exp_avg_sq": self.exp_avg_sq.clone(), "steps": steps}

    def load_state_dict(self, state: dict) -> None:
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])
        steps = state["steps"]
        self.steps = int(steps) if isinstance(steps, int) else steps.clone()


# -- the replay memories --------------------------------------------------------------------
class StackedReplay:
    """One circular replay memory per member, ``capacity`` transitions each,
    sampled uniformly with replacement (as TorchRL's ``RandomSampler``), each
    member its own rows. A transition is one float32 row (the fields side by
    side: one gather samples them all); :meth:`sample` splits it back into the
    fields.

    Members that store at every step fill alike (one cursor for all). With
    ``uneven``, :meth:`add` may store for some members only (a self-play side
    stores only while it learns), and each member keeps its own cursor and size."""

    def __init__(self, members: int, capacity: int, fields: dict, device, uneven: bool = False):
        self.capacity = capacity
        self.uneven = uneven
        self.size = torch.zeros(members, dtype=torch.long, device=device) if uneven else 0
        self.cursor = torch.zeros(members, dtype=torch.long, device=device) if uneven else 0
        self.fields = dict(fields)  # name -> width
        self.slices, start = {}, 0
        for name, width in self.fields.items():
            self.slices[name] = slice(start, start + width)
            start += width
        self.data = torch.zeros((members, capacity, start), dtype=torch.float32, device=device)
        self._rows = torch.arange(members, device=device)[:, None]

    def add(self, mask: torch.Tensor | None = None, **transition) -> None:
        """Store one transition per member (each value ``[M, width]``), or, with
        ``mask`` (``[M]`` booleans; ``uneven`` memories only), for the members where it is true."""
        if not self.uneven:
            row = self.data[:, self.cursor]
            for name, value in transition.items():
                row[:, self.slices[name]] = value
            self.cursor = (self.cursor + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)
            return
        members = self._rows[:, 0] if mask is None else mask.nonzero().squeeze(-1)
        if not members.numel():
            return
        row = torch.cat([transition[name].to(torch.float32) for name in self.fields], -1)[members]
        at = self.cursor[members]
        self.data[members, at] = row
        self.cursor[members] = (at + 1) % self.capacity
        self.size[members] = (self.size[members] + 1).clamp(max=self.capacity)

    def holds(self, n: int):
        """Whether each memory holds at least ``n`` transitions (a bool, or ``[M]`` booleans if ``uneven``)."""
        return self.size >= n

    def sample(self, batch: int, generator: torch.Generator) -> dict:
        """``batch`` rows per member, drawn independently: ``[M, batch, width]`` per field
        (an empty memory's rows are zeros)."""
        members = self._rows.shape[0]
        if self.uneven:
            u = torch.rand((members, batch), generator=generator, device=self.data.device)
            idx = (u * self.size[:, None]).long().clamp(max=self.capacity - 1)
        else:
            idx = torch.randint(self.size, (members, batch), generator=generator, device=self.data.device)
        rows = self.data[self._rows, idx]
        return {name: rows[..., sl] for name, sl in self.slices.items()}

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the memories of the members ``idx``."""
        self.data = self.data[idx]
        if self.uneven:
            self.size, self.cursor = self.size[idx], self.cursor[idx]
        self._rows = torch.arange(idx.numel(), device=self.data.device)[:, None]

    def state_dict(self) -> dict:
        if self.uneven:
            return {"size": self.size.clone(), "cursor": self.cursor.clone(), "data": self.data.clone()}
        return {"size": self.size, "cursor": self.cursor, "data": self.data[:, : self.size].clone()}

    def load_state_dict(self, state: dict) -> None:
        if self.uneven:
            self.size, self.cursor = state["size"].clone(), state["cursor"].clone()
            self.data.copy_(state["data"])
            return
        self.size, self.cursor = state["size"], state["cursor"]
        self.data[:, : self.size] = state["data"].to(self.data.device)


class NStepWindow:
    """n-step returns (Sutton & Barto 2018, §7.1; TorchRL's ``MultiStep``; ``model.n_step``,
    not in the paper): each slot's last ``n`` steps of its current episode, turned
    into transitions ``(s_j, a_j, R, s', terminated, γ^k)`` with
    ``R = r_j + γ·r_{j+1} + … + γ^{k−1}·r_{j+k−1}``, ``k ≤ n`` steps ahead. While a game
    runs, each step completes the window that started ``n`` steps before (``k = n``,
    ``s' = s_{j+n}``); when it ends (an escape, a capture or the time-out) every
    pending start is completed with the steps left (``k = 1 … n``) and the game's
    last observation, so every step of a game starts exactly one transition. The
    target is then ``R + γ^k·(1 − terminated)·V(s')``: a time-out still bootstraps.

    All slots step together, so the window is one ring of ``n`` columns for all,
    written at column ``t mod n``; ``age`` counts each slot's pending steps."""

    def __init__(self, members: int, n: int, gamma: float, n_obs: int, action_width: int, device):
        self.n, self.gamma = n, gamma
        self.obs = torch.zeros((members, n, n_obs), dtype=torch.float32, device=device)
        self.action = torch.zeros((members, n, action_width), dtype=torch.float32, device=device)
        self.reward = torch.zeros((members, n), dtype=torch.float32, device=device)
        self.age = torch.zeros(members, dtype=torch.long, device=device)
        self.t = 0

    def push(self, obs, action, reward, next_obs, terminated, ended) -> list[tuple[torch.Tensor, dict]]:
        """Add every slot's step; returns the completed transitions as
        ``(mask, fields)`` pairs, ``mask`` (``[M]`` booleans) naming the slots that
        store ``fields`` (a slot completes one transition per step while its game
        runs, and all its pending ones when it ends)."""
        n, p = self.n, self.t % self.n
        self.obs[:, p], self.action[:, p], self.reward[:, p] = obs, action.reshape(obs.shape[0], -1), reward
        self.t += 1
        self.age = (self.age + 1).clamp(max=n)
        running = ~ended
        out, ret = [], torch.zeros_like(reward)
        for i in range(n):  # the window of i + 1 steps that ends with this one
            col = (p - i) % n
            ret = self.reward[:, col] + self.gamma * ret if i else self.reward[:, col].clone()
            mask = (ended & (i < self.age)) | (running & (self.age == n) & (i == n - 1))
            if mask.any():
                out.append((mask, {"observation": self.obs[:, col], "next_observation": next_obs,
                                   "action": self.action[:, col], "reward": ret.unsqueeze(-1),
                                   "terminated": terminated.to(torch.float32).unsqueeze(-1),
                                   "discount": torch.full_like(ret, self.gamma ** (i + 1)).unsqueeze(-1)}))
        self.age = torch.where(ended, 0, self.age)
        return out

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the windows of the slots ``idx``."""
        self.obs, self.action, self.reward, self.age = self.obs[idx], self.action[idx], self.reward[idx], self.age[idx]

    def state_dict(self) -> dict:
        return {"obs": self.obs.clone(), "action": self.action.clone(), "reward": self.reward.clone(),
                "age": self.age.clone(), "t": self.t}

    def load_state_dict(self, state: dict) -> None:
        for k in ("obs", "action", "reward", "age"):
            setattr(self, k, state[k].clone().to(getattr(self, k).device))
        self.t = state["t"]


# -- the losses and their gradients -----------------------------------------------------------
# Each distance (``model.loss``) as (value, ∂value/∂d) of the TD error d = q − y,
# element-wise (PyTorch's ``F.mse_loss``, ``F.smooth_l1_loss`` with β = 1, ``F.l1_loss``).
LOSSES = {
    "l2": (lambda d: d.square(), lambda d: 2.0 * d),
    "smooth_l1": (lambda d: torch.where(d.abs() < 1.0, 0.5 * d.square(), d.abs() - 0.5), lambda d: d.clamp(-1.0, 1.0)),
    "l1": (lambda d: d.abs(), torch.sign),
}


def discount(batch: dict, cfg):
    """The discount of each sampled transition's bootstrap: ``γ``, or ``γ^k`` for an
    n-step transition of ``k`` steps (:class:`NStepWindow`)."""
    return cfg.gamma if "discount" not in batch else batch["discount"].squeeze(-1)


def q_values(out: torch.Tensor, cfg) -> torch.Tensor:
    """A Q-network's Q-values from its last layer ``out``: ``out`` itself, or, with
    ``cfg.dueling``, :func:`models.dueling_q` of it (the value and the advantages)."""
    return models.dueling_q(out) if getattr(cfg, "dueling", False) else out


def dqn_update(net: StackedMLP, target: StackedMLP, batch: dict, cfg, weight: torch.Tensor) -> torch.Tensor:
    """DQN's TD(0) loss (paper Algorithm 1) and its gradient, per member: the
    ``cfg.loss`` distance between ``Q(s, a)`` and
    ``y = r + γ·(1 − terminated)·max_a' Q_target(s', a')`` (double DQN:
    ``Q_target(s', argmax_a' Q(s', a'))``), averaged over the member's batch. A
    truncated game (the time-out) bootstraps; an escape or a capture does not.
    An n-step transition (``model.n_step``, :class:`NStepWindow`) brings its return
    as ``r`` and ``γ^k`` in place of ``γ`` (:func:`discount`).
    Writes ``weight[m]`` × member ``m``'s gradient into ``net.grad`` (``weight``:
    1 for a training member, 0 for a finished one) and returns the TD errors
    ``q − y`` ``[M, B]`` (:func:`losses` makes the logged loss of them).
    With ``cfg.dueling`` every Q-value is :func:`q_values`' aggregation of the
    network's value and advantages, and the gradient goes back through it
    (:func:`models.dueling_q_backward`)."""
    with torch.no_grad():
        next_q = q_values(target(batch["next_features"]), cfg)
        if cfg.double_dqn:
            chosen = q_values(net(batch["next_features"]), cfg).argmax(-1, keepdim=True)
            next_value = next_q.gather(-1, chosen).squeeze(-1)
        else:
            next_value = next_q.max(-1).values
        y = batch["reward"].squeeze(-1) + discount(batch, cfg) * (1.0 - batch["terminated"].squeeze(-1)) * next_value
        cache: list = []
        q_all = q_values(net(batch["features"], cache), cfg)
        action = batch["action"].long()
        d = q_all.gather(-1, action).squeeze(-1) - y
        slope = LOSSES[cfg.loss][1]
        scale = weight[:, None] / d.shape[-1]  # the mean over the batch
        d_q = torch.zeros_like(q_all).scatter_(-1, action, (slope(d) * scale).unsqueeze(-1))
        net.backward(cache, models.dueling_q_backward(d_q) if getattr(cfg, "dueling", False) else d_q)
        return {"td_error": d}


def ddpg_update(actor: StackedMLP, critic: StackedMLP, actor_target: StackedMLP, critic_target: StackedMLP,
                batch: dict, cfg, weight: torch.Tensor, critic2: StackedMLP | None = None,
                critic2_target: StackedMLP | None = None, generator: torch.Generator | None = None,
                actor_step: bool = True) -> dict:
    """DDPG's losses (paper Algorithm 2) and their gradients, per member: the
    critic's squared TD(0) error against ``y = r + γ·(1 − terminated)·Q'(s', μ'(s'))``
    and the actor's ``−Q(s, μ(s))``, whose gradient reaches the actor through the
    critic but not the critic (as TorchRL's ``DDPGLoss``), both read from the
    weights before either step. Writes the gradients (scaled by ``weight``, as
    :func:`dqn_update`) into ``critic.grad`` and ``actor.grad``; returns the
    critic's TD errors and the actor's ``Q(s, μ(s))``, ``[M, B]`` each.

    ``cfg.preactivation_penalty`` (λ ≥ 0, not in the paper) adds ``λ·z²`` to the
    actor's loss, ``z`` being the actor's output before its tanh: a saturated actor
    (``|a| → 1``) gets no gradient through the tanh, and the penalty pulls it back.
    With ``cfg.preactivation_threshold`` z₀ > 0 it is ``λ·max(|z| − z₀, 0)²``
    (:func:`models.preactivation_excess`): free up to ``|a| = tanh z₀``.

    TD3's fixes (Fujimoto et al. 2018; TorchRL's ``TD3Loss``), each optional:
    ``critic2`` (twin critics: both regress to ``y`` with ``min(Q1', Q2')`` in it,
    the actor follows ``Q1``); ``cfg.target_noise`` (target policy smoothing:
    ``μ'(s')`` plus Gaussian noise of that standard deviation, clipped to
    ``±cfg.target_noise_clip``, drawn from ``generator``); ``actor_step=False``
    (the delayed actor: the critics learn, the actor gets no gradient)."""
    obs = batch["observation"]
    with torch.no_grad():
        next_action = actor_target(batch["next_features"])
        noise = getattr(cfg, "target_noise", 0.0)
        if noise:
            clip = cfg.target_noise_clip
            eps = torch.randn(next_action.shape, generator=generator, device=next_action.device)
            next_action = (next_action + (noise * eps).clamp(-clip, clip)).clamp(-1.0, 1.0)
        next_input = torch.cat([batch["next_observation"], next_action], -1)
        next_q = critic_target(next_input)
        if critic2 is not None:
            next_q = torch.minimum(next_q, critic2_target(next_input))
        y = batch["reward"].squeeze(-1) + discount(batch, cfg) * (1.0 - batch["terminated"].squeeze(-1)) * next_q.squeeze(-1)
        scale = (weight[:, None] / obs.shape[1]).unsqueeze(-1)  # the mean over the batch, [M, 1, 1]
        taken = torch.cat([obs, batch["action"]], -1)
        out = {"actor_q": None}  # None on a delayed actor's off-step
        for name, net in (("td_error", critic), ("td_error2", critic2)):
            if net is not None:
                cache: list = []
                d = net(taken, cache) - y.unsqueeze(-1)
                net.backward(cache, 2.0 * d * scale)
                out[name] = d.squeeze(-1)
        if actor_step:
            actor_cache, critic_cache = [], []
            action = actor(batch["features"], actor_cache)
            q = critic(torch.cat([obs, action], -1), critic_cache)
            d_input = critic.backward(critic_cache, (-scale).expand_as(q), grads=False, input_grad=True)
            penalty = getattr(cfg, "preactivation_penalty", 0.0)
            threshold = getattr(cfg, "preactivation_threshold", 0.0)
            d_pre = 2.0 * penalty * models.preactivation_excess(actor_cache[-2], threshold) * scale if penalty else None
            actor.backward(actor_cache, d_input[..., obs.shape[-1]:], d_pre=d_pre)
            out["actor_q"] = q.squeeze(-1)
        return out


def losses(update: dict, cfg) -> dict[str, torch.Tensor]:
    """The losses of an update (what :func:`dqn_update` or :func:`ddpg_update`
    returned), per member ``[M]``, as TorchRL's losses name them: computed only
    for a log row, not at every update."""
    if "actor_q" in update:  # DDPG's
        out = {"loss_value": update["td_error"].square().mean(-1)}
        if "td_error2" in update:
            out["loss_value2"] = update["td_error2"].square().mean(-1)
        if update["actor_q"] is not None:  # not on a delayed actor's off-step
            out["loss_actor"] = -update["actor_q"].mean(-1)
        return out
    return {"loss": LOSSES[cfg.loss][0](update["td_error"]).mean(-1)}


def linear_schedule(start: float, end: float, episodes: torch.Tensor, over: int) -> torch.Tensor:
    """The exploration level after ``episodes`` finished episodes: linear from
    ``start`` to ``end`` over ``over`` episodes, then ``end`` (TorchRL's
    ``EGreedyModule`` and ``AdditiveGaussianModule`` annealing)."""
    return start + (end - start) * (episodes.double() / over).clamp(max=1.0)


# -- one side's learner ---------------------------------------------------------------------
class StackedLearner:
    """One side's learner for every member of a population, stacked: DQN (a
    Q-network, ε-greedy; paper Algorithm 1) or DDPG (an actor and a critic,
    Gaussian action noise; Algorithm 2), with target networks, optimisers and
    replay memories, one row per member.

    ``mcfg``: the model config (plain attributes); ``n_actions``: the action
    set's size for DQN (1 for DDPG); ``seeds``: member ``m`` starts from the
    weights ``torch.manual_seed(seeds[m])`` gives the plain networks, as a
    standalone run of that seed does. The policy network reads the observation
    columns ``models.features_of(mcfg)``; DDPG's critic reads all of them.
    ``uneven``: the memories may store for some members only (:class:`StackedReplay`)."""

    def __init__(self, mcfg: SimpleNamespace, n_actions: int, seeds, device, uneven: bool = False):
        c, M, dev = mcfg, len(seeds), device
        self.mcfg, self.algorithm = c, c.algorithm
        self.features = models.features_of(vars(c))
        self._columns = None if self.features is None else list(self.features)
        n_features = N_OBS if self.features is None else len(self.features)
        self.n_actions = n_actions
        self.architecture = models.architecture(vars(c), N_OBS, n_actions)
        if self.algorithm == "dqn":  # a dueling Q-network's last layer gives V and the n advantages
            self.net = StackedMLP(M, n_features, n_actions + int(getattr(c, "dueling", False)), c.hidden,
                                  c.activation, device=dev)
            self.nets = {"q": self.net}
        else:
            self.net = StackedMLP(M, n_features, 1, c.actor_hidden, c.activation, squash=True, device=dev)
            self.critic = StackedMLP(M, N_OBS + 1, 1, c.hidden, c.activation, device=dev)
            self.nets = {"actor": self.net, "critic": self.critic}
            if getattr(c, "twin_critics", False):  # TD3's second critic
                self.nets["critic2"] = StackedMLP(M, N_OBS + 1, 1, c.hidden, c.activation, device=dev)
        for m, seed in enumerate(seeds):
            torch.manual_seed(seed)
            self.net.load_member(m, models.policy_network(self.architecture))
            if self.algorithm == "ddpg":
                self.critic.load_member(m, models.critic_network(N_OBS, 1, c.hidden, c.activation))
                if "critic2" in self.nets:  # drawn after the others, which stay a plain DDPG's
                    self.nets["critic2"].load_member(m, models.critic_network(N_OBS, 1, c.hidden, c.activation))
        self.targets = {k: net.copy() for k, net in self.nets.items()}
        if self.algorithm == "dqn":
            self.optimisers = {"q": Adam(self.net, c.lr)}
        else:
            self.optimisers = {"actor": Adam(self.net, c.actor_lr),
                               **{k: Adam(self.nets[k], c.critic_lr) for k in self.nets if k != "actor"}}
        self.updates = 0  # gradient steps taken (TD3's delayed actor steps every model.policy_delay-th)
        fields = {"observation": N_OBS, "next_observation": N_OBS, "action": 1, "reward": 1, "terminated": 1}
        self.window = None
        if getattr(c, "n_step", 1) > 1:  # n-step returns: a slot stores 0 to n transitions a step
            self.window = NStepWindow(M, c.n_step, c.gamma, N_OBS, 1, dev)
            fields["discount"] = 1
            uneven = True
        self.replay = StackedReplay(M, c.buffer_size, fields, dev, uneven=uneven)

    def policy_input(self, obs: torch.Tensor) -> torch.Tensor:
        """The columns of ``obs`` the policy network reads."""
        return obs if self._columns is None else obs[..., self._columns]

    def level(self, episodes: torch.Tensor) -> torch.Tensor:
        """Every slot's exploration level (ε or σ) after ``episodes`` finished training episodes."""
        c = self.mcfg
        if self.algorithm == "dqn":
            return linear_schedule(c.eps_init, c.eps_end, episodes, c.eps_annealing_episodes).float()
        return linear_schedule(c.sigma_init, c.sigma_end, episodes, c.noise_annealing_episodes).float()

    def greedy(self, obs: torch.Tensor, net: StackedMLP | None = None) -> torch.Tensor:
        """Every slot's greedy action for its observation ``[S, 7]`` (``net``: another
        policy network of this shape, such as a past snapshot): ``[S]`` integers for
        DQN, ``[S, 1]`` in (−1, 1) for DDPG."""
        out = (net or self.net)(self.policy_input(obs).unsqueeze(1)).squeeze(1)
        return q_values(out, self.mcfg).argmax(-1) if self.algorithm == "dqn" else out

    def act(self, obs: torch.Tensor, level: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """Every slot's exploring action: ε-greedy (DQN) or the actor's plus Gaussian noise of
        standard deviation σ, clipped to [−1, 1] (DDPG), ``level`` being ε or σ per slot."""
        out = self.net(self.policy_input(obs).unsqueeze(1)).squeeze(1)  # [S, n_actions]
        S = out.shape[0]
        if self.algorithm == "dqn":
            u = torch.rand((2, S), generator=generator, device=out.device)
            random_action = (u[1] * self.n_actions).long().clamp(max=self.n_actions - 1)
            return torch.where(u[0] < level, random_action, q_values(out, self.mcfg).argmax(-1))
        noise = torch.randn((S, 1), generator=generator, device=out.device)
        return (out + level[:, None] * noise).clamp(-1.0, 1.0)

    def store(self, obs, next_obs, action, reward, terminated, mask=None, ended=None) -> None:
        """Every slot's transition (reward scaled by ``model.reward_scale``); with ``mask``
        only the slots where it is true store theirs. With ``model.n_step > 1`` the step
        goes through the :class:`NStepWindow` (``ended``: ``[M]`` booleans, the games that
        ended with this step, the time-out included) and the transitions it completes are stored."""
        reward = reward * self.mcfg.reward_scale
        if self.window is None:
            self.replay.add(mask=mask, observation=obs, next_observation=next_obs, action=action.reshape(-1, 1),
                            reward=reward.unsqueeze(-1), terminated=terminated.unsqueeze(-1))
            return
        if ended is None or mask is not None:
            raise ValueError("an n-step learner stores every slot's step with the games that ended (ended=...)")
        for rows, fields in self.window.push(obs, action.to(torch.float32), reward.to(torch.float32), next_obs,
                                             terminated, ended):
            self.replay.add(mask=rows, **fields)

    def ready(self) -> torch.Tensor | bool:
        """Whether each slot's memory holds enough to learn from (``model.learning_starts``): a
        bool, or ``[M]`` booleans for memories that fill unevenly (self-play's, n-step ones)."""
        return self.replay.holds(max(self.mcfg.learning_starts, self.mcfg.batch_size))

    def update(self, generator: torch.Generator, weight: torch.Tensor, rows: torch.Tensor | None = None) -> dict:
        """One gradient step of every slot whose ``weight`` is 1 (a slot of weight 0 gets no
        gradient); with ``rows`` (``[M]`` booleans) only those slots' optimisers and
        targets step, the others' change in nothing. Returns what its update function
        returned."""
        c = self.mcfg
        batch = self.replay.sample(c.batch_size, generator)
        batch["features"] = self.policy_input(batch["observation"])
        batch["next_features"] = self.policy_input(batch["next_observation"])
        actor_step = True
        if self.algorithm == "dqn":
            out = dqn_update(self.net, self.targets["q"], batch, c, weight)
        else:
            actor_step = self.updates % getattr(c, "policy_delay", 1) == 0
            out = ddpg_update(self.net, self.critic, self.targets["actor"], self.targets["critic"], batch, c, weight,
                              critic2=self.nets.get("critic2"), critic2_target=self.targets.get("critic2"),
                              generator=generator, actor_step=actor_step)
        self.updates += 1
        for k, o in self.optimisers.items():
            if k == "actor" and not actor_step:
                continue  # TD3's delayed actor: no gradient this step
            clip_per_member(self.nets[k], c.max_grad_norm)
            o.step(rows)
            if actor_step:  # TD3 moves the targets with the actor (every step without a delay)
                soft_update(self.targets[k], self.nets[k], c.tau, rows)
        return out

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the slots ``idx``: weights, targets, Adam's moments, memories."""
        for k, net in self.nets.items():
            net.keep(idx)
            self.targets[k].keep(idx)
            self.optimisers[k].keep(idx)
        self.replay.keep(idx)
        if self.window is not None:
            self.window.keep(idx)

    def export(self, slot: int, flat: torch.Tensor | None = None) -> nn.Module:
        """The plain policy network (the format of every checkpoint) with the weights of
        ``slot`` (or of ``flat``, one row of a policy network's parameters)."""
        net = models.policy_network(self.architecture)
        if flat is None:
            return self.net.export_member(slot, net).eval()
        row = self.net.copy()
        row.flat = flat.reshape(1, -1).clone()
        row._views()
        return row.export_member(0, net).eval()

    def state_dict(self) -> dict:
        return {"nets": {k: n.state_dict() for k, n in self.nets.items()},
                "targets": {k: n.state_dict() for k, n in self.targets.items()},
                "optimisers": {k: o.state_dict() for k, o in self.optimisers.items()},
                "replay": self.replay.state_dict(), "updates": self.updates,
                **({"window": self.window.state_dict()} if self.window is not None else {})}

    def load_state_dict(self, state: dict) -> None:
        for k, n in self.nets.items():
            n.load_state_dict(state["nets"][k])
            self.targets[k].load_state_dict(state["targets"][k])
            self.optimisers[k].load_state_dict(state["optimisers"][k])
        self.replay.load_state_dict(state["replay"])
        self.updates = state.get("updates", 0)
        if self.window is not None:
            self.window.load_state_dict(state["window"])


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
        self.gen = {k: torch.Generator(device=dev).manual_seed(self.seed * 7919 + i)
                    for i, k in enumerate(("env", "explore", "sample"))}
        self.env = BatchedDogSheepEnv(games=self.params, device=dev, seed=self.seed)
        n_actions = int(self.env.full_action_spec_unbatched["sheep", "action"].space.n) if self.algorithm == "dqn" else 1
        self.sheep = StackedLearner(c, n_actions, [cfg.seed for cfg in self.cfgs], dev)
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
        self.best: dict[int, dict] = {}  # budget.select_best: each member's best evaluated policy so far
        self.slots = list(range(M))  # the member in each slot of the stacked tensors (see _compact)

    def _prepare(self) -> dict | None:
        """The saved state to resume, if any, after refusing to overwrite anything not asked to."""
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
            "update_credit": self.update_credit,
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
        self.sheep.keep(idx)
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
        self._active_mask = torch.tensor([self.active[m] for m in self.slots], dtype=torch.float32,
                                         device=self.device)

    def _dog(self) -> torch.Tensor:
        """Eq. 11's dog, in every game at once."""
        _, dtheta = self.env.relative_state()
        rule = scripted_dog_fraction if self.params[0].dog_action == "continuous" else scripted_dog_discrete
        return rule(dtheta, self.env.params, torch_ops())

    def _update(self) -> dict:
        """One gradient step of every member; returns what its update function returned."""
        return self.sheep.update(self.gen["sample"], self._active_mask)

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
        last = None
        ready = self.sheep.ready()
        if ready.all() if torch.is_tensor(ready) else ready:
            self.update_credit += c.updates_per_frame
            n = int(self.update_credit)
            self.update_credit -= n
            for _ in range(n):
                last = self._update()
            self.updates += n
        self._losses = last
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
            if self._losses is not None:
                slot = self.slots.index(m)
                scalars.update({f"train/{k}": float(v[slot]) for k, v in losses(self._losses, self.mcfg).items()})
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
