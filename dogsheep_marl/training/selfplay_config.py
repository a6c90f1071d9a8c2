"""The self-play configuration: the training config's sections plus the dog's learner and the schedule.

A self-play run is described by the sections of :mod:`.config` (``env``,
``model``, ``collector``, ``budget``, ``logger`` and the top-level keys), read
the same way, plus:

* ``model``: the *sheep's* learner, as in the scripted-dog training;
* ``dog_model``: the *dog's* learner: the same keys (``dqn`` needs
  ``env.dog_action=discrete``, ``ddpg`` needs ``continuous``) and
  ``observation``: ``full`` or ``relative`` (the policy reads only the
  ``(rs, Δθ)`` features, :data:`.models.OBSERVATION_FEATURES`);
* ``selfplay``: the schedule, the opponent pool and which sheep and dog the run
  ends with (``sheep_selection``, ``dog_selection``; the rules of every key:
  :class:`.schema.SelfPlaySchema`) (:data:`SELFPLAY_KEYS`).

``env.dog`` names the *reference* dog the learned one is graded beside (the
scripted dog of eq. 11 by default). Self-play runs in one process
(``collector.kind=single``, any ``env.backend``); on the population trainer it resumes (``resume=true``).
"""

from __future__ import annotations

import os

from collections.abc import Mapping

from omegaconf import DictConfig, OmegaConf

from ..errors import ConfigError
from ..params import GameParams
from .config import refuse, plain_config, resolve_config, resolve_learner, trainer_of
from .schema import DOG_MODEL_SCHEMAS, SelfPlaySchema, keys, with_defaults
from .schema_rules import rules
from .schema_check import check_schema, check_values

SIDES = rules(SelfPlaySchema)["first"].allowed  # ("dog", "sheep")
# The dog's action set each algorithm can act in.
DOG_ACTIONS = {"dqn": "discrete", "ddpg": "continuous"}
# The schedule and the opponent pool: their meanings and types are schema.SelfPlaySchema's.
SELFPLAY_KEYS = keys(SelfPlaySchema)


def _resolve_selfplay(section: Mapping) -> dict:
    check_schema(section, SelfPlaySchema, "selfplay")
    section = with_defaults(section, SelfPlaySchema)
    check_values(section, SelfPlaySchema, "selfplay")
    return section


def _resolve_dog_model(model: Mapping, params: GameParams) -> dict:
    model = resolve_learner(model, "dog_model", DOG_MODEL_SCHEMAS)
    want = DOG_ACTIONS[model["algorithm"]]
    if params.dog_action != want:
        refuse("env.dog_action", params.dog_action, f"dog_model.algorithm={model['algorithm']!r} needs {want!r}")
    return model


def resolve_selfplay_config(cfg) -> tuple[DictConfig, GameParams]:
    """Resolve and check a self-play config (an optional key it lacks gets its schema's
    default); returns it read-only with its game parameters. A bad value raises
    ``ConfigError`` naming its key."""
    plain = plain_config(cfg)
    for key in ("dog_model", "selfplay"):
        if key not in plain:
            raise ConfigError(f"missing config key(s) [{key!r}]")
        if not isinstance(plain[key], Mapping):
            refuse(key, plain[key], "must be a mapping")
    dog_model, selfplay = plain.pop("dog_model"), plain.pop("selfplay")
    if "init" in plain:
        refuse("init", plain["init"], "is not a self-play key: use selfplay.sheep_init (and selfplay.dog_init)")
    if isinstance(plain.get("budget"), Mapping) and plain["budget"].get("select_best"):
        refuse("budget.select_best", True, "is for a sheep trained against a fixed dog; self-play chooses its sheep by "
              "selfplay.sheep_selection (last or least_exploitable)")
    training, params = resolve_config(plain)
    if training.resume and trainer_of(training) == "collector":
        refuse("resume", True, "self-play on the collector trainer does not resume (the population trainer's does, "
              "trainer=population); use overwrite=true or another run_dir")
    if training.collector.kind != "single":
        refuse("collector.kind", training.collector.kind,
              "self-play needs 'single' (it swaps opponents in-process); use env.backend=batched for parallel games")
    dog_model = _resolve_dog_model(dog_model, params)
    for where, section in (("model", training.model), ("dog_model", dog_model)):
        if section["n_step"] != 1:
            refuse(f"{where}.n_step", section["n_step"], "is for a sheep trained against the scripted dog; "
                  "self-play learns from one-step transitions (n_step=1)")
    selfplay = _resolve_selfplay(selfplay)
    for side in ("sheep", "dog"):
        if selfplay[f"{side}_selection"] == "least_exploitable" and training.budget.eval_every == 0:
            refuse(f"selfplay.{side}_selection", "least_exploitable",
                  "chooses among the periodic gradings; budget.eval_every=0 has none (use 'last', or eval_every >= 1)")
    if selfplay["dog_selection"] == "least_exploitable" and dog_model["observation"] != "relative":
        refuse("selfplay.dog_selection", "least_exploitable", "chooses by the dog's exact best response, which the "
              "DP solves only for a dog that reads (rs, dtheta): needs dog_model.observation=relative (or use 'last')")
    resolved = OmegaConf.create({**OmegaConf.to_container(training), "dog_model": dog_model, "selfplay": selfplay})
    OmegaConf.set_readonly(resolved, True)
    return resolved, params


def selfplay_compatible(cfgs) -> None:
    """Refuse self-play members that cannot share a population, naming the key that differs."""
    first = cfgs[0]
    for cfg in cfgs:
        for side in SIDES:
            if cfg.selfplay[f"{side}_init"] is not None:
                raise ConfigError(f"invalid config selfplay.{side}_init={cfg.selfplay[f'{side}_init']!r}: starting "
                                  "from a checkpoint is the collector trainer's (add trainer=collector)")
    for cfg in cfgs:
        for section in ("model", "dog_model", "selfplay"):
            for key in sorted(set(first[section]) | set(cfg[section])):
                if key != "name" and first[section].get(key) != cfg[section].get(key):
                    raise ConfigError(f"invalid population: {section}.{key} differs between members "
                                      f"({first[section].get(key)!r}, {cfg[section].get(key)!r}); a population "
                                      "shares its learners and schedule")
        for key in ("sheep_action", "dog_action", "n_deflections", "sheep_spawn"):
            if first.env[key] != cfg.env[key]:
                raise ConfigError(f"invalid population: env.{key} differs between members "
                                  f"({first.env[key]!r}, {cfg.env[key]!r}); a population shares its action sets")
    dirs = [os.path.abspath(c.run_dir) for c in cfgs]
    if len(set(dirs)) != len(dirs):
        raise ConfigError("invalid population: two members share a run_dir")
