"""DQN (paper §5.2, Algorithm 1) as a loss over stacked Q-networks; autograd does the rest.

The TD(0) target of a transition ``(s, a, r, s', terminated)`` is

    y = r + γ·(1 − terminated)·max_a' Q_target(s', a')

(double DQN, ``model.double_dqn``: ``Q_target(s', argmax_a' Q(s', a'))``, van Hasselt
et al. 2016), and the loss is the ``model.loss`` distance between ``Q(s, a)`` and
``y``, averaged over the member's batch: TorchRL's ``DQNLoss`` with a TD(0)
estimator (``tests/test_losses.py`` holds the two equal). A truncated game (the
time-out) bootstraps; an escape or a capture does not. An n-step transition
(``model.n_step``, :class:`~.replay.NStepWindow`) brings its return as ``r`` and
``γ^k`` in place of ``γ``. With ``model.dueling`` every Q-value is the dueling
aggregation of the network's value and advantages (:func:`.models.dueling_q`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from . import models
from .exploration import epsilon_greedy, linear_schedule
from .networks import StackedMLP

# model.loss → PyTorch's element-wise distance (TorchRL's ``distance_loss``: l2 is
# ``mse_loss``, smooth_l1 is ``smooth_l1_loss`` with β = 1).
DISTANCES = {"l2": F.mse_loss, "smooth_l1": F.smooth_l1_loss, "l1": F.l1_loss}


def discount(batch: dict, cfg):
    """The discount of each sampled transition's bootstrap: ``γ``, or ``γ^k`` of an
    n-step transition of ``k`` steps (its ``discount`` field)."""
    return cfg.gamma if "discount" not in batch else batch["discount"].squeeze(-1)


def q_values(out: torch.Tensor, cfg) -> torch.Tensor:
    """A Q-network's Q-values from its last layer: ``out`` itself, or with ``model.dueling``
    the aggregation of its value and advantages."""
    return models.dueling_q(out) if cfg.dueling else out


def dqn_loss(q: StackedMLP, q_target: StackedMLP, weights: torch.Tensor, batch: dict, cfg) -> dict:
    """Each member's DQN loss ``[M]`` (``"loss"``) and TD errors ``q − y`` ``[M, B]``
    (``"td_error"``, detached), the Q-network read through ``weights`` (its
    :meth:`~.networks.StackedMLP.leaf`). ``batch``: ``[M, B, ·]`` fields, the policy
    network's input columns as ``features`` and ``next_features``."""
    with torch.no_grad():
        next_q = q_values(q_target(batch["next_features"]), cfg)
        if cfg.double_dqn:
            chosen = q_values(q(batch["next_features"]), cfg).argmax(-1, keepdim=True)
            next_value = next_q.gather(-1, chosen).squeeze(-1)
        else:
            next_value = next_q.max(-1).values
        y = batch["reward"].squeeze(-1) + discount(batch, cfg) * (1.0 - batch["terminated"].squeeze(-1)) * next_value
    taken = q_values(q(batch["features"], weights), cfg).gather(-1, batch["action"].long()).squeeze(-1)
    loss = DISTANCES[cfg.loss](taken, y, reduction="none").mean(-1)
    return {"loss": loss, "td_error": (taken - y).detach()}


class DQN:
    """DQN's part of a :class:`~.learner.StackedLearner` (Algorithm 1): one Q-network (with
    ``model.dueling``, its last layer gives V and the advantages), ε-greedy exploration,
    :func:`dqn_loss`. ``c``: the model config; ``n_features``: the policy network's
    inputs; ``n_actions``: the discrete action set's size."""

    discrete = True  # acts by the index of an action of a discrete set

    def __init__(self, c, n_features: int, n_actions: int, members: int, device):
        self.c, self.n_actions = c, n_actions
        self.nets = {"q": StackedMLP(members, n_features, n_actions + int(c.dueling), c.hidden, c.activation,
                                     device=device)}
        self.lrs = {"q": c.lr}
        self.policy = "q"

    def init_member(self, m: int, architecture: dict) -> None:
        """Member ``m``'s initial weights: those of the plain network the seed gives."""
        self.nets["q"].load_member(m, models.policy_network(architecture))

    def level(self, episodes: torch.Tensor) -> torch.Tensor:
        c = self.c
        return linear_schedule(c.eps_init, c.eps_end, episodes, c.eps_annealing_episodes).float()

    def greedy(self, out: torch.Tensor) -> torch.Tensor:
        """The greedy action indices from the Q-network's last layer."""
        return q_values(out, self.c).argmax(-1)

    def explore(self, policy_out, obs: torch.Tensor, level: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        return epsilon_greedy(lambda: self.greedy(policy_out()), obs.shape[:-1], self.n_actions, level, generator,
                              obs.device)

    def add_draws(self, batch: dict, generator: torch.Generator) -> None:
        """Nothing: DQN's loss draws nothing."""

    def stepping(self, updates: int) -> tuple[list[str], bool]:
        """The networks that step at update ``updates`` and whether the targets move: every time."""
        return ["q"], True

    def loss(self, nets: dict, targets: dict, weights: dict, batch: dict, step: bool) -> dict:
        return dqn_loss(nets["q"], targets["q"], weights["q"], batch, self.c)
