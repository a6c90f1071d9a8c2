"""A continuous sheep's actor (DDPG's, TD3's, PPO's) that starts from a saved sheep: ``model.init_actor=checkpoint:PATH``.

By default (``model.init_actor`` null) every member's actor starts from the weights its
seed draws, as the paper's DDPG does. With ``checkpoint:PATH`` each member's actor (and
its target) starts instead from the policy network of that sheep checkpoint: an
imitation of the oracle (``train/imitation.py``, behaviour cloning or DAgger: RL
fine-tuning of a network first told the answer) or an RL sheep trained at another speed
ratio (a curriculum over η: the observation's last feature is ``1/η``, so one network
reads every game). The checkpoint's network must be the learner's actor's
(``model.actor_hidden``, ``model.activation``, ``model.observation``, ``model.actor_fourier``,
a continuous sheep's; the algorithm that trained it may differ); its game may differ.

The seed's draws are unchanged: the plain actor and the critics are drawn as without
the option and the actor's weights are then replaced, so a run with it differs from the
run without it in the actor's starting weights alone (the critics, the exploration and
the replay sampling are the same draws). Only the network is taken, never an optimiser's
moments or a replay. docs/training.md, *η = 4.5*.
"""

from __future__ import annotations

from torch import nn

from ..errors import ConfigError
from .models import is_discrete
from .schema import ActorOptions

RULE = ActorOptions.RULES["init_actor"]  # checkpoint:PATH (the config's check, schema_rules.Prefixed)


def initial_actor(value: str, architecture: dict) -> nn.Module:
    """The plain actor network (:func:`.models.policy_network`) of the checkpoint that
    ``value`` (``checkpoint:PATH``) names, refused with a :class:`ConfigError` naming
    ``model.init_actor`` where it is no sheep's or its architecture is not ``architecture``."""
    from .checkpoint import CheckpointError, load_policy  # checkpoint imports the learner, which imports ddpg

    problem = RULE.problem(value, {}) if isinstance(value, str) else "must be a string"
    if problem:
        raise ConfigError(f"invalid config model.init_actor={value!r}: {problem}")
    path = value[len(RULE.prefix):]
    try:
        policy = load_policy(path)
    except CheckpointError as err:
        raise ConfigError(f"invalid config model.init_actor={value!r}: {err}") from None
    if policy.agent != "sheep":
        raise ConfigError(f"invalid config model.init_actor={value!r}: it holds a {policy.agent}, not a sheep")
    if is_discrete(policy.architecture["algorithm"]) or network(policy.architecture) != network(architecture):
        raise ConfigError(f"invalid config model.init_actor={value!r}: its network is {policy.architecture}, "
                          f"the learner's actor is {architecture} (model.actor_hidden, model.activation, "
                          "model.observation, model.actor_fourier)")
    return policy.network


def network(architecture: dict) -> dict:
    """An architecture record less the algorithm's name: what shapes the network."""
    return {k: v for k, v in architecture.items() if k != "algorithm"}
