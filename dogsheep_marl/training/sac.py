"""SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications"), as a loss over
stacked actors, twin critics and each member's entropy temperature.

Not a paper model (the paper has DQN and DDPG): the maximum-entropy actor-critic with the
automatic temperature, without a value network (TorchRL's ``SACLoss`` without
``value_network``, its "v2"; ``tests/test_sac.py`` holds the losses and their gradients
equal to it at one member).

The actor reads the observation features and gives a mean ``μ(s)`` and a log standard
deviation ``ℓ(s)`` (a :class:`~.networks.StackedMLP` of two outputs, no squash), the
log-std clamped to ``[LOG_STD_MIN, LOG_STD_MAX] = [−5, 2]`` (TorchRL's default extractor
has no clamp; −5 and 2 are CleanRL's), ``σ = exp(clamp(ℓ))``. A reparameterised action
is ``a = tanh(u)``, ``u = μ + σ·ε``, ``ε ~ N(0, 1)`` drawn with the batch
(:meth:`SAC.add_draws`, the batch's generator, so an update is deterministic given it);
its log-density has the tanh's change of variables:

    log π(a|s) = log N(u; μ, σ) − log(1 − tanh(u)²)

(the last term written stably as ``2·(log 2 − u − softplus(−2u))``). With twin critics
``Q1``, ``Q2``, their targets ``Q1'``, ``Q2'`` and ``α = exp(log α)`` (each member's own,
a learnable scalar):

* the critics' loss ``loss_qvalue = mean_B Σ_i (Q_i(s, a_taken) − y)²``, with the soft
  TD(0) target (no gradient; ``a' = tanh(μ(s') + σ(s')·ε')``, drawn from the *current*
  actor, as TorchRL's is)

      y = r + γ·(1 − terminated)·( min_i Q_i'(s', a') − α·log π(a'|s') );

* the actor's ``loss_actor = mean_B ( α·log π(a|s) − min_i Q_i(s, a) )``, ``a`` the
  reparameterised action at ``s``: its gradient reaches the actor through ``a`` and
  ``log π``, the critics' weights and ``α`` read as constants;
* the temperature's ``loss_alpha = mean_B −log α·(log π(a|s) + H̄)`` (``log π`` detached),
  ``H̄ = model.target_entropy`` (−1: minus the action's dimension, the paper's heuristic).

All three are read from the weights before any steps; every network (and ``log α``)
steps at every update, then the critics' targets move by ``τ``. ``log α`` goes through
the learner's per-member gradient clip and :class:`~.optim.MemberAdam` like a network
(``model.alpha_lr``); it has a target copy, as every learner network has, that nothing
reads.

While training a member acts by a draw from its policy (``tanh(μ + σ·ε)``, the level a
constant 1: there is no schedule, the entropy term keeps the policy exploring); its greedy
action is ``tanh(μ(s))``, and its checkpoint is the plain actor network
(:func:`.models.actor_network`) holding the mean's row of the actor's last layer.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ..rules import N_OBS
from . import models
from .dqn import discount
from .networks import StackedMLP

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
MEAN = slice(0, 1)  # the actor's output that is the mean (the log-std's is the other)


class StackedScalar:
    """One learnable number per member (SAC's ``log α``), with the interface of a
    :class:`~.networks.StackedMLP` that the learner and :class:`~.optim.MemberAdam` use:
    :attr:`params` (one tensor ``[M, 1, 1]``), :attr:`flat`, :meth:`leaf`, :meth:`copy`,
    :meth:`keep`, the state."""

    def __init__(self, members: int, value: float = 0.0, device="cpu"):
        self.params = [torch.full((members, 1, 1), float(value), device=device)]

    @staticmethod
    def param_shapes() -> list[tuple[int, int]]:
        return [(1, 1)]

    @property
    def members(self) -> int:
        return self.params[0].shape[0]

    @property
    def flat(self) -> torch.Tensor:
        """Each member's number as a row, ``[M, 1]`` (a copy)."""
        return self.params[0].reshape(-1, 1).clone()

    @flat.setter
    def flat(self, value: torch.Tensor) -> None:
        self.params = [value.reshape(-1, 1, 1).clone()]

    @property
    def value(self) -> torch.Tensor:
        """Each member's number, ``[M]``."""
        return self.params[0].reshape(-1)

    def leaf(self) -> list[torch.Tensor]:
        return [p.detach().requires_grad_(True) for p in self.params]

    def copy(self) -> "StackedScalar":
        other = object.__new__(StackedScalar)
        other.params = [p.clone() for p in self.params]
        return other

    def keep(self, idx: torch.Tensor) -> None:
        self.params = [p[idx].contiguous() for p in self.params]

    def state_dict(self) -> dict:
        return {"flat": self.flat}

    def load_state_dict(self, state: dict) -> None:
        self.params[0].copy_(state["flat"].reshape(self.params[0].shape))


def mean_log_std(out: torch.Tensor, log_std_min: float = LOG_STD_MIN) -> tuple[torch.Tensor, torch.Tensor]:
    """The actor's last layer ``[..., 2]`` as the mean and the log-std clamped to
    ``[log_std_min, LOG_STD_MAX]``, ``[..., 1]`` each."""
    return out[..., :1], out[..., 1:].clamp(log_std_min, LOG_STD_MAX)


def squashed_sample(out: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The reparameterised action ``tanh(μ + σ·ε)`` ``[..., 1]`` and its log-density ``[...]``
    (the module docstring's, the tanh's log-det included) for the actor's last layer ``out``
    and standard normal draws ``noise``."""
    mean, log_std = mean_log_std(out)
    u = mean + log_std.exp() * noise
    log_normal = -0.5 * noise.square() - log_std - 0.5 * math.log(2 * math.pi)
    log_det = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))  # log(1 − tanh(u)²)
    return torch.tanh(u), (log_normal - log_det).sum(-1)


def sac_loss(nets: dict, targets: dict, weights: dict[str, list[torch.Tensor]], batch: dict, cfg) -> dict:
    """Each member's losses ``[M]``: ``loss_qvalue``, ``loss_actor``, ``loss_alpha`` (module
    docstring); plus the first critic's TD errors ``td_error`` ``[M, B]`` (detached), the
    members' ``alpha`` ``[M]`` and the policy's entropy estimate ``entropy`` ``[M]``
    (``−mean log π``). ``nets``: ``actor``, ``critic``, ``critic2``, ``log_alpha``;
    ``targets``: the critics' by the same names; ``weights``: the leaves the gradients flow
    into. The draws ``batch["noise"]`` and ``batch["next_noise"]`` ``[M, B, 1]``: the
    actor's at ``s`` and at ``s'`` (:meth:`SAC.add_draws`)."""
    obs = batch["observation"]
    log_alpha = weights["log_alpha"][0].reshape(-1)  # [M]
    alpha = log_alpha.detach().exp()
    with torch.no_grad():
        next_action, next_log_prob = squashed_sample(nets["actor"](batch["next_features"]), batch["next_noise"])
        next_input = torch.cat([batch["next_observation"], next_action], -1)
        next_q = torch.minimum(targets["critic"](next_input), targets["critic2"](next_input)).squeeze(-1)
        next_v = next_q - alpha[:, None] * next_log_prob
        y = batch["reward"].squeeze(-1) + discount(batch, cfg) * (1.0 - batch["terminated"].squeeze(-1)) * next_v
    taken = torch.cat([obs, batch["action"]], -1)
    d1 = nets["critic"](taken, weights["critic"]).squeeze(-1) - y
    d2 = nets["critic2"](taken, weights["critic2"]).squeeze(-1) - y
    out = {"loss_qvalue": (d1.square() + d2.square()).mean(-1), "td_error": d1.detach()}
    action, log_prob = squashed_sample(nets["actor"](batch["features"], weights["actor"]), batch["noise"])
    q_input = torch.cat([obs, action], -1)
    q = torch.minimum(nets["critic"](q_input), nets["critic2"](q_input)).squeeze(-1)  # the critics as constants
    out["loss_actor"] = (alpha[:, None] * log_prob - q).mean(-1)
    out["loss_alpha"] = (-log_alpha[:, None] * (log_prob.detach() + cfg.target_entropy)).mean(-1)
    out["alpha"], out["entropy"] = alpha, -log_prob.detach().mean(-1)
    return out


class SAC:
    """SAC's part of a :class:`~.learner.StackedLearner` (module docstring): an actor of a
    mean and a log-std, twin critics, each member's ``log α``, exploration by the policy's
    own draws, :func:`sac_loss`. ``c``: the model config; ``n_features``: the actor's inputs
    (the critics read every observation column and the action)."""

    log_std_min = LOG_STD_MIN  # the log-std's floor (PPO's continuous one: model.log_std_min)
    discrete = False  # acts by a number in [-1, 1]

    def __init__(self, c, n_features: int, n_actions: int, members: int, device):
        self.c = c
        critic = lambda: StackedMLP(members, N_OBS + 1, 1, c.hidden, c.activation, device=device)  # noqa: E731
        self.nets = {"actor": StackedMLP(members, n_features, 2, c.actor_hidden, c.activation, device=device),
                     "critic": critic(), "critic2": critic(),
                     "log_alpha": StackedScalar(members, math.log(c.alpha_init), device)}
        self.lrs = {"actor": c.actor_lr, "critic": c.critic_lr, "critic2": c.critic_lr, "log_alpha": c.alpha_lr}
        self.policy = "actor"
        self.n_features = n_features

    def init_member(self, m: int, architecture: dict) -> None:
        """Member ``m``'s initial weights, as plain networks the seed gives: the actor (an MLP
        of two outputs), then the two critics; ``log α = log model.alpha_init``."""
        c = self.c
        self.nets["actor"].load_member(m, models.mlp(self.n_features, 2, c.actor_hidden, c.activation))
        for k in ("critic", "critic2"):
            self.nets[k].load_member(m, models.critic_network(N_OBS, 1, c.hidden, c.activation))

    def export_member(self, actor: StackedMLP, m: int, net: nn.Module) -> nn.Module:
        """The plain actor network ``net`` (:func:`.models.policy_network`, a tanh output)
        with member ``m``'s weights, its last layer the mean's row: its output is
        :meth:`greedy`'s action (and a Fourier matrix: PPO's actor with ``model.actor_fourier``)."""
        return actor.export_member(m, net, outputs=MEAN)

    def level(self, episodes: torch.Tensor) -> torch.Tensor:
        """A constant 1 (no schedule): the exploring action is the policy's own draw."""
        return torch.ones(episodes.shape, dtype=torch.float32, device=episodes.device)

    def greedy(self, out: torch.Tensor) -> torch.Tensor:
        """``tanh`` of the mean (the actor's first output)."""
        return torch.tanh(out[..., :1])

    def explore(self, policy_out, obs: torch.Tensor, level: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """A draw ``tanh(μ + level·σ·ε)`` (level 1: the policy's)."""
        mean, log_std = mean_log_std(policy_out(), self.log_std_min)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device)
        scale = level.reshape(level.shape + (1,) * (mean.dim() - level.dim()))
        return torch.tanh(mean + scale * log_std.exp() * noise)

    def add_draws(self, batch: dict, generator: torch.Generator) -> None:
        """The reparameterised actions' standard normal draws, at ``s'`` then at ``s``."""
        shape, dev = batch["action"].shape, batch["action"].device
        batch["next_noise"] = torch.randn(shape, generator=generator, device=dev)
        batch["noise"] = torch.randn(shape, generator=generator, device=dev)

    def stepping(self, updates: int) -> tuple[list[str], bool]:
        """Every network and ``log α`` steps at every update, and the targets move."""
        return list(self.nets), True

    def loss(self, nets: dict, targets: dict, weights: dict, batch: dict, step: bool) -> dict:
        return sac_loss(nets, targets, weights, batch, self.c)
