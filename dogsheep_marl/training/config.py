"""The training configuration: its keys, checked once before anything is built.

A run is described by one nested mapping (Hydra composes it from ``configs/``;
tests may pass a plain ``dict``). :func:`resolve_config` resolves it, checks every
key and returns it read-only together with the :class:`GameParams` it describes.
A bad value raises :class:`~dogsheep_marl.errors.ConfigError` (a
:class:`ValueError`) naming the key (``model.lr``,
``env.speed_ratio``, ...), the value and what is allowed.

Every key's default and type is its schema's (:mod:`.schema`: ``RunSchema``, with
``DQNModelSchema`` or ``DDPGModelSchema`` chosen by ``model.algorithm``); the files
under ``configs/`` build on them through Hydra's ConfigStore. Checking has two steps.
The schemas, through OmegaConf, refuse unknown and missing keys and wrong types (an int
is accepted for a float; a bool is not an int; ``null`` only where allowed); an optional
key the config lacks (``trainer``, ``init`` and those added since configs were first
saved, ``model.n_step``, TD3's, ``budget.select_best``, ...) gets its default. Each value is
then held to the rule its schema names beside the key (:mod:`.schema_rules`: ranges such as
``model.lr > 0``, counts >= 1, finite numbers; choices such as ``activation``, ``env.backend``,
``trainer``), and the checks written here (and :mod:`.selfplay_config`'s) check consistency:
:data:`PAPER_MODELS`, the algorithm's action sets, its schema's ``relations`` (``buffer_size >=
batch_size``), ``frames_per_batch``, ``resume`` with ``overwrite``, and the game's
(:class:`GameParams`). The config keeps its own keys and values.

Sections:

* ``env``: every :class:`GameParams` field, plus ``backend`` (``pettingzoo`` or
  ``batched``), ``num_envs`` and ``dog`` (the dog's policy: a name from
  :data:`dogsheep_marl.policies.DOG_POLICIES` or ``checkpoint:PATH``).
* ``model``: ``name`` and ``algorithm`` (a key of :data:`~.schema.MODEL_SCHEMAS`) and the learner's
  hyper-parameters (:data:`COMMON_KEYS` plus those of its algorithm).
* ``collector``: ``kind`` (``single``: TorchRL's ``Collector`` in this process) and
  ``frames_per_batch``.
* ``budget``: training and evaluation sizes, counted in episodes (the paper's unit).
* ``logger``: ``backend`` (``csv``, ``tensorboard`` or ``none``), ``progress_bar``.
* top level: ``seed``, ``eval_seed``, ``num_threads``, ``run_dir``, ``resume``,
  ``overwrite``, ``trainer`` (``population``, the default, or ``collector``; see
  :data:`TRAINERS`) and optionally ``init``: a checkpoint whose networks the
  sheep's learner starts from (see
  :func:`~dogsheep_marl.training.checkpoint.start_from_checkpoint`; on the
  command line ``+init=PATH``). ``init: null`` is the same as no ``init``.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping

from omegaconf import DictConfig, OmegaConf

from ..errors import ConfigError
from ..params import PARAM_NAMES, GameParams
from ..policies import DOG_POLICIES
from .dog import CHECKPOINT_PREFIX
from .schema import (
    MODEL_SCHEMAS,
    BudgetSchema,
    CollectorSchema,
    DDPGDogModelSchema,
    DDPGModelSchema,
    DQNDogModelSchema,
    DQNModelSchema,
    EnvSchema,
    LoggerSchema,
    ModelSchema,
    RunSchema,
    SelfPlaySchema,
    absent_means,
    keys,
    with_defaults,
)
from .schema_rules import rules
from .schema_check import check_schema, check_values

# The paper's five models (§5–6, Table 1): the algorithm and the environment
# settings that define each. A run named after one of them must use them.
PAPER_MODELS = {
    "dqn": {"algorithm": "dqn", "sheep_action": "attenuated", "timeout_reward": True},
    "dqn_t": {"algorithm": "dqn", "sheep_action": "attenuated", "timeout_reward": False},
    "dqn_a": {"algorithm": "dqn", "sheep_action": "fixed", "timeout_reward": True},
    "ddpg": {"algorithm": "ddpg", "sheep_action": "continuous", "timeout_reward": True},
    "ddpg_t": {"algorithm": "ddpg", "sheep_action": "continuous", "timeout_reward": False},
}
# The action sets each algorithm can act in.
# The action sets each algorithm can act in (its schema's SHEEP_ACTIONS).
ALGORITHM_ACTIONS = {a: schema.SHEEP_ACTIONS for a, schema in MODEL_SCHEMAS.items()}
TRAINERS = rules(RunSchema)["trainer"].allowed


def trainer_of(cfg) -> str:
    """The trainer a resolved run config names."""
    return cfg["trainer"]

# Each section's keys, as its schema (:mod:`.schema`) declares them.
ENV_KEYS = keys(EnvSchema)  # backend, num_envs, dog and every GameParams field (tests/test_config.py)
COMMON_KEYS = keys(ModelSchema)
ALGORITHM_KEYS = {a: tuple(k for k in keys(s) if k not in COMMON_KEYS) for a, s in MODEL_SCHEMAS.items()}
SECTION_KEYS = {"env": ENV_KEYS, "collector": keys(CollectorSchema), "budget": keys(BudgetSchema),
                "logger": keys(LoggerSchema)}
TOP_KEYS = tuple(k for k in keys(RunSchema) if k != "init")
# Keys that may change between a run and its resumption: how it is watched and
# how it was started and where it lives, not what it computes.
RESUMABLE_CHANGES = ("resume", "overwrite", "run_dir", "logger.progress_bar")
# What a saved config lacking a key added to the schemas since (schema.later) means: its
# default, for the sheep's model (either algorithm's keys), self-play's dog and schedule.
ABSENT_MEANS = {**absent_means(RunSchema(model=DQNModelSchema())), **absent_means(RunSchema(model=DDPGModelSchema())),
                **absent_means(DQNDogModelSchema(), "dog_model."), **absent_means(DDPGDogModelSchema(), "dog_model."),
                **absent_means(SelfPlaySchema(), "selfplay.")}


def refuse(key: str, value, allowed: str):
    """Raise the ConfigError that names the key, its value and what is allowed."""
    raise ConfigError(f"invalid config {key}={value!r}: {allowed}")


def game_params(env_cfg: Mapping) -> GameParams:
    """The :class:`GameParams` of a config's ``env`` section."""
    try:
        return GameParams(**{k: env_cfg[k] for k in PARAM_NAMES})
    except ValueError as err:
        raise ConfigError(f"invalid config env: {err}") from None


def _check_env(env) -> GameParams:
    check_values(env, EnvSchema, "env")
    if env["backend"] == "pettingzoo" and env["num_envs"] != 1:
        refuse("env.num_envs", env["num_envs"],
              "must be 1 with env.backend=pettingzoo (use env.backend=batched for several games)")
    dog = env["dog"]
    is_checkpoint = dog.startswith(CHECKPOINT_PREFIX) and len(dog) > len(CHECKPOINT_PREFIX)
    if not (dog in DOG_POLICIES or is_checkpoint):
        refuse("env.dog", dog, f"must be one of {sorted(DOG_POLICIES)} or '{CHECKPOINT_PREFIX}PATH'")
    return game_params(env)


def learner_algorithm(model, where: str = "model", schemas=MODEL_SCHEMAS) -> str:
    """A learner section's algorithm (which picks its schema among ``schemas``), checked."""
    if not isinstance(model, Mapping):
        refuse(where, model, "must be a mapping")
    if "algorithm" not in model:
        raise ConfigError(f"missing config key(s) ['{where}.algorithm']")
    if model["algorithm"] not in schemas:
        refuse(f"{where}.algorithm", model["algorithm"], f"must be one of {list(schemas)}")
    return model["algorithm"]


def _check_learner_values(model, where: str, schema) -> None:
    """A learner section's values, each held to its rule and its relations to the others
    (``schema``: its algorithm's, e.g. :data:`~.schema.MODEL_SCHEMAS`' ``DQNModelSchema``)."""
    check_values(model, schema, where)
    for key, allowed in schema.relations(model, where):
        refuse(f"{where}.{key}", model[key], allowed)


def population_learner(model) -> dict:
    """A learner section (``model``) as the members of one population must share it: every
    key but the run's ``name`` (:func:`~.population.compatible` refuses members whose
    sections differ; ``report.sweep`` groups a preset's runs by it)."""
    return {k: v for k, v in model.items() if k != "name"}


def check_collector_learner(model, env, where: str) -> None:
    """What the collector driver cannot do: n-step returns over several games at once
    (``env.num_envs > 1``: its frames of different games interleave, and a learner's
    n-step window follows one game)."""
    if model["n_step"] != 1 and env["num_envs"] != 1:
        refuse(f"{where}.n_step", model["n_step"], "needs env.num_envs=1 with trainer=collector (one game's "
              f"steps in order; env.num_envs={env['num_envs']})")


def resolve_learner(model, where: str = "model", schemas=MODEL_SCHEMAS) -> dict:
    """A learner's section (``where``: its key, e.g. ``model``) checked (its algorithm,
    its keys and types against ``schemas[algorithm]``, e.g. :data:`~.schema.MODEL_SCHEMAS`,
    and its hyper-parameters' values), with the default of every optional key it lacks."""
    schema = schemas[learner_algorithm(model, where, schemas)]
    check_schema(model, schema, where)
    model = with_defaults(model, schema)
    _check_learner_values(model, where, schema)
    return model


def _check_model(model, params: GameParams):
    _check_learner_values(model, "model", MODEL_SCHEMAS[model["algorithm"]])
    algorithm, name = model["algorithm"], model["name"]
    if name in PAPER_MODELS:
        for key, want in PAPER_MODELS[name].items():
            got = algorithm if key == "algorithm" else getattr(params, key)
            if got != want:
                where = "model.algorithm" if key == "algorithm" else f"env.{key}"
                refuse(where, got, f"the paper's model {name!r} uses {key}={want!r}; pick the model that has "
                      f"{key}={got!r} or give the run a model.name of its own")
    if params.sheep_action not in ALGORITHM_ACTIONS[algorithm]:
        refuse("env.sheep_action", params.sheep_action,
              f"model.algorithm={algorithm!r} needs one of {list(ALGORITHM_ACTIONS[algorithm])}")


def _check_sections(cfg):
    col = cfg["collector"]
    check_values(col, CollectorSchema, "collector")
    games = cfg["env"]["num_envs"]
    if col["frames_per_batch"] % games:
        refuse("collector.frames_per_batch", col["frames_per_batch"],
              f"must be a multiple of the number of games stepped at once ({games}: env.num_envs)")
    budget = cfg["budget"]
    check_values(budget, BudgetSchema, "budget")
    if budget["select_best"] and budget["eval_every"] == 0:
        refuse("budget.select_best", True, "needs periodic evaluations to select from (budget.eval_every >= 1)")
    log = cfg["logger"]
    check_values(log, LoggerSchema, "logger")
    if log["backend"] == "tensorboard" and importlib.util.find_spec("tensorboard") is None:
        refuse("logger.backend", "tensorboard", "needs the tensorboard package (pip install tensorboard); or use csv")


def plain_config(cfg) -> dict:
    """A config (Hydra's ``DictConfig`` or any mapping) resolved into plain
    containers, without Hydra's own ``hydra`` section."""
    if isinstance(cfg, DictConfig):
        plain = OmegaConf.to_container(cfg, resolve=True)
    elif isinstance(cfg, Mapping):
        plain = OmegaConf.to_container(OmegaConf.create(dict(cfg)), resolve=True)
    else:
        raise ConfigError(f"config must be a mapping, got {type(cfg).__name__}")
    plain.pop("hydra", None)
    return plain


def learner_config(name: str, group: str = "model") -> dict:
    """The learner section that ``configs/<group>/<name>.yaml`` (``group``: ``model`` or
    ``dog_model``) composes to through Hydra: its schema's defaults and what the file
    states (a group file alone holds only what differs)."""
    from hydra import compose, initialize_config_dir

    from ..resources import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return plain_config(compose(config_name="selfplay", overrides=[f"{group}={name}"]))[group]


def resolve_config(cfg) -> tuple[DictConfig, GameParams]:
    """Resolve and check a run's config (an optional key it lacks gets its schema's
    default); returns it read-only with its game parameters."""
    plain = plain_config(cfg)
    schema = RunSchema()
    if isinstance(plain.get("model"), Mapping):  # the model's keys are its algorithm's
        schema.model = MODEL_SCHEMAS[learner_algorithm(plain["model"])]()
    check_schema(plain, schema)
    plain = with_defaults(plain, schema)
    check_values(plain, RunSchema)
    init = plain.pop("init")
    if plain["resume"] and plain["overwrite"]:
        refuse("overwrite", True, "cannot be combined with resume=true")
    params = _check_env(plain["env"])
    _check_model(plain["model"], params)
    _check_sections(plain)
    if init is not None:  # null is no init: the resolved config has none
        plain["init"] = init
    if plain["trainer"] == "collector":
        check_collector_learner(plain["model"], plain["env"], "model")
    resolved = OmegaConf.create(plain)
    OmegaConf.set_readonly(resolved, True)
    return resolved, params


def config_differences(saved: Mapping, current: Mapping) -> list[tuple[str, object, object]]:
    """``(dotted key, saved value, current value)`` for every key whose value
    differs between two resolved configs, ignoring :data:`RESUMABLE_CHANGES`. A key
    added to the schemas after configs were first saved (:data:`ABSENT_MEANS`) and
    absent from one of them stands for its default: the config was made without it."""

    def flat(m, prefix=""):
        out = {}
        for k, v in m.items():
            if isinstance(v, Mapping):
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = v
        return out

    a, b = flat(saved), flat(current)
    keys = sorted((set(a) | set(b)) - set(RESUMABLE_CHANGES))
    absent = "<absent>"

    def value(m, k):
        return m[k] if k in m else ABSENT_MEANS.get(k, absent)

    return [(k, a.get(k, absent), b.get(k, absent)) for k in keys if value(a, k) != value(b, k)]
