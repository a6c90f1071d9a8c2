"""The opponent pool: past policies of one side, sampled as opponents (fictitious self-play).

Every ``selfplay.pool_every`` episodes a snapshot of each side's greedy policy
network (its architecture and a copy of its weights, as a checkpoint holds them)
joins that side's pool; the pool keeps the latest ``pool_size``. A side that
learns meets, with probability ``pool_probability``, a policy drawn uniformly
from the other side's pool instead of the other side's current one: it then
learns to answer the mixture of its opponent's past strategies, not only the
latest, which is what keeps self-play from chasing its own tail.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from tensordict.nn import TensorDictModule

from ..params import GameParams
from .dog import policy_module
from .learned import LEARNED_POLICIES


class OpponentPool:
    """The latest ``size`` snapshots of one side's policy."""

    def __init__(self, side: str, size: int):
        self.side = side
        self.snapshots: deque = deque(maxlen=size)
        self.episodes: deque = deque(maxlen=size)  # when each was taken

    def __len__(self) -> int:
        return len(self.snapshots)

    def add(self, policy_state: dict, episodes: int) -> None:
        """Keep a copy of a learner's ``policy_state()`` taken after ``episodes`` episodes."""
        if self.snapshots.maxlen == 0:
            return
        weights = {k: v.detach().clone() for k, v in policy_state["state_dict"].items()}
        self.snapshots.append({"architecture": dict(policy_state["architecture"]), "state_dict": weights})
        self.episodes.append(int(episodes))

    def draw(self, rng: np.random.Generator) -> tuple[int, dict]:
        """A snapshot drawn uniformly: ``(episodes when taken, policy state)``."""
        if not self.snapshots:
            raise ValueError(f"the {self.side}'s opponent pool is empty")
        i = int(rng.integers(len(self.snapshots)))
        return self.episodes[i], self.snapshots[i]


def snapshot_module(side: str, policy_state: dict, params: GameParams, env) -> TensorDictModule:
    """A snapshot as the collector's module for ``side``, acting greedily."""
    return policy_module(LEARNED_POLICIES[side].from_state(policy_state, params), side, env)
