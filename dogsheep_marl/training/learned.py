"""A learned policy network as a plain policy callable, like the named policies.

:class:`LearnedSheep` (and :class:`LearnedDog`) act greedily: ``argmax`` of the
Q-values for DQN, the actor's output for DDPG. They take an observation batch
``(N, 7)`` (NumPy or torch) and return the batch of actions in the agent's space
(the same kind of array they were given), so the canonical evaluation, the
environment and the collectors use them exactly as they use
:class:`dogsheep_marl.policies.ScriptedDog` or ``StraightSheep``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..params import GameParams
from ..policies import Policy
from . import models


class LearnedPolicy(Policy):
    """A policy network (see :func:`models.policy_network`) acting greedily."""

    def __init__(self, network: nn.Module, architecture: dict, params: GameParams):
        super().__init__(params)
        self.network = network
        self.architecture = dict(architecture)

    @classmethod
    def from_state(cls, policy_state: dict, params: GameParams) -> "LearnedPolicy":
        """Rebuild from a learner's ``policy_state()``: ``{"architecture", "state_dict"}``."""
        network = models.policy_network(policy_state["architecture"])
        network.load_state_dict(policy_state["state_dict"])
        return cls(network.eval(), policy_state["architecture"], params)

    @property
    def reads_relative_state_only(self) -> bool:
        """Whether the network reads only the relative features ``(rs, Δθ)``
        (:data:`models.OBSERVATION_FEATURES`), so the oracle's best response to it is exact."""
        features = self.architecture.get("features")
        return features is not None and set(features) <= set(models.OBSERVATION_FEATURES["relative"])

    def __call__(self, obs):
        given_numpy = not isinstance(obs, torch.Tensor)
        x = torch.as_tensor(np.asarray(obs, np.float32)) if given_numpy else obs.float()
        with torch.no_grad():
            action = models.greedy_action(self.architecture, self.network, x)
        return action.numpy() if given_numpy else action

    def __repr__(self):
        a = self.architecture
        return f"{type(self).__name__}({a['algorithm']}, hidden={a['hidden']})"


class LearnedSheep(LearnedPolicy):
    agent = "sheep"


class LearnedDog(LearnedPolicy):
    agent = "dog"


LEARNED_POLICIES = {"sheep": LearnedSheep, "dog": LearnedDog}
