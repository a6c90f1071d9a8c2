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
saved, ``model.n_step``, TD3's, ``budget.select_best``, ...) gets its default. The checks
written here (and :mod:`.selfplay_config`'s for self-play's sections: the only range
checks) then check values: ranges (``model.lr > 0``, counts >= 1, finite
numbers), choices (``activation``, ``env.backend``, ``trainer``, ...),
consistency (:data:`PAPER_MODELS`, the algorithm's action sets, ``buffer_size >=
batch_size``, ``frames_per_batch``, ``resume`` with ``overwrite``) and the game's
(:class:`GameParams`). The config keeps its own keys and values.

Sections:

* ``env``: every :class:`GameParams` field, plus ``backend`` (``pettingzoo`` or
  ``batched``), ``num_envs`` and ``dog`` (the dog's policy: a name from
  :data:`dogsheep_marl.policies.DOG_POLICIES` or ``checkpoint:PATH``).
* ``model``: ``name`` and ``algorithm`` (``dqn``, ``ddpg`` or ``sac``) and the learner's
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
import math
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
from .schema_check import check_schema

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
ALGORITHM_ACTIONS = {"dqn": ("attenuated", "fixed", "discrete"), "ddpg": ("continuous",), "sac": ("continuous",),
                     "ppo": ("attenuated", "fixed", "discrete"), "ppo_continuous": ("continuous",)}
PPO_ALGORITHMS = ("ppo", "ppo_continuous")  # on-policy (training/ppo.py): a rollout, no replay
ACTIVATIONS = ("relu", "tanh", "elu")
BACKENDS = ("pettingzoo", "batched")
COLLECTORS = ("single",)  # torchrl.collectors.Collector in this process (it drives the learner there)
LOGGERS = ("csv", "tensorboard", "none")
# Two drivers of the same learner (training/learner.py): population, the batched env
# stepped by the project's loop (training/population.py, a run is a one-member
# population); collector, TorchRL's Collector over the PettingZoo or batched backend
# (training/loop.py, training/collector.py). The default is RunSchema's.
TRAINERS = ("population", "collector")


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


def _fail(key: str, value, allowed: str):
    raise ConfigError(f"invalid config {key}={value!r}: {allowed}")


# The checks below are of values only: the schema has checked the keys and types.
def _is_real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_int(cfg, section: str, key: str, lowest: int):
    if cfg[key] < lowest:
        _fail(f"{section}{key}", cfg[key], f"must be an integer >= {lowest}")


def _check_real(cfg, section: str, key: str, low: float, high: float = math.inf, low_open=False, high_open=False):
    v = cfg[key]
    ok = _is_real(v) and (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
    if not ok:
        lo = f"({low}" if low_open else f"[{low}"
        hi = f"{high})" if high_open or high == math.inf else f"{high}]"
        _fail(f"{section}{key}", v, f"must be a number in {lo}, {hi}")


def _check_choice(cfg, section: str, key: str, allowed):
    if cfg[key] not in allowed:
        _fail(f"{section}{key}", cfg[key], f"must be one of {list(allowed)}")


def _check_hidden(cfg, section: str, key: str):
    v = cfg[key]
    if not v or not all(n >= 1 for n in v):
        _fail(f"{section}{key}", v, "must be a non-empty list of layer widths (integers >= 1)")


def game_params(env_cfg: Mapping) -> GameParams:
    """The :class:`GameParams` of a config's ``env`` section."""
    try:
        return GameParams(**{k: env_cfg[k] for k in PARAM_NAMES})
    except ValueError as err:
        raise ConfigError(f"invalid config env: {err}") from None


def _check_env(env) -> GameParams:
    _check_choice(env, "env.", "backend", BACKENDS)
    _check_int(env, "env.", "num_envs", 1)
    if env["backend"] == "pettingzoo" and env["num_envs"] != 1:
        _fail("env.num_envs", env["num_envs"],
              "must be 1 with env.backend=pettingzoo (use env.backend=batched for several games)")
    dog = env["dog"]
    is_checkpoint = dog.startswith(CHECKPOINT_PREFIX) and len(dog) > len(CHECKPOINT_PREFIX)
    if not (dog in DOG_POLICIES or is_checkpoint):
        _fail("env.dog", dog, f"must be one of {sorted(DOG_POLICIES)} or '{CHECKPOINT_PREFIX}PATH'")
    return game_params(env)


def learner_algorithm(model, where: str = "model", schemas=MODEL_SCHEMAS) -> str:
    """A learner section's algorithm (which picks its schema among ``schemas``), checked."""
    if not isinstance(model, Mapping):
        _fail(where, model, "must be a mapping")
    if "algorithm" not in model:
        raise ConfigError(f"missing config key(s) ['{where}.algorithm']")
    _check_choice(model, f"{where}.", "algorithm", schemas)
    return model["algorithm"]


def _check_learner_values(model, where: str) -> None:
    m = f"{where}."
    name = model["name"]
    if not name or "/" in name:
        _fail(f"{where}.name", name, "must be a non-empty name without '/'")
    _check_hidden(model, m, "hidden")
    _check_choice(model, m, "activation", ACTIVATIONS)
    _check_int(model, m, "batch_size", 1)
    _check_real(model, m, "gamma", 0.0, 1.0, low_open=True)
    _check_real(model, m, "tau", 0.0, 1.0, low_open=True)
    _check_int(model, m, "buffer_size", 1)
    if model["algorithm"] not in PPO_ALGORITHMS and model["buffer_size"] < model["batch_size"]:
        _fail(f"{where}.buffer_size", model["buffer_size"], f"must be >= {where}.batch_size={model['batch_size']}")
    _check_real(model, m, "updates_per_frame", 0.0, low_open=True)
    _check_int(model, m, "learning_starts", 0)
    if model["max_grad_norm"] is not None:
        _check_real(model, m, "max_grad_norm", 0.0, low_open=True)
    _check_real(model, m, "reward_scale", 0.0, low_open=True)
    _check_int(model, m, "n_step", 1)
    if model["algorithm"] == "dqn":
        _check_real(model, m, "lr", 0.0, low_open=True)
        _check_choice(model, m, "loss", ("l2", "smooth_l1", "l1"))
        _check_real(model, m, "eps_init", 0.0, 1.0)
        _check_real(model, m, "eps_end", 0.0, model["eps_init"])
        _check_int(model, m, "eps_annealing_episodes", 1)
    elif model["algorithm"] in PPO_ALGORITHMS:
        _check_ppo_values(model, m)
    elif model["algorithm"] == "sac":
        _check_real(model, m, "actor_lr", 0.0, low_open=True)
        _check_real(model, m, "critic_lr", 0.0, low_open=True)
        _check_real(model, m, "alpha_lr", 0.0, low_open=True)
        _check_hidden(model, m, "actor_hidden")
        _check_real(model, m, "alpha_init", 0.0, low_open=True)
        _check_real(model, m, "target_entropy", -math.inf)  # any real number
    else:
        _check_real(model, m, "actor_lr", 0.0, low_open=True)
        _check_real(model, m, "critic_lr", 0.0, low_open=True)
        _check_hidden(model, m, "actor_hidden")
        _check_real(model, m, "sigma_init", 0.0)
        _check_real(model, m, "sigma_end", 0.0, model["sigma_init"])
        _check_real(model, m, "preactivation_penalty", 0.0)
        _check_real(model, m, "preactivation_threshold", 0.0)
        _check_real(model, m, "target_noise", 0.0)
        _check_real(model, m, "target_noise_clip", 0.0)
        _check_int(model, m, "policy_delay", 1)
        _check_int(model, m, "noise_annealing_episodes", 1)


def _check_ppo_values(model, m: str) -> None:
    """PPO's keys (training/ppo.py): its rates, sizes and coefficients, the rollout a whole
    number of minibatches, one update per frame (a whole PPO iteration when a rollout fills)."""
    _check_real(model, m, "actor_lr", 0.0, low_open=True)
    _check_real(model, m, "critic_lr", 0.0, low_open=True)
    _check_hidden(model, m, "actor_hidden")
    _check_int(model, m, "rollout_steps", 1)
    _check_int(model, m, "epochs", 1)
    if model["rollout_steps"] % model["batch_size"]:
        _fail(f"{m}rollout_steps", model["rollout_steps"],
              f"must be a multiple of {m}batch_size={model['batch_size']} (whole minibatches)")
    _check_real(model, m, "gae_lambda", 0.0, 1.0)
    _check_real(model, m, "clip_epsilon", 0.0, 1.0, low_open=True, high_open=True)
    _check_real(model, m, "value_coef", 0.0)
    _check_real(model, m, "entropy_coef", 0.0)
    if model["updates_per_frame"] != 1:
        _fail(f"{m}updates_per_frame", model["updates_per_frame"],
              "must be 1 for PPO (one update, a whole PPO iteration, when a rollout fills)")
    if model["n_step"] != 1:
        _fail(f"{m}n_step", model["n_step"], "must be 1 for PPO (GAE gives its returns)")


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
        _fail(f"{where}.n_step", model["n_step"], "needs env.num_envs=1 with trainer=collector (one game's "
              f"steps in order; env.num_envs={env['num_envs']})")


def resolve_learner(model, where: str = "model", schemas=MODEL_SCHEMAS) -> dict:
    """A learner's section (``where``: its key, e.g. ``model``) checked (its algorithm,
    its keys and types against ``schemas[algorithm]``, e.g. :data:`~.schema.MODEL_SCHEMAS`,
    and its hyper-parameters' values), with the default of every optional key it lacks."""
    schema = schemas[learner_algorithm(model, where, schemas)]
    check_schema(model, schema, where)
    model = with_defaults(model, schema)
    _check_learner_values(model, where)
    return model


def _check_model(model, params: GameParams):
    _check_learner_values(model, "model")
    algorithm, name = model["algorithm"], model["name"]
    if name in PAPER_MODELS:
        for key, want in PAPER_MODELS[name].items():
            got = algorithm if key == "algorithm" else getattr(params, key)
            if got != want:
                where = "model.algorithm" if key == "algorithm" else f"env.{key}"
                _fail(where, got, f"the paper's model {name!r} uses {key}={want!r}; pick the model that has "
                      f"{key}={got!r} or give the run a model.name of its own")
    if params.sheep_action not in ALGORITHM_ACTIONS[algorithm]:
        _fail("env.sheep_action", params.sheep_action,
              f"model.algorithm={algorithm!r} needs one of {list(ALGORITHM_ACTIONS[algorithm])}")


def _check_sections(cfg):
    col = cfg["collector"]
    _check_choice(col, "collector.", "kind", COLLECTORS)
    _check_int(col, "collector.", "frames_per_batch", 1)
    games = cfg["env"]["num_envs"]
    if col["frames_per_batch"] % games:
        _fail("collector.frames_per_batch", col["frames_per_batch"],
              f"must be a multiple of the number of games stepped at once ({games}: env.num_envs)")
    budget = cfg["budget"]
    for key in ("train_episodes", "eval_episodes", "periodic_eval_episodes", "log_every"):
        _check_int(budget, "budget.", key, 1)
    for key in ("eval_every", "checkpoint_every"):  # 0 turns them off
        _check_int(budget, "budget.", key, 0)
    _check_real(budget, "budget.", "select_max_truncation", 0.0, 1.0)
    if budget["select_best"] and budget["eval_every"] == 0:
        _fail("budget.select_best", True, "needs periodic evaluations to select from (budget.eval_every >= 1)")
    log = cfg["logger"]
    _check_choice(log, "logger.", "backend", LOGGERS)
    if log["backend"] == "tensorboard" and importlib.util.find_spec("tensorboard") is None:
        _fail("logger.backend", "tensorboard", "needs the tensorboard package (pip install tensorboard); or use csv")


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
    init = plain.pop("init")
    for key in ("seed", "eval_seed"):
        _check_int(plain, "", key, 0)
    _check_int(plain, "", "num_threads", 1)
    if plain["resume"] and plain["overwrite"]:
        _fail("overwrite", True, "cannot be combined with resume=true")
    if not plain["run_dir"]:
        _fail("run_dir", plain["run_dir"], "must be a non-empty path")
    params = _check_env(plain["env"])
    _check_model(plain["model"], params)
    _check_sections(plain)
    if init is not None:  # null is no init: the resolved config has none
        if not init:
            _fail("init", init, "must be a checkpoint's path (or null)")
        plain["init"] = init
    _check_choice(plain, "", "trainer", TRAINERS)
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
