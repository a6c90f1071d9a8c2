"""The dog's side of the collector's policy: any dog policy as a TensorDictModule.

The collector acts with one TensorDict policy for both groups: the sheep
learner's exploring policy followed by :func:`dog_module`, which writes
``("dog", "action")`` from ``("dog", "observation")``. The dog is a plain policy
callable (observation batch ``(N, 7)`` NumPy → action batch, like every policy of
:mod:`dogsheep_marl.policies`): the scripted dog of eq. 11 by default, any named
dog, or a learned dog's checkpoint (``checkpoint:PATH``), so self-play needs no
change here.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from ..params import GameParams
from ..policies import DOG_POLICIES, make_policy
from ..errors import ConfigError
from .checkpoint import CheckpointError, load_policy

CHECKPOINT_PREFIX = "checkpoint:"


class CallablePolicy(nn.Module):
    """A NumPy policy callable as a torch module: observations ``[..., 7]`` →
    actions of the per-agent ``action_shape`` and ``dtype``, nothing learned."""

    def __init__(self, policy, action_shape: torch.Size, dtype: torch.dtype):
        super().__init__()
        self.policy = policy
        self.action_shape = tuple(action_shape)
        self.dtype = dtype

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        flat = obs.detach().reshape(-1, obs.shape[-1]).cpu().numpy()
        action = torch.as_tensor(np.asarray(self.policy(flat)))
        # Copied into a fresh tensor: NumPy's ``x[..., None]`` has stride 0, which
        # torch keeps and which makes the collector's stack of a one-step batch
        # crash (SIGFPE, torch 2.13).
        out = torch.empty(*obs.shape[:-1], *self.action_shape, dtype=self.dtype, device=obs.device)
        return out.copy_(action.reshape(out.shape))

    def __repr__(self):
        return f"CallablePolicy({self.policy!r})"


def make_dog_policy(dog, params: GameParams):
    """A dog policy callable from a name in :data:`DOG_POLICIES`, ``checkpoint:PATH``
    (a learned dog, which must have been trained with the same game parameters),
    or a callable (returned as is)."""
    if callable(dog):
        return dog
    if isinstance(dog, str) and dog.startswith(CHECKPOINT_PREFIX):
        path = dog[len(CHECKPOINT_PREFIX):]
        policy = load_policy(path)
        if policy.agent != "dog":
            raise CheckpointError(f"checkpoint {path!r} holds a {policy.agent} policy, not a dog's")
        if policy.params != params:
            raise CheckpointError(f"checkpoint {path!r} was trained with other game parameters: "
                                  f"{policy.params.as_dict()} instead of {params.as_dict()}")
        return policy
    if dog in DOG_POLICIES:
        return make_policy(dog, params)
    raise ConfigError(f"invalid dog={dog!r}: must be one of {sorted(DOG_POLICIES)}, 'checkpoint:PATH' or a callable")


def policy_module(policy, group: str, env) -> TensorDictModule:
    """A policy callable as a TensorDictModule ``(group, "observation") → (group, "action")``."""
    spec = env.full_action_spec_unbatched[group, "action"]
    group_shape = env.full_action_spec_unbatched[group].shape  # (number of agents in the group,)
    module = CallablePolicy(policy, spec.shape[len(group_shape):], spec.dtype)
    return TensorDictModule(module, in_keys=[(group, "observation")], out_keys=[(group, "action")])


def dog_module(dog, params: GameParams, env) -> TensorDictModule:
    """The dog policy as a TensorDictModule ``("dog", "observation") → ("dog", "action")``."""
    return policy_module(make_dog_policy(dog, params), "dog", env)
