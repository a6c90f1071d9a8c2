"""The replay memories of stacked members, and n-step returns.

* :class:`StackedReplay`: one circular memory per member, sampled uniformly with
  replacement (TorchRL's ``RandomSampler``), each member its own rows;
* :class:`NStepWindow`: n-step returns (``model.n_step``; TorchRL's ``MultiStep``).

Every driver stores through them: the batched env's loop and TorchRL's collector
(:mod:`.collector`) alike.
"""

from __future__ import annotations

import torch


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
        self._offsets = self._rows * capacity  # where each member's memory starts in the flat view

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
        # member m's row i is row m·capacity + i of the memories laid end to end: one gather
        flat = self.data.view(members * self.capacity, self.data.shape[-1])
        rows = flat.index_select(0, (idx if members == 1 else idx + self._offsets).view(-1))
        rows = rows.view(members, batch, -1)
        return {name: rows[..., sl] for name, sl in self.slices.items()}

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the memories of the members ``idx``."""
        self.data = self.data[idx]
        if self.uneven:
            self.size, self.cursor = self.size[idx], self.cursor[idx]
        self._rows = torch.arange(idx.numel(), device=self.data.device)[:, None]
        self._offsets = self._rows * self.capacity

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
