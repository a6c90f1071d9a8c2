"""PPO (Schulman et al. 2017, "Proximal Policy Optimization Algorithms"), on-policy, with the
clipped surrogate and GAE, over stacked actors and value networks.

Not a paper model (the paper has DQN and DDPG). Each member fills its own rollout of
``model.rollout_steps`` frames with its current policy (:class:`~.rollout.RolloutStorage`,
not the replay), computes its GAE advantages ``A_t`` and value targets ``R_t`` on it
(TorchRL's functional ``generalized_advantage_estimate``; ``model.gamma``, ``model.gae_lambda``),
then takes ``model.epochs`` passes over it in minibatches of ``model.batch_size`` frames (each
member its own random order), one gradient step per minibatch, and clears it. In a minibatch,
with ``log π_old`` the log-probability of the taken action under the weights that acted and
``Â`` the advantage, standardised over the minibatch when ``model.normalize_advantage``
(``(A − mean) / (std + 1e-8)``, each member's own):

    ρ = exp(log π(a|s) − log π_old(a|s))
    loss_objective = −mean_B min(ρ·Â, clip(ρ, 1 − ε, 1 + ε)·Â)          (ε = model.clip_epsilon)
    loss_critic    = c_V · mean_B (V(s) − R)²                          (c_V = model.value_coef)
    loss_entropy   = −c_H · mean_B H[π(·|s)]                           (c_H = model.entropy_coef)

(TorchRL's ``ClipPPOLoss`` with ``loss_critic_type="l2"``, whose ``distance_loss`` has no ½,
``critic_coeff = c_V``, ``entropy_coeff = c_H``; the clip is on the log-ratio,
``clamp(log ρ, log(1 − ε), log(1 + ε))``, as TorchRL's: the same numbers.
``tests/test_ppo.py`` holds the losses and their gradients equal to it at one member.)
The actor and the value network are separate networks (no shared trunk), each with its own
Adam (``model.actor_lr``, ``model.critic_lr``) and its own per-member gradient clip
(``model.max_grad_norm``), so ``c_V`` scales only the value network's gradient.

**Two entries, one class.** PPO serves both kinds of action set, and the learner's registry
says per algorithm whether it acts by an index (``discrete``, what the config checks and a
checkpoint's network is built from), so there are two names: ``ppo`` (:class:`PPO`, the
discrete sets ``attenuated``, ``fixed``, ``discrete``: a categorical policy over the set, its
logits the actor's output; greedy = argmax; its checkpoint is the plain discrete network, a
Q-network's shape whose outputs are the logits) and ``ppo_continuous``
(:class:`PPOContinuous`, the continuous set: a **tanh-squashed** Gaussian,
``a = tanh(u)``, ``u ~ N(μ(s), σ(s))``, the actor of two outputs, mean and log-std clamped to
``[−5, 2]``, as SAC's). Tanh rather than a clipped Gaussian because (1) the learner stores the
action the env received and computes ``log π_old`` from it; a clipped action loses the
Gaussian draw it came from, a tanh one does not (``u = atanh(a)``); (2) the greedy action
``tanh(μ)`` is then exactly the checkpoint's plain actor network (a tanh output), as SAC's.
Its log-density has the tanh's change of variables, as SAC's:
``log π(a|s) = log N(u; μ, σ) − log(1 − tanh(u)²)``, ``u = atanh(clamp(a, ±(1 − 1e-6)))``.
A saturated action (``tanh(μ)`` within 1e-6 of ±1) is stored as that edge, so its ``u`` is lost
and may lie many σ from the mean: the ratio ``ρ`` of two such densities can pass ``e^88``, where
``exp`` overflows and the step's gradient is NaN (a network started from an imitation whose dash
saturates, ``model.init_actor``, at a small ``model.log_std_min``). So the unclipped term reads
``ρ`` as at most ``e^20`` (``LOG_RATIO_MAX``); below that the loss is TorchRL's.
Its entropy has no closed form; the bonus uses the Gaussian's, ``½ + ½·log 2π + log σ``
(the entropy of ``u``, not of ``a``; TorchRL's ``ClipPPOLoss`` would take a one-sample
Monte-Carlo estimate of the squashed one: the test gives TorchRL's ``TanhNormal`` this
entropy to compare).

**Options of the continuous one** (each off by default): ``model.init_actor`` (with
``model.observation``, ``model.actor_fourier``: :class:`~.schema.ActorOptions`, DDPG's) starts the
mean's row from a saved sheep's network and the log-std's at ``model.init_log_std`` in every state;
``model.log_std_min`` lowers the log-std's floor (SAC's −5); ``model.target_kl`` (both kinds) stops
a member's steps in an iteration once its ``kl_approx`` on a minibatch, before that minibatch's
step, passes it (the learner's ``_update_rollout``). docs/training.md, *η = 4.5*.

**In the learner.** The run loop calls ``store`` each frame and ``update`` once for each
update owed when ``ready()``. For PPO ``ready()`` is each member's rollout being full and one
``update`` is the whole thing: GAE, every epoch's minibatch steps, the clear; its losses are
the means over its minibatch steps. ``model.updates_per_frame`` must be 1 (one ``update`` at
the frame a rollout fills; the config refuses another value) and ``buffer_size``,
``learning_starts``, ``tau`` and ``n_step`` mean nothing to it (``n_step`` must be 1). While
training a member acts by a draw from its policy (the level a constant 1, no schedule).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ..rules import N_OBS
from . import models
from .init_actor import initial_actor
from .networks import StackedMLP
from .sac import LOG_STD_MIN, MEAN, SAC, mean_log_std

SQUASH_EDGE = 1.0 - 1e-6  # a stored tanh action is read back through atanh within ±this
LOG_RATIO_MAX = 20.0  # ρ is read as at most e^20: beyond, exp overflows and the step's gradient is NaN


def log_prob_entropy(out: torch.Tensor, action: torch.Tensor, discrete: bool,
                     log_std_min: float = LOG_STD_MIN) -> tuple[torch.Tensor, torch.Tensor]:
    """The log-probability of ``action`` ``[..., 1]`` (an index for a discrete set, else a
    number in (−1, 1)) under the policy whose actor's last layer is ``out``, and the policy's
    entropy (the module docstring's), ``[...]`` each."""
    if discrete:
        logp = F.log_softmax(out, -1)
        taken = logp.gather(-1, action.long()).squeeze(-1)
        return taken, -(logp.exp() * logp).sum(-1)
    mean, log_std = mean_log_std(out, log_std_min)
    u = torch.atanh(action.clamp(-SQUASH_EDGE, SQUASH_EDGE))
    z = (u - mean) / log_std.exp()
    log_normal = -0.5 * z.square() - log_std - 0.5 * math.log(2 * math.pi)
    log_det = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))  # log(1 − tanh(u)²)
    entropy = 0.5 + 0.5 * math.log(2 * math.pi) + log_std
    return (log_normal - log_det).sum(-1), entropy.sum(-1)


def ppo_loss(nets: dict, weights: dict[str, list[torch.Tensor]], batch: dict, cfg, discrete: bool,
             log_std_min: float = LOG_STD_MIN) -> dict:
    """Each member's losses ``[M]``: ``loss_objective`` (the clipped surrogate), ``loss_critic``
    (the value loss), ``loss_entropy`` (the entropy bonus), the module docstring's; plus, detached,
    ``entropy``, ``clip_fraction`` and ``kl_approx`` (``mean(log π_old − log π)``) ``[M]``.
    ``batch`` (``[M, B, ·]``): ``features`` (the actor's input), ``observation`` (the value
    network's), ``action``, ``log_prob`` (``log π_old``), ``advantage`` (as the loss uses it:
    standardised already where it is) and ``value_target``. ``log_std_min``: the continuous
    policy's log-std floor (:attr:`PPO.log_std_min`)."""
    out = nets["actor"](batch["features"], weights["actor"])
    log_prob, entropy = log_prob_entropy(out, batch["action"], discrete, log_std_min)
    log_weight = log_prob - batch["log_prob"]
    adv = batch["advantage"]
    eps = torch.tensor(float(cfg.clip_epsilon))
    clipped = log_weight.clamp(float(torch.log1p(-eps)), float(torch.log1p(eps)))
    gain = torch.minimum(log_weight.clamp(max=LOG_RATIO_MAX).exp() * adv, clipped.exp() * adv)
    value = nets["value"](batch["observation"], weights["value"]).squeeze(-1)
    return {"loss_objective": -gain.mean(-1),
            "loss_critic": cfg.value_coef * (value - batch["value_target"]).square().mean(-1),
            "loss_entropy": -cfg.entropy_coef * entropy.mean(-1),
            "entropy": entropy.detach().mean(-1),
            "clip_fraction": (clipped != log_weight).to(adv.dtype).mean(-1).detach(),
            "kl_approx": (batch["log_prob"] - log_prob).detach().mean(-1)}


class PPO:
    """PPO's part of a :class:`~.learner.StackedLearner` for a discrete action set (module
    docstring): a categorical actor over the set, a value network, exploration by the policy's
    own draws, :func:`ppo_loss`; learned from a rollout (``on_policy``), not a replay.
    ``c``: the model config; ``n_features``: the actor's inputs (the value network reads
    every observation column)."""

    discrete = True    # acts by an index of the discrete set
    on_policy = True   # the learner keeps a RolloutStorage and update() is a whole PPO iteration

    def __init__(self, c, n_features: int, n_actions: int, members: int, device):
        self.c, self.n_features = c, n_features
        self.n_out = n_actions if self.discrete else 2  # the logits, or the mean and the log-std
        self.nets = {"actor": StackedMLP(members, n_features, self.n_out, c.actor_hidden, c.activation, device=device,
                                         fourier=getattr(c, "actor_fourier", None)),
                     "value": StackedMLP(members, N_OBS, 1, c.hidden, c.activation, device=device)}
        self.lrs = {"actor": c.actor_lr, "value": c.critic_lr}
        self.policy = "actor"

    def init_member(self, m: int, architecture: dict) -> None:
        """Member ``m``'s initial weights, as plain networks the seed gives: the actor, then the value network."""
        c = self.c
        actor = models.fourier_fed(getattr(c, "actor_fourier", None), models.mlp)
        self.nets["actor"].load_member(m, actor(self.n_features, self.n_out, c.actor_hidden, c.activation))
        self.nets["value"].load_member(m, models.mlp(N_OBS, 1, c.hidden, c.activation))

    def level(self, episodes: torch.Tensor) -> torch.Tensor:
        """A constant 1 (no schedule): the exploring action is the policy's own draw."""
        return torch.ones(episodes.shape, dtype=torch.float32, device=episodes.device)

    def greedy(self, out: torch.Tensor) -> torch.Tensor:
        """The most probable action (argmax of the logits)."""
        return out.argmax(-1)

    def explore(self, policy_out, obs: torch.Tensor, level: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """A draw from the categorical policy (the Gumbel-max trick on the logits, one uniform per action)."""
        logits = policy_out()
        u = torch.rand(logits.shape, generator=generator, device=logits.device).clamp_(min=1e-12)
        return (logits - torch.log(-torch.log(u))).argmax(-1)

    @property
    def log_std_min(self) -> float:
        """The continuous policy's log-std floor, ``model.log_std_min`` (SAC's −5 by default)."""
        return getattr(self.c, "log_std_min", LOG_STD_MIN)

    def evaluate(self, out: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The log-probability of ``action`` under the actor's last layer ``out`` (what a rollout stores)."""
        return log_prob_entropy(out, action, self.discrete, self.log_std_min)[0]

    def add_draws(self, batch: dict, generator: torch.Generator) -> None:
        """None: the loss draws nothing."""

    def stepping(self, updates: int) -> tuple[list[str], bool]:
        """Both networks step at every minibatch; there are no targets to move."""
        return list(self.nets), False

    def loss(self, nets: dict, targets: dict, weights: dict, batch: dict, step: bool) -> dict:
        return ppo_loss(nets, weights, batch, self.c, self.discrete, self.log_std_min)


class PPOContinuous(PPO):
    """PPO for the continuous set (``ppo_continuous``; module docstring): a tanh-squashed
    Gaussian actor of two outputs, the mean and the log-std; greedy ``tanh(μ)``; the checkpoint
    the plain actor network holding the mean's row (as SAC's)."""

    discrete = False  # acts by a number in [-1, 1]

    export_member = SAC.export_member

    def init_member(self, m: int, architecture: dict) -> None:
        """The plain networks the seed gives (:class:`PPO`'s); with ``model.init_actor`` the
        mean's row of member ``m``'s actor is then a saved sheep's network (:mod:`.init_actor`;
        its last layer is the pre-tanh output, the mean's) and the log-std's row a constant,
        ``model.init_log_std``, in every state (its weights 0): imitation pre-training, then PPO."""
        super().init_member(m, architecture)
        if self.c.init_actor is None:
            return
        actor = self.nets["actor"]
        actor.load_member(m, initial_actor(self.c.init_actor, architecture), outputs=MEAN)
        w, b = actor.layers()[-1]
        with torch.no_grad():
            w[m][:, 1].zero_()
            b[m, 0, 1] = self.c.init_log_std

    def greedy(self, out: torch.Tensor) -> torch.Tensor:
        """``tanh`` of the mean (the actor's first output)."""
        return torch.tanh(out[..., :1])

    def explore(self, policy_out, obs: torch.Tensor, level: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """A draw ``tanh(μ + σ·ε)`` (SAC's, at level 1)."""
        return SAC.explore(self, policy_out, obs, level, generator)
