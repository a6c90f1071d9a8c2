"""Exploration: how a learner's members act while they learn, annealed per finished episode.

The level is annealed per finished *episode* (the paper's unit), linearly from its
initial to its final value (:func:`linear_schedule`), each member at its own count:

* :func:`epsilon_greedy`: with probability ε a uniformly random action of the
  discrete set, else the greedy one (TorchRL's ``EGreedyModule``); DQN's, ε from
  ``model.eps_init`` to ``model.eps_end``;
* :func:`gaussian_noise`: the deterministic action plus Gaussian noise of standard
  deviation σ, clipped to ``[−1, 1]`` (TorchRL's ``AdditiveGaussianModule``);
  DDPG's and TD3's, σ from ``model.sigma_init`` to ``model.sigma_end``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch


def linear_schedule(start: float, end: float, episodes: torch.Tensor, over: int) -> torch.Tensor:
    """The exploration level after ``episodes`` finished episodes: linear from ``start``
    to ``end`` over ``over`` episodes, then ``end``."""
    return start + (end - start) * (episodes.double() / over).clamp(max=1.0)


def _per_slot(level: torch.Tensor, lead: torch.Size) -> torch.Tensor:
    """``level`` ``[M]`` shaped to broadcast over the slots ``lead`` (``[M]`` or ``[M, N]``)."""
    return level.reshape(level.shape + (1,) * (len(lead) - level.dim()))


def epsilon_greedy(greedy: Callable[[], torch.Tensor], lead: torch.Size, n_actions: int, epsilon: torch.Tensor,
                   generator: torch.Generator, device) -> torch.Tensor:
    """Every slot's ε-greedy action index ``lead``: a uniform draw decides whether the slot
    explores, a second its random action; ``greedy()`` (the greedy actions) is computed
    only where some slot does not explore."""
    u = torch.rand((2, *lead), generator=generator, device=device)
    random_action = (u[1] * n_actions).long().clamp(max=n_actions - 1)
    explore = u[0] < _per_slot(epsilon, lead)
    if explore.all():
        return random_action
    return torch.where(explore, random_action, greedy())


def gaussian_noise(action: torch.Tensor, sigma: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """``action`` ``[..., 1]`` plus Gaussian noise of each member's ``sigma``, clipped to ``[−1, 1]``."""
    lead = action.shape[:-1]
    noise = torch.randn((*lead, 1), generator=generator, device=action.device)
    return (action + _per_slot(sigma, lead)[..., None] * noise).clamp(-1.0, 1.0)
