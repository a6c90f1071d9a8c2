"""The configs' schemas: every section's keys and their types, as dataclasses.

:func:`check_schema` checks a plain mapping against one with OmegaConf
(``OmegaConf.merge(OmegaConf.structured(schema), mapping)``): unknown keys,
missing keys (every field without a default is ``MISSING``: it must be given)
and types. OmegaConf converts what it can (``'5'`` to ``5``, ``1`` to ``True``,
``5`` to ``'5'``; it does not look inside a typed list's nested containers), so
the values it accepts are then held to their declared type exactly, with one
allowance: an integer where a float is expected. ``bool`` is not an integer.
Its errors become one-line :class:`~dogsheep_marl.errors.ConfigError` naming
the dotted key, the value and what is allowed. Ranges, choices and the keys'
consistency are :mod:`.config`'s (and :mod:`.selfplay_config`'s) to check.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Optional

from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

from ..errors import ConfigError


# -- the sections -------------------------------------------------------------------------------
@dataclass
class EnvSchema:
    """``env``: how the games run, and every :class:`~dogsheep_marl.params.GameParams` field."""

    backend: str = MISSING
    num_envs: int = MISSING
    dog: str = MISSING
    radius: float = MISSING
    dog_speed: float = MISSING
    speed_ratio: float = MISSING
    dog_size: float = MISSING
    sheep_size: float = MISSING
    max_cycles: int = MISSING
    sheep_action: str = MISSING
    fixed_deflection: float = MISSING
    n_deflections: int = MISSING
    dog_action: str = MISSING
    timeout_reward: bool = MISSING
    timeout_scale: float = MISSING
    sheep_spawn: str = MISSING


@dataclass
class ModelSchema:
    """The keys every learner has (``model``; ``dog_model`` in self-play)."""

    name: str = MISSING
    algorithm: str = MISSING
    hidden: list[int] = MISSING
    activation: str = MISSING
    batch_size: int = MISSING
    gamma: float = MISSING
    tau: float = MISSING
    buffer_size: int = MISSING
    updates_per_frame: float = MISSING
    learning_starts: int = MISSING
    max_grad_norm: Optional[float] = MISSING
    reward_scale: float = MISSING
    n_step: int = 1  # n-step returns (optional; 1: TD(0), the paper's); the population trainer's


@dataclass
class DQNModelSchema(ModelSchema):
    lr: float = MISSING
    loss: str = MISSING
    double_dqn: bool = MISSING
    dueling: bool = False  # the dueling Q-network (Wang et al. 2016; optional, not the paper's)
    eps_init: float = MISSING
    eps_end: float = MISSING
    eps_annealing_episodes: int = MISSING


@dataclass
class DDPGModelSchema(ModelSchema):
    actor_lr: float = MISSING
    critic_lr: float = MISSING
    actor_hidden: list[int] = MISSING
    sigma_init: float = MISSING
    sigma_end: float = MISSING
    noise_annealing_episodes: int = MISSING
    preactivation_penalty: float = 0.0  # λ of λ·max(|z| − z₀, 0)² on the actor's pre-tanh output z (optional; 0: none)
    preactivation_threshold: float = 0.0  # z₀: the penalty is λ·max(|z| − z₀, 0)² (optional; 0: λ·z²)
    # TD3's fixes (optional; the population trainer's): twin critics, target policy smoothing, delayed actor
    twin_critics: bool = False
    target_noise: float = 0.0
    target_noise_clip: float = 0.5
    policy_delay: int = 1


@dataclass
class CollectorSchema:
    kind: str = MISSING
    frames_per_batch: int = MISSING


@dataclass
class BudgetSchema:
    train_episodes: int = MISSING
    eval_episodes: int = MISSING
    eval_every: int = MISSING
    periodic_eval_episodes: int = MISSING
    checkpoint_every: int = MISSING
    log_every: int = MISSING
    resolution_error: bool = MISSING
    select_best: bool = False  # the final policy is the best periodic evaluation's (optional; population trainer)
    select_max_truncation: float = 1.0  # select_best prefers policies timing out on at most this share of validation episodes


@dataclass
class LoggerSchema:
    backend: str = MISSING
    progress_bar: bool = MISSING


@dataclass
class RunSchema:
    """A whole run. ``model`` is a :class:`ModelSchema`: the caller sets the
    algorithm's own (``RunSchema(model=DQNModelSchema())``). ``trainer`` and
    ``init`` are optional (absent is null); the rest must be given."""

    seed: int = MISSING
    eval_seed: int = MISSING
    num_threads: int = MISSING
    run_dir: str = MISSING
    resume: bool = MISSING
    overwrite: bool = MISSING
    env: EnvSchema = MISSING
    model: ModelSchema = MISSING
    collector: CollectorSchema = MISSING
    budget: BudgetSchema = MISSING
    logger: LoggerSchema = MISSING
    trainer: Optional[str] = None
    init: Optional[str] = None


# Self-play's own sections (:mod:`.selfplay_config`).
@dataclass
class DQNDogModelSchema(DQNModelSchema):
    observation: str = MISSING


@dataclass
class DDPGDogModelSchema(DDPGModelSchema):
    observation: str = MISSING


@dataclass
class SelfPlaySchema:
    """``selfplay``: the schedule and the opponent pool."""

    schedule: str = MISSING                # simultaneous: both sides learn at once; alternating: one side per phase
    phase_episodes: int = MISSING          # alternating: episodes per phase
    first: str = MISSING                   # alternating: the side that trains in the first phase
    pool_size: int = MISSING               # past policies kept per side (0: no pool)
    pool_every: int = MISSING              # episodes between snapshots added to the pools
    pool_probability: float = MISSING      # chance that a learning side meets a past opponent instead of the current one
    opponent_every: int = MISSING          # episodes between draws of the opponents
    dog_init: Optional[str] = MISSING      # null or a checkpoint the dog's learner starts from
    sheep_init: Optional[str] = MISSING    # null or a checkpoint the sheep's learner starts from
    best_response_episodes: int = MISSING  # training episodes of the sheep trained against a dog that reads more than (rs, Δθ)
    sheep_selection: str = "last"       # last: the final sheep; least_exploitable: the graded sheep that keeps most against its best dog


MODEL_SCHEMAS = {"dqn": DQNModelSchema, "ddpg": DDPGModelSchema}
DOG_MODEL_SCHEMAS = {"dqn": DQNDogModelSchema, "ddpg": DDPGDogModelSchema}


def keys(schema) -> tuple[str, ...]:
    """A schema's keys, in order."""
    return tuple(f.name for f in dataclasses.fields(schema))


# -- checking -----------------------------------------------------------------------------------
def _describe(hint) -> str:
    """What a type hint allows, in the words of an error message."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is typing.Union:  # Optional[X]
        return _describe(next(a for a in args if a is not type(None))) + " or null"
    if typing.get_origin(hint) is list:
        return {int: "a list of integers", float: "a list of floats", str: "a list of strings"}.get(
            args[0], f"a list of {args[0]}")
    if dataclasses.is_dataclass(hint):
        return "a mapping"
    return {bool: "true or false", int: "an integer", float: "a float", str: "a string"}.get(hint, str(hint))


def _field_hint(schema, key: str):
    """The type of ``schema``'s field ``key`` (``None`` if it has none); for an
    instance, a field set to a schema instance has that schema's type."""
    if not isinstance(schema, type) and dataclasses.is_dataclass(getattr(schema, key, None)):
        return type(getattr(schema, key))
    return _type_hints(schema if isinstance(schema, type) else type(schema)).get(key)


@functools.cache
def _type_hints(schema: type) -> dict:
    return typing.get_type_hints(schema)


def _fits(value, hint) -> bool:
    """Whether ``value`` has the type ``hint`` exactly (an int is a float, a bool is not an int)."""
    if typing.get_origin(hint) is typing.Union:
        return any(_fits(value, a) for a in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if typing.get_origin(hint) is list:
        return isinstance(value, list) and all(_fits(v, typing.get_args(hint)[0]) for v in value)
    if dataclasses.is_dataclass(hint):
        return isinstance(value, Mapping)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


def _misfit(value: Mapping, schema, prefix: str):
    """The first key of ``value`` (under ``schema``) whose value does not fit its
    type exactly: ``(dotted key, value, hint)``, or ``None``."""
    for key, v in value.items():
        hint = _field_hint(schema, key)
        if hint is None:
            continue
        if not _fits(v, hint):
            return f"{prefix}{key}", v, hint
        if dataclasses.is_dataclass(hint):
            found = _misfit(v, hint, f"{prefix}{key}.")
            if found:
                return found
    return None


def _lookup(value, schema, path: list):
    """The value and schema node at ``path`` (keys and list indices), or ``None``."""
    node, hint = value, schema
    for step in path:
        if isinstance(step, int):
            if typing.get_origin(hint) is not list or not isinstance(node, list) or step >= len(node):
                return None
            node, hint = node[step], typing.get_args(hint)[0]
        else:
            if not isinstance(node, Mapping) or step not in node:
                return None
            next_hint = _field_hint(hint, step) if dataclasses.is_dataclass(hint) else None
            if next_hint is None:
                return None
            node, hint = node[step], next_hint
    return node, hint


def _path(full_key: str) -> list:
    """``'model.hidden[1]'`` -> ``['model', 'hidden', 1]``."""
    return [int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", full_key or "")]


def _type_error(where: str, key: str, value, hint):
    raise ConfigError(f"invalid config {where}{key}={value!r}: must be {_describe(hint)}")


def check_schema(value: Mapping, schema, where: str = "") -> None:
    """Check ``value`` (a mapping of plain values) against ``schema`` (a schema dataclass or
    an instance of one); ``where`` is its dotted key (``''`` for a whole run,
    ``'selfplay'`` for a section), which prefixes the keys in the messages.
    Raises :class:`ConfigError` for an unknown or missing key or a value of
    the wrong type; returns nothing (the caller keeps ``value`` as it is)."""
    prefix = f"{where}." if where else ""
    if isinstance(value, DictConfig):
        value = OmegaConf.to_container(value, resolve=True)
    if not isinstance(value, Mapping):
        raise ConfigError(f"invalid config {where}={value!r}: must be a mapping")
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), value)
    except ConfigKeyError as err:  # an unknown key: name every unknown key of its mapping
        path = _path(err.full_key)
        found = _lookup(value, schema, path[:-1])
        if found and isinstance(found[0], Mapping) and dataclasses.is_dataclass(found[1]):
            mapping, section = found
            allowed = keys(section)
            parent = "".join(f"{p}." for p in path[:-1])
            unknown = sorted(str(k) for k in set(mapping) - set(allowed))
            raise ConfigError(f"unknown config key(s) {[prefix + parent + k for k in unknown]}; "
                              f"allowed: {sorted(allowed)}") from None
        raise ConfigError(f"unknown config key {prefix}{err.full_key}") from None
    except OmegaConfBaseException as err:  # a value of the wrong type
        path = _path(err.full_key)
        # Name the list itself, not one of its items: the key as it is written.
        while path and isinstance(path[-1], int):
            path.pop()
        found = _lookup(value, schema, path) if path else None
        if found:
            _type_error(prefix, ".".join(path), *found)
        misfit = _misfit(value, schema, "")
        if misfit:
            _type_error(prefix, *misfit)
        raise ConfigError(f"invalid config {where or 'value'}: {str(err).splitlines()[0]}") from None
    missing = OmegaConf.missing_keys(merged)
    if missing:
        raise ConfigError(f"missing config key(s) {sorted(prefix + k for k in missing)}")
    misfit = _misfit(value, schema, "")  # what OmegaConf accepted by converting it
    if misfit:
        _type_error(prefix, *misfit)
