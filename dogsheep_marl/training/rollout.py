"""On-policy rollout storage: ``T`` steps of each of ``M`` members, then GAE, then cleared.

PPO does not learn from a replay memory: each member fills its own rollout of
``model.rollout_steps`` frames with the current policy (the observation, the action, the
action's log-probability and the state's value under the weights that acted, the reward,
whether the game terminated and whether it ended, a time-out included, and the next
observation), learns from it, and starts a new one. The layout is stacked, ``[M, T, ·]``:
member ``m``'s steps are row ``m``, in the order its game played them, each member with its
own fill count (:attr:`RolloutStorage.count`), so a member that does not store at a step
(self-play's unseated slot) falls behind alone. A full member's further steps are dropped
(a finished member's slot goes on playing unread until compaction).

The advantages are TorchRL's :func:`torchrl.objectives.value.functional.generalized_advantage_estimate`
on that layout as it is (its time dimension ``-2``: ``[M, T, 1]``; ``done`` the game ended,
``terminated`` it ended by capture or escape), with ``V(s_{t+1})`` of each step's own next
observation: a time-out bootstraps from the state it stopped in, the rollout's last step from
the state it stopped in, and a terminal step not at all:

    δ_t = r_t + γ·(1 − terminated_t)·V(s_{t+1}) − V(s_t)
    A_t = δ_t + γ·λ·(1 − ended_t)·A_{t+1},    A_T = 0
    R_t = A_t + V(s_t)   (the value target)
"""

from __future__ import annotations

import torch
from torchrl.objectives.value.functional import generalized_advantage_estimate

FIELDS = {"observation": None, "next_observation": None, "action": 1, "log_prob": 0, "value": 0, "reward": 0,
          "terminated": 0, "ended": 0}


class RolloutStorage:
    """``M`` members' rollouts of ``steps`` frames each (module docstring); ``n_obs``: the
    observation's width."""

    def __init__(self, members: int, steps: int, n_obs: int, device="cpu"):
        self.steps, self.device = steps, device
        width = {"observation": n_obs, "next_observation": n_obs, "action": 1}
        self.data = {k: torch.zeros((members, steps, width[k]) if k in width else (members, steps), device=device)
                     for k in FIELDS}
        self.count = torch.zeros(members, dtype=torch.long, device=device)

    @property
    def members(self) -> int:
        return self.count.shape[0]

    def full(self) -> torch.Tensor:
        """Each member's rollout holds its ``steps`` frames, ``[M]`` booleans."""
        return self.count >= self.steps

    def add(self, mask: torch.Tensor | None = None, **fields) -> None:
        """One step of every member (``mask``: of those where it is true) that is not full;
        ``fields``: :data:`FIELDS`, each ``[M, ·]``."""
        rows = ~self.full() if mask is None else mask.to(torch.bool) & ~self.full()
        if not bool(rows.any()):
            return
        idx = rows.nonzero().squeeze(-1)
        at = self.count[idx]
        for k, v in fields.items():
            v = v.reshape(self.data[k].shape[0], *self.data[k].shape[2:])
            self.data[k][idx, at] = v[idx].to(self.data[k].dtype)
        self.count[idx] += 1

    def clear(self, rows: torch.Tensor | None = None) -> None:
        """Start the members ``rows`` (default all) on a new rollout."""
        if rows is None:
            self.count.zero_()
        else:
            self.count[rows.to(torch.bool)] = 0

    def advantages(self, next_value: torch.Tensor, gamma: float, lmbda: float) -> tuple[torch.Tensor, torch.Tensor]:
        """Each member's GAE advantages and value targets ``[M, T]`` (module docstring),
        ``next_value`` ``[M, T]`` being ``V`` of each step's next observation."""
        d = self.data
        adv, target = generalized_advantage_estimate(
            gamma, lmbda, d["value"].unsqueeze(-1), next_value.unsqueeze(-1), d["reward"].unsqueeze(-1),
            d["ended"].bool().unsqueeze(-1), d["terminated"].bool().unsqueeze(-1), time_dim=-2)
        return adv.squeeze(-1), target.squeeze(-1)

    def keep(self, idx: torch.Tensor) -> None:
        self.data = {k: v[idx].contiguous() for k, v in self.data.items()}
        self.count = self.count[idx].contiguous()

    def state_dict(self) -> dict:
        return {"data": {k: v.clone() for k, v in self.data.items()}, "count": self.count.clone()}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state["data"].items():
            self.data[k].copy_(v)
        self.count.copy_(state["count"])
