"""DDPG (paper §5.3, Algorithm 2) and TD3, as losses over stacked actors and critics.

The critic regresses to the TD(0) target

    y = r + γ·(1 − terminated)·Q'(s', μ'(s'))

(its squared error, averaged over the member's batch: ``loss_value``) and the
actor maximises the critic's value of its action (``loss_actor = −Q(s, μ(s))``),
whose gradient reaches the actor through the critic but not the critic: the
actor's term reads the critic's weights as constants. Both are read from the
weights before either steps, as TorchRL's ``DDPGLoss`` does
(``tests/test_losses.py`` holds them equal).

Not in the paper, each optional:

* ``model.preactivation_penalty`` λ adds ``λ·excess(z)²`` to the actor's loss, ``z``
  its output before the tanh (:func:`.models.preactivation_excess`; with
  ``model.preactivation_threshold`` z₀ it is free up to ``|a| = tanh z₀``): a
  saturated actor gets no gradient through its tanh, and the penalty pulls it back
  (docs/training.md);
* TD3's fixes (Fujimoto et al. 2018; TorchRL's ``TD3Loss``): twin critics
  (``model.twin_critics``: both regress to ``y`` with ``min(Q1', Q2')`` in it, the
  actor follows ``Q1``), target policy smoothing (``model.target_noise``: ``μ'(s')``
  plus clipped Gaussian noise) and the delayed actor (``model.policy_delay``: on the
  other steps there is no actor loss, :func:`ddpg_loss`'s ``actor_step``);
* ``model.init_actor`` (``checkpoint:PATH``): the actor starts from a saved sheep's network
  (:mod:`.init_actor`: an imitation of the oracle, or a sheep of another speed ratio).
"""

from __future__ import annotations

import torch

from ..rules import N_OBS
from . import models
from .dqn import discount
from .exploration import gaussian_noise, linear_schedule
from .init_actor import initial_actor
from .networks import StackedMLP


def ddpg_loss(nets: dict[str, StackedMLP], targets: dict[str, StackedMLP], weights: dict[str, torch.Tensor],
              batch: dict, cfg, actor_step: bool = True) -> dict:
    """Each member's losses ``[M]``: ``loss_value`` (and ``loss_value2`` with twin critics)
    and, on an actor step, ``loss_actor`` (with the penalty, if any); plus the critic's
    TD errors ``td_error`` ``[M, B]`` (detached). ``nets`` and ``targets``: ``actor``,
    ``critic`` (and ``critic2``); ``weights``: the leaves the gradients flow into, by
    the same names (the actor's only on an actor step). Target policy smoothing reads
    standard normal draws ``batch["target_noise"]`` ``[M, B, 1]``, drawn with the batch."""
    obs = batch["observation"]
    with torch.no_grad():
        next_action = targets["actor"](batch["next_features"])
        noise = cfg.target_noise if "target_noise" in batch else 0.0  # drawn with the batch only for TD3's
        if noise:
            clip = cfg.target_noise_clip
            next_action = (next_action + (noise * batch["target_noise"]).clamp(-clip, clip)).clamp(-1.0, 1.0)
        next_input = torch.cat([batch["next_observation"], next_action], -1)
        next_q = targets["critic"](next_input)
        if "critic2" in nets:
            next_q = torch.minimum(next_q, targets["critic2"](next_input))
        y = batch["reward"].squeeze(-1) + discount(batch, cfg) * (1.0 - batch["terminated"].squeeze(-1)) * next_q.squeeze(-1)
    taken = torch.cat([obs, batch["action"]], -1)
    out = {}
    for name, key in (("critic", "loss_value"), ("critic2", "loss_value2")):
        if name in nets:
            d = nets[name](taken, weights[name]).squeeze(-1) - y
            out[key] = d.square().mean(-1)
            if name == "critic":
                out["td_error"] = d.detach()
    if actor_step:
        z = nets["actor"].preactivation(batch["features"], weights["actor"])
        q = nets["critic"](torch.cat([obs, torch.tanh(z)], -1))  # the critic's weights as constants
        out["loss_actor"] = -q.squeeze(-1).mean(-1)
        penalty = cfg.preactivation_penalty
        if penalty:
            excess = models.preactivation_excess(z, cfg.preactivation_threshold)
            out["loss_penalty"] = penalty * excess.square().squeeze(-1).mean(-1)
    return out


class DDPG:
    """DDPG's part of a :class:`~.learner.StackedLearner` (Algorithm 2; TD3 with its options):
    an actor and a critic (and TD3's second critic), Gaussian action noise,
    :func:`ddpg_loss`. ``c``: the model config; ``n_features``: the actor's inputs (the
    critic reads every observation column and the action)."""

    discrete = False  # acts by a number in [-1, 1]

    def __init__(self, c, n_features: int, n_actions: int, members: int, device):
        self.c = c
        critic = lambda: StackedMLP(members, N_OBS + 1, 1, c.hidden, c.activation, device=device)  # noqa: E731
        self.nets = {"actor": StackedMLP(members, n_features, 1, c.actor_hidden, c.activation, squash=True,
                                         device=device, fourier=getattr(c, "actor_fourier", None)),
                     "critic": critic()}
        if c.twin_critics:  # TD3's second critic
            self.nets["critic2"] = critic()
        self.lrs = {"actor": c.actor_lr, "critic": c.critic_lr, "critic2": c.critic_lr}
        self.policy = "actor"

    def init_member(self, m: int, architecture: dict) -> None:
        """Member ``m``'s initial weights: the plain actor's, then the plain critics' the seed
        gives (``critic2`` drawn after the others, which stay a plain DDPG's); with
        ``model.init_actor`` the actor's are then a saved sheep's (:mod:`.init_actor`)."""
        c = self.c
        self.nets["actor"].load_member(m, models.policy_network(architecture))
        for k in ("critic", "critic2"):
            if k in self.nets:
                self.nets[k].load_member(m, models.critic_network(N_OBS, 1, c.hidden, c.activation))
        if c.init_actor is not None:
            self.nets["actor"].load_member(m, initial_actor(c.init_actor, architecture))

    def level(self, episodes: torch.Tensor) -> torch.Tensor:
        c = self.c
        return linear_schedule(c.sigma_init, c.sigma_end, episodes, c.noise_annealing_episodes).float()

    def greedy(self, out: torch.Tensor) -> torch.Tensor:
        """The actor's action (its last layer, squashed)."""
        return out

    def explore(self, policy_out, obs: torch.Tensor, level: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        return gaussian_noise(policy_out(), level, generator)

    def add_draws(self, batch: dict, generator: torch.Generator) -> None:
        """TD3's target policy smoothing: standard normal draws of its noise, with the batch."""
        if self.c.target_noise:
            batch["target_noise"] = torch.randn(batch["action"].shape, generator=generator, device=batch["action"].device)

    def stepping(self, updates: int) -> tuple[list[str], bool]:
        """The networks that step at update ``updates``: the critics, and the actor on an actor
        step (every ``model.policy_delay``-th; TD3 moves the targets with it)."""
        actor_step = updates % self.c.policy_delay == 0
        return [k for k in self.nets if k != "actor" or actor_step], actor_step

    def loss(self, nets: dict, targets: dict, weights: dict, batch: dict, step: bool) -> dict:
        return ddpg_loss(nets, targets, weights, batch, self.c, step)
