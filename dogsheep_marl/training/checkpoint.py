"""Checkpoints: written atomically, read with clear errors, turned into policies.

A checkpoint is one ``torch.save`` file holding only plain containers, numbers,
strings and tensors, so it is read with ``torch.load(weights_only=True)`` (no
code runs on loading). Its keys:

* ``format``, ``version``: what the file is (:data:`FORMAT`, :data:`VERSION`);
* ``group``: the agent group that learned (``"sheep"`` or ``"dog"``);
* ``model``, ``params``, ``config``: the model's name, every game parameter and
  the full resolved training config;
* ``policy``: the policy network's architecture and weights (enough to act);
* ``learning``, ``explore_generator``, ``progress``, ``rng``, ``env``, ``logger`` (the collector
  trainer's): everything a killed
  run needs to go on exactly (see :mod:`dogsheep_marl.training.loop`).

A checkpoint's networks can also start another run's learner of the same
architecture (:func:`start_from_checkpoint`: a sheep trained against the scripted
dog as the starting sheep of self-play, or a self-play sheep as the starting
sheep of a scripted-dog training).

Files are written to a temporary file in the same directory and moved into
place with :func:`os.replace`, so a crash leaves the old checkpoint or the new
one, never half of one.
"""

from __future__ import annotations

import os

import torch
from gymnasium.spaces import Discrete

from .. import evaluation, rules
from ..atomic import atomic_write
from ..errors import CheckpointError  # defined in errors.py; re-exported here
from ..actions import dog_action_space, sheep_action_space
from ..params import GameParams
from . import models
from .learned import LEARNED_POLICIES, LearnedPolicy
from .learner import ALGORITHMS

FORMAT = "dogsheep-marl/training-checkpoint"
VERSION = 1
REQUIRED_KEYS = ("format", "version", "group", "model", "params", "config", "policy")


def save_checkpoint(path: str, payload: dict) -> None:
    """Write a checkpoint atomically (``payload`` gets its ``format`` and ``version``)."""
    atomic_write(path, lambda fh: torch.save({"format": FORMAT, "version": VERSION, **payload}, fh))


def read_checkpoint(path: str) -> dict:
    """The checkpoint at ``path``, checked for format, version and required keys."""
    if not os.path.isfile(path):
        raise CheckpointError(f"no checkpoint file at {path!r}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds for a damaged file
        raise CheckpointError(f"checkpoint {path!r} is corrupt or not a checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path!r} is not a dogsheep-marl training checkpoint (format {FORMAT!r})")
    if ckpt.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path!r} has version {ckpt.get('version')!r}; this code reads version {VERSION}")
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise CheckpointError(f"checkpoint {path!r} lacks {missing}")
    return ckpt


def _expected_actions(group: str, params: GameParams) -> tuple[str, int]:
    """The algorithm family (``dqn``: a discrete set; ``ddpg``: a continuous actor, which
    every continuous algorithm's policy network is, SAC's too) and action count a policy
    of ``group`` must have."""
    space = sheep_action_space(params) if group == "sheep" else dog_action_space(params)
    if isinstance(space, Discrete):
        return "dqn", int(space.n)
    return "ddpg", int(space.shape[-1])


def policy_from_checkpoint(ckpt: dict, path: str = "<checkpoint>") -> LearnedPolicy:
    """The greedy policy of a checkpoint read by :func:`read_checkpoint`."""
    group = ckpt["group"]
    if group not in LEARNED_POLICIES:
        raise CheckpointError(f"checkpoint {path!r} has group {group!r}; known: {sorted(LEARNED_POLICIES)}")
    try:
        params = GameParams(**ckpt["params"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"checkpoint {path!r} has invalid game parameters: {err}") from None
    policy = ckpt["policy"]
    arch = policy.get("architecture") if isinstance(policy, dict) else None
    required, optional = set(models.ARCHITECTURE_KEYS), set(models.OPTIONAL_ARCHITECTURE_KEYS)
    if not isinstance(arch, dict) or not required <= set(arch) <= required | optional or "state_dict" not in policy:
        raise CheckpointError(f"checkpoint {path!r} has no usable policy (architecture keys {list(models.ARCHITECTURE_KEYS)}, "
                              f"optionally {list(models.OPTIONAL_ARCHITECTURE_KEYS)}, and state_dict)")
    if arch["n_obs"] != rules.N_OBS:
        raise CheckpointError(f"checkpoint {path!r} expects {arch['n_obs']} observation features; the game has {rules.N_OBS}")
    features = arch.get("features")
    if features is not None and (not isinstance(features, list) or not features
                                 or not all(isinstance(f, int) and 0 <= f < rules.N_OBS for f in features)):
        raise CheckpointError(f"checkpoint {path!r} has invalid features {features!r}: a list of observation columns "
                              f"in [0, {rules.N_OBS - 1}]")
    fourier = arch.get("fourier")
    if fourier is not None and not models.valid_fourier(fourier):
        raise CheckpointError(f"checkpoint {path!r} has invalid fourier {fourier!r}: {models.FOURIER_RULE.problem(fourier, {})}")
    family, n_actions = _expected_actions(group, params)
    if arch["algorithm"] not in ALGORITHMS or (models.is_discrete(arch["algorithm"]), arch["n_actions"]) != (
            family == "dqn", n_actions):
        raise CheckpointError(
            f"checkpoint {path!r} holds a {arch['algorithm']} policy with {arch['n_actions']} action(s), but its "
            f"{group} action set ({params.sheep_action if group == 'sheep' else params.dog_action!r}) needs "
            f"a {family} policy with {n_actions}"
        )
    try:
        return LEARNED_POLICIES[group].from_state(policy, params)
    except (RuntimeError, KeyError, ValueError) as err:
        raise CheckpointError(f"checkpoint {path!r}: the weights do not fit the architecture {arch}: {err}") from None


def load_policy(path: str) -> LearnedPolicy:
    """The greedy policy saved in a checkpoint: a callable observation batch
    ``(N, 7)`` → actions, with ``.params`` (its game) and ``.agent``."""
    return policy_from_checkpoint(read_checkpoint(path), path)


def start_from_checkpoint(learner, group: str, path: str, params: GameParams) -> None:
    """Give a one-member ``learner`` (:class:`~.learner.StackedLearner`) the networks and
    target networks of the checkpoint at ``path``, which must hold the same group's
    learner, of the same architecture, trained in the same game ``params`` by the
    collector trainer (its checkpoints keep the learner's state). Only the networks are
    taken: optimisers, exploration and replay start afresh."""
    ckpt = read_checkpoint(path)
    if ckpt["group"] != group:
        raise CheckpointError(f"checkpoint {path!r} holds a {ckpt['group']} learner, not a {group}'s")
    if ckpt["params"] != params.as_dict():
        raise CheckpointError(f"checkpoint {path!r} was trained with other game parameters: "
                              f"{ckpt['params']} instead of {params.as_dict()}")
    saved, wanted = ckpt["policy"].get("architecture"), learner.architecture
    if saved != wanted:
        raise CheckpointError(f"checkpoint {path!r} holds the architecture {saved}; this learner's model is {wanted}")
    state = (ckpt.get("learning") or {}).get("learner")
    if not isinstance(state, dict) or "nets" not in state:
        raise CheckpointError(f"checkpoint {path!r} holds no learner state to start from (a collector trainer's "
                              "checkpoint, trainer=collector, keeps it)")
    try:
        for k, net in learner.nets.items():
            net.load_state_dict(state["nets"][k])
            learner.targets[k].load_state_dict(state["targets"][k])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"checkpoint {path!r}: its networks do not fit this learner: {err}") from None


def evaluate_checkpoint(path: str, n_episodes: int = 10_000, seed: int = 0, dog="scripted") -> dict:
    """The canonical evaluation (:func:`dogsheep_marl.evaluation.evaluate`) of a
    checkpoint's sheep against ``dog``, under the game it was trained in."""
    from .dog import make_dog_policy  # dog.py loads dog checkpoints through this module

    sheep = load_policy(path)
    if sheep.agent != "sheep":
        raise CheckpointError(f"checkpoint {path!r} holds a {sheep.agent} policy, not a sheep's")
    return evaluation.evaluate(sheep, make_dog_policy(dog, sheep.params), sheep.params, n_episodes, seed)


def read_state(path: str, state_format: str, configs: list, device="cpu") -> dict:
    """A trainer's saved state (a killed population's ``population.pt``) of ``state_format``,
    refused with a clear error where it is corrupt, of another kind, or made with other
    members or configs than ``configs`` (the members' plain run configs)."""
    from .config import config_differences

    try:
        saved = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:
        raise CheckpointError(f"saved state {path!r} is corrupt ({type(err).__name__}: {err})") from None
    if not isinstance(saved, dict) or saved.get("format") != state_format:
        raise CheckpointError(f"{path!r} is not a saved state of the kind {state_format!r}")
    if len(saved["configs"]) != len(configs) or any(config_differences(a, b) for a, b in zip(saved["configs"], configs)):
        from ..errors import ConfigError

        raise ConfigError(f"cannot resume {path!r}: it was made with other members or configs; "
                          "use another run_dir for a different population")
    return saved
