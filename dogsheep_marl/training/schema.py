"""The configs' schemas: every section's keys, their types and their defaults, as dataclasses.

Each key's default is written here once. :func:`register` stores the schemas'
defaults in Hydra's ConfigStore (group ``schema/<section>``) and the files under
``configs/`` build on them in their defaults lists, each stating only what differs
(``configs/model/dqn_t.yaml``: its name and ``env.timeout_reward``). A config
(Hydra's or a plain mapping) must give every key but those made with :func:`optional`
or :func:`later`; :func:`with_defaults` gives it their defaults. A :func:`later` field
was added after configs were first saved: its default is what a saved config without
it means (:func:`absent_means`).

:func:`check_schema` checks a plain mapping against one with OmegaConf
(``OmegaConf.merge(OmegaConf.structured(schema), mapping)``): unknown keys,
missing keys (all but the optional ones) and types. OmegaConf converts what it can (``'5'`` to ``5``, ``1`` to ``True``,
``5`` to ``'5'``; it does not look inside a typed list's nested containers), so
the values it accepts are then held to their declared type exactly, with one
allowance: an integer where a float is expected. ``bool`` is not an integer.
Its errors become one-line :class:`~dogsheep_marl.errors.ConfigError` naming
the dotted key, the value and what is allowed. Ranges, choices and the keys'
consistency are :mod:`.config`'s (and :mod:`.selfplay_config`'s) to check.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import re
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

from ..errors import ConfigError


# -- the sections -------------------------------------------------------------------------------
def optional(default):
    """A field a config may leave out, which then has ``default``. Every other field a config
    must give (the files under ``configs/`` give them all, from the ConfigStore)."""
    return field(default=default, metadata={"optional": True})


def later(default):
    """An optional field added after configs were first saved: a saved config without it
    means ``default`` (:func:`absent_means`; :func:`~.config.config_differences`)."""
    return field(default=default, metadata={"optional": True, "later": True})


def widths(*w):
    """A list default (layer widths)."""
    return field(default_factory=lambda: list(w))


@dataclass
class EnvSchema:
    """``env``: how the games run, and every :class:`~dogsheep_marl.params.GameParams` field."""

    backend: str = "pettingzoo"     # pettingzoo: the PettingZoo env; batched: BatchedDogSheepEnv
    num_envs: int = 1               # games stepped at once (batched backend only)
    dog: str = "scripted"           # the dog's policy: scripted (eq. 11) or checkpoint:PATH
    radius: float = 200.0
    dog_speed: float = 16.0
    speed_ratio: float = 2.0
    dog_size: float = 10.0
    sheep_size: float = 10.0
    max_cycles: int = 500
    sheep_action: str = "attenuated"
    fixed_deflection: float = 0.7853981633974483  # pi/4
    n_deflections: int = 181
    dog_action: str = "continuous"
    timeout_reward: bool = True
    timeout_scale: float = 0.06666666666666667    # 1/15
    sheep_spawn: str = "uniform_radius"


@dataclass
class ModelSchema:
    """The keys every learner has (``model``; ``dog_model`` in self-play); the
    algorithm's schema gives the rest of the defaults."""

    name: str = MISSING
    algorithm: str = MISSING
    hidden: list[int] = MISSING
    activation: str = "relu"
    batch_size: int = 64
    gamma: float = MISSING
    tau: float = 0.01               # soft target update: target <- (1 - tau) target + tau online
    buffer_size: int = MISSING
    updates_per_frame: float = MISSING
    learning_starts: int = 500      # frames stored before the first update
    max_grad_norm: Optional[float] = 10.0
    reward_scale: float = 1.0       # rewards are multiplied by this before storage
    n_step: int = later(1)          # n-step returns (1: TD(0), the paper's); the population trainer's


@dataclass
class DQNModelSchema(ModelSchema):
    """DQN (paper §5.2, Algorithm 1; configs/model/dqn.yaml): the paper's values where it gives them."""

    name: str = "dqn"
    algorithm: str = "dqn"
    hidden: list[int] = widths(64, 64)  # two hidden layers + the output layer: a 3-layer MLP
    gamma: float = 0.95
    buffer_size: int = 10000
    updates_per_frame: float = 1.0
    lr: float = 1.0e-3
    loss: str = "smooth_l1"
    double_dqn: bool = False
    dueling: bool = later(False)    # the dueling Q-network (Wang et al. 2016; not the paper's)
    eps_init: float = 0.9
    eps_end: float = 0.01
    eps_annealing_episodes: int = 1000


@dataclass
class DDPGModelSchema(ModelSchema):
    """DDPG (paper §5.3, Algorithm 2; configs/model/ddpg.yaml: why these values)."""

    name: str = "ddpg"
    algorithm: str = "ddpg"
    hidden: list[int] = widths(128, 128)  # the critic's hidden layers; width 128, not 64: docs/training.md
    gamma: float = 0.999            # not given by the paper for DDPG (0.95 is its DQN's); docs/training.md
    buffer_size: int = 100000       # all of 1,500 episodes (about 50,000 frames); not in the paper (10,000 is its DQN's)
    updates_per_frame: float = 2.0  # gradient steps per frame (DQN's: 1); docs/training.md
    actor_lr: float = 1.0e-3
    critic_lr: float = 1.0e-3
    actor_hidden: list[int] = widths(128, 128)
    sigma_init: float = 0.5         # Gaussian action noise, annealed linearly
    sigma_end: float = 0.05
    noise_annealing_episodes: int = 1000
    preactivation_penalty: float = later(0.0)    # λ of λ·max(|z| − z₀, 0)² on the actor's pre-tanh output z (0: none)
    preactivation_threshold: float = later(0.0)  # z₀ (0: λ·z²)
    # TD3's fixes (the population trainer's): twin critics, target policy smoothing, delayed actor
    twin_critics: bool = later(False)
    target_noise: float = later(0.0)
    target_noise_clip: float = later(0.5)
    policy_delay: int = later(1)


@dataclass
class CollectorSchema:
    kind: str = "single"            # torchrl.collectors.Collector in this process
    frames_per_batch: int = 10


@dataclass
class BudgetSchema:
    """``budget``, in episodes: the paper's (§6) sizes; configs/budget/paper.yaml also selects the best policy."""

    train_episodes: int = 1500
    eval_episodes: int = 10000      # the final grade (dogsheep_marl.grading; its first 500 are the paper's figure)
    eval_every: int = 100           # training episodes between greedy evaluations (0: none)
    periodic_eval_episodes: int = 2000  # on validation starts, never the final grade's
    checkpoint_every: int = 250     # training episodes between checkpoints (0: only the final one)
    log_every: int = 10             # training episodes between log rows
    resolution_error: bool = True   # the final grade also solves the oracle at the fine resolution
    select_best: bool = later(False)  # the final policy is the best periodic evaluation's (false: the last)
    select_max_truncation: float = later(1.0)  # select_best prefers policies timing out on at most this share


@dataclass
class LoggerSchema:
    backend: str = "csv"            # csv, tensorboard or none
    progress_bar: bool = True


@dataclass
class RunSchema:
    """A whole run. ``model`` is a :class:`ModelSchema`: the caller sets the
    algorithm's own (``RunSchema(model=DQNModelSchema())``). ``init: null`` is no ``init``."""

    trainer: str = optional("population")  # population: the stacked trainer; collector: TorchRL's Collector (config.TRAINERS)
    seed: int = 0                   # torch, NumPy, Python and (derived) env seeds
    eval_seed: int = 0              # the canonical evaluation's start states
    num_threads: int = 1            # torch.set_num_threads
    run_dir: str = "runs/${model.name}/eta${env.speed_ratio}/seed${seed}"
    resume: bool = False            # continue the checkpoint in run_dir (same config required)
    overwrite: bool = False         # replace the checkpoint and results in run_dir
    env: EnvSchema = field(default_factory=EnvSchema)
    model: ModelSchema = MISSING
    collector: CollectorSchema = field(default_factory=CollectorSchema)
    budget: BudgetSchema = field(default_factory=BudgetSchema)
    logger: LoggerSchema = field(default_factory=LoggerSchema)
    init: Optional[str] = optional(None)  # a checkpoint the sheep's learner starts from (``+init=PATH``)


# Self-play's own sections (:mod:`.selfplay_config`): the dog's learners, the sheep's machinery.
@dataclass
class DQNDogModelSchema(DQNModelSchema):
    name: str = "dqn_dog"
    observation: str = "relative"   # relative: the policy reads only (rs, dtheta); full: all 7 features


@dataclass
class DDPGDogModelSchema(DDPGModelSchema):
    name: str = "ddpg_dog"
    hidden: list[int] = widths(64, 64)
    gamma: float = 0.95
    buffer_size: int = 10000
    updates_per_frame: float = 1.0
    actor_hidden: list[int] = widths(64, 64)
    observation: str = "relative"   # relative: the actor reads only (rs, dtheta); full: all 7 features


@dataclass
class SelfPlaySchema:
    """``selfplay``: the schedule and the opponent pool."""

    schedule: str = "simultaneous"      # simultaneous: both sides learn at once; alternating: one side per phase
    phase_episodes: int = 250           # alternating: episodes per phase
    first: str = "dog"                  # alternating: the side that trains in the first phase
    pool_size: int = 5                  # past policies kept per side (0: no pool)
    pool_every: int = 250               # episodes between snapshots added to the pools
    pool_probability: float = 0.2       # chance that a learning side meets a past opponent instead of the current one
    opponent_every: int = 50            # episodes between draws of the opponents
    dog_init: Optional[str] = None      # null or a checkpoint the dog's learner starts from
    sheep_init: Optional[str] = None    # null or a checkpoint the sheep's learner starts from
    best_response_episodes: int = 1500  # training episodes of the sheep trained against a dog that reads more than (rs, Δθ)
    # last: the final sheep; least_exploitable: the graded sheep that keeps most against its best dog
    sheep_selection: str = later("last")


MODEL_SCHEMAS = {"dqn": DQNModelSchema, "ddpg": DDPGModelSchema}
DOG_MODEL_SCHEMAS = {"dqn": DQNDogModelSchema, "ddpg": DDPGDogModelSchema}


def keys(schema) -> tuple[str, ...]:
    """A schema's keys, in order."""
    return tuple(f.name for f in dataclasses.fields(schema))


def defaults(schema) -> dict:
    """A schema's (a dataclass's or an instance's) defaults as plain containers."""
    return dataclasses.asdict(schema if not isinstance(schema, type) else schema())


def with_defaults(value: Mapping, schema) -> dict:
    """``value`` (plain containers, checked by :func:`check_schema`) with every key it
    lacks set to ``schema``'s (a dataclass's or an instance's) default, in nested
    sections too; its own keys keep their order and values, those it lacked follow."""
    schema = schema() if isinstance(schema, type) else schema
    out = dict(value)
    for f in dataclasses.fields(schema):
        default = getattr(schema, f.name)
        if f.name not in out:
            if default is not MISSING:
                out[f.name] = defaults(default) if dataclasses.is_dataclass(default) else copy.deepcopy(default)
        elif dataclasses.is_dataclass(default) and isinstance(out[f.name], Mapping):
            out[f.name] = with_defaults(out[f.name], default)
    return out


def absent_means(schema, prefix: str = "") -> dict:
    """``{dotted key: default}`` for ``schema``'s fields added after configs were first
    saved (:func:`later`), in nested sections too: what a saved config lacking them means."""
    schema = schema() if isinstance(schema, type) else schema
    out = {}
    for f in dataclasses.fields(schema):
        default = getattr(schema, f.name)
        if f.metadata.get("later"):
            out[prefix + f.name] = default
        elif dataclasses.is_dataclass(default):
            out.update(absent_means(default, f"{prefix}{f.name}."))
    return out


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


def _absent(value: Mapping, schema, prefix: str = ""):
    """The dotted keys of ``schema``'s fields that must be given and ``value`` lacks."""
    for f in dataclasses.fields(schema):
        hint = _field_hint(schema, f.name)
        if f.name not in value:
            if not f.metadata.get("optional"):
                yield prefix + f.name
        elif dataclasses.is_dataclass(hint) and isinstance(value[f.name], Mapping):
            yield from _absent(value[f.name], hint, f"{prefix}{f.name}.")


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
    missing = set(OmegaConf.missing_keys(merged)) | set(_absent(value, schema))
    if missing:
        raise ConfigError(f"missing config key(s) {sorted(prefix + k for k in missing)}")
    misfit = _misfit(value, schema, "")  # what OmegaConf accepted by converting it
    if misfit:
        _type_error(prefix, *misfit)


# -- Hydra's ConfigStore ------------------------------------------------------------------------
# The schemas' defaults, as the configs under configs/ build on them (their defaults lists:
# ``- /schema/model@model: dqn``). Stored as plain nodes, not typed ones: the types are checked
# by check_schema (one error naming the key) and a value keeps the type it is given
# (``env.speed_ratio=3`` stays 3: run_dir ``eta3``).
STORED = {
    "schema/env": {"default": EnvSchema},
    "schema/model": MODEL_SCHEMAS,
    "schema/dog_model": DOG_MODEL_SCHEMAS,
    "schema/collector": {"single": CollectorSchema},
    "schema/budget": {"default": BudgetSchema},
    "schema/logger": {"default": LoggerSchema},
    "schema/selfplay": {"default": SelfPlaySchema},
}


def register() -> None:
    """Store every schema's defaults in Hydra's ConfigStore (done on import); ``schema/run``
    holds a run's top-level keys (``init`` stays out: ``+init=PATH`` adds it)."""
    store = ConfigStore.instance()
    for group, named in STORED.items():
        for name, schema in named.items():
            store.store(group=group, name=name, node=defaults(schema))
    top = {k: v for k, v in defaults(RunSchema).items() if not isinstance(v, dict) and k not in ("model", "init")}
    store.store(group="schema/run", name="default", node=top)


register()
