"""Config validation (dogsheep_marl.training.config and .schema): the schemas'
defaults (the one place: the files under configs/ build on them), their key and
type checks, and their one-line errors that name the key."""

from __future__ import annotations

import copy
import re
import shutil
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from dogsheep_marl.errors import ConfigError
from dogsheep_marl.params import PARAM_NAMES
from dogsheep_marl.training.config import ABSENT_MEANS, ENV_KEYS, config_differences, plain_config, resolve_config
from dogsheep_marl.training.schema import (
    DDPGDogModelSchema, DDPGModelSchema, DQNDogModelSchema, DQNModelSchema, RunSchema, defaults,
)
from dogsheep_marl.training.selfplay_config import resolve_selfplay_config
from dogsheep_marl.training import schema as training_schema
from dogsheep_marl.training.schema_check import check_values
from dogsheep_marl.training.schema_rules import AtLeast, Interval, OneOf, rules

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")


def composed(primary: str, overrides=()) -> dict:
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return plain_config(compose(config_name=primary, overrides=list(overrides)))


@pytest.fixture(scope="module")
def dqn() -> dict:
    return composed("dqn")


def changed(cfg: dict, key: str, value=None, delete=False) -> dict:
    """A copy of ``cfg`` with the dotted ``key`` set to ``value`` (or deleted)."""
    out = copy.deepcopy(cfg)
    *parents, last = key.split(".")
    node = out
    for p in parents:
        node = node[p]
    if delete:
        del node[last]
    else:
        node[last] = value
    return out


def test_the_env_schema_lists_every_game_parameter():
    assert set(ENV_KEYS) == {"backend", "num_envs", "dog", *PARAM_NAMES}


def test_the_resolved_config_keeps_the_given_keys_and_values(dqn):
    cfg, _ = resolve_config(dqn)
    assert OmegaConf.to_container(cfg) == dqn and OmegaConf.is_readonly(cfg)
    cfg, _ = resolve_config(changed(dqn, "model.lr", 1))  # an int where a float is expected
    assert cfg.model.lr == 1 and type(cfg.model.lr) is int
    without = {k: v for k, v in dqn.items() if k != "trainer"}
    assert resolve_config(without)[0].trainer == "population" == RunSchema.trainer  # the one default
    assert "init" not in resolve_config({**dqn, "init": None})[0] and "init" not in resolve_config(without)[0]
    assert resolve_config({**dqn, "init": "x.pt"})[0].init == "x.pt"


@pytest.mark.parametrize(
    ("key", "message"),
    [
        ("model.foo", r"unknown config key\(s\) \['model\.foo'\]; allowed: \[.*'lr'"),
        ("env.bar", r"unknown config key\(s\) \['env\.bar'\]; allowed: \[.*'speed_ratio'"),
        ("collector.threads", r"unknown config key\(s\) \['collector\.threads'\]"),
        ("model.actor_lr", r"unknown config key\(s\) \['model\.actor_lr'\]"),  # a DDPG key in a DQN model
    ],
)
def test_an_unknown_key_in_a_section_is_named(dqn, key, message):
    with pytest.raises(ConfigError, match=message):
        resolve_config(changed(dqn, key, 1))


@pytest.mark.parametrize(
    ("key", "value", "allowed"),
    [
        ("model.lr", "abc", "must be a float"),
        ("model.lr", "1e-3", "must be a float"),  # OmegaConf would convert it
        ("model.batch_size", True, "must be an integer"),  # a bool is not an int
        ("model.batch_size", "64", "must be an integer"),
        ("model.batch_size", 64.0, "must be an integer"),
        ("model.double_dqn", 1, "must be true or false"),
        ("model.max_grad_norm", "x", "must be a float or null"),
        ("model.name", 5, "must be a string"),
        ("logger.progress_bar", "yes", "must be true or false"),
        ("env.dog", 5, "must be a string"),
        ("env.max_cycles", True, "must be an integer"),
        ("seed", "0", "must be an integer"),
        ("init", 5, "must be a string or null"),
        ("env", [1], "must be a mapping"),
    ],
)
def test_a_value_of_the_wrong_type_is_named(dqn, key, value, allowed):
    with pytest.raises(ConfigError, match="^" + re.escape(f"invalid config {key}={value!r}: {allowed}") + "$"):
        resolve_config(changed(dqn, key, value))


@pytest.mark.parametrize("value", [[64, "a"], [64, [1]], [64, True], 64])
def test_a_wrong_type_in_a_list_names_the_list(dqn, value):
    with pytest.raises(ConfigError, match=r"^invalid config model\.hidden=.*: must be a list of integers$"):
        resolve_config(changed(dqn, "model.hidden", value))


def test_the_overrides_of_the_command_line_are_checked_too():
    with pytest.raises(ConfigError, match=r"invalid config model\.hidden=\[64, 'a'\]: must be a list of integers"):
        resolve_config(composed("dqn", ["model.hidden=[64,a]"]))
    with pytest.raises(ConfigError, match=r"invalid config model\.lr='abc': must be a float"):
        resolve_config(composed("dqn", ["model.lr=abc"]))
    with pytest.raises(ConfigError, match=r"unknown config key\(s\) \['model\.lr'\]"):
        resolve_config(composed("ddpg", ["+model.lr=0.1"]))  # the model's keys are its algorithm's


def test_missing_keys_and_the_algorithm_are_named(dqn):
    with pytest.raises(ConfigError, match=r"missing config key\(s\) \['model\.tau'\]"):
        resolve_config(changed(dqn, "model.tau", delete=True))
    with pytest.raises(ConfigError, match=r"missing config key\(s\) \['logger'\]"):
        resolve_config(changed(dqn, "logger", delete=True))
    with pytest.raises(ConfigError, match=r"missing config key\(s\) \['env\.radius', 'model\.lr'\]"):
        resolve_config(changed(changed(dqn, "model.lr", delete=True), "env.radius", delete=True))
    with pytest.raises(ConfigError, match=r"missing config key\(s\) \['model\.algorithm'\]"):
        resolve_config(changed(dqn, "model.algorithm", delete=True))
    with pytest.raises(ConfigError, match=r"model\.algorithm='a2c': must be one of "
                                          r"\['dqn', 'ddpg', 'sac', 'ppo', 'ppo_continuous'\]"):
        resolve_config(changed(dqn, "model.algorithm", "a2c"))


def test_the_self_play_sections_are_checked_by_their_schemas():
    sp = composed("selfplay")
    assert OmegaConf.to_container(resolve_selfplay_config(sp)[0]) == sp
    for key, value, message in [
        ("selfplay.zz", 1, r"unknown config key\(s\) \['selfplay\.zz'\]"),
        ("dog_model.zz", 1, r"unknown config key\(s\) \['dog_model\.zz'\]; allowed: \[.*'observation'"),
        ("selfplay.pool_size", "5", r"invalid config selfplay\.pool_size='5': must be an integer"),
        ("selfplay.dog_init", 5, r"invalid config selfplay\.dog_init=5: must be a string or null"),
        ("dog_model.hidden", [1, "q"], r"invalid config dog_model\.hidden=\[1, 'q'\]: must be a list of integers"),
    ]:
        with pytest.raises(ConfigError, match=message):
            resolve_selfplay_config(changed(sp, key, value))
    with pytest.raises(ConfigError, match=r"missing config key\(s\) \['dog_model\.observation'\]"):
        resolve_selfplay_config(changed(sp, "dog_model.observation", delete=True))
    without = changed(changed(sp, "dog_model.n_step", delete=True), "selfplay.sheep_selection", delete=True)
    cfg = resolve_selfplay_config(without)[0]  # optional keys: their defaults
    assert cfg.dog_model.n_step == 1 and cfg.selfplay.sheep_selection == "last"


def test_select_best_is_the_paper_budgets_default_and_checked():
    ddpg = composed("ddpg")
    assert ddpg["budget"]["select_best"] is True
    assert resolve_config(ddpg)[0].budget.select_best
    with pytest.raises(ConfigError, match=r"budget\.select_best=True: needs periodic evaluations"):
        resolve_config(changed(ddpg, "budget.eval_every", 0))
    with pytest.raises(ConfigError, match=r"invalid config budget\.select_best='yes': must be true or false"):
        resolve_config(changed(ddpg, "budget.select_best", "yes"))
    assert composed("dqn")["budget"]["select_best"] is True  # the paper budget's, for every learner
    assert composed("dqn", ["budget=smoke"])["budget"]["select_best"] is False  # the schema's: the last policy
    sp = composed("selfplay")
    with pytest.raises(ConfigError, match=r"budget\.select_best=True: is for a sheep trained against a fixed dog"):
        resolve_selfplay_config(changed(sp, "budget.select_best", True))


# -- the schemas hold every default once -----------------------------------------------------------
@pytest.mark.parametrize(("primary", "group", "name", "schema"), [
    ("dqn", "model", "dqn", DQNModelSchema), ("ddpg", "model", "ddpg", DDPGModelSchema),
    ("selfplay", "dog_model", "dqn", DQNDogModelSchema), ("selfplay", "dog_model", "ddpg", DDPGDogModelSchema)])
def test_a_learner_file_takes_its_values_from_the_schema(tmp_path, primary, group, name, schema):
    """A variant of the base file that states only its name has every other value the schema's."""
    configs = tmp_path / "configs"
    shutil.copytree(CONFIGS, configs)
    (configs / group / "mine.yaml").write_text(f"# @package _global_\ndefaults:\n  - {name}\n  - _self_\n"
                                               f"{group}:\n  name: mine\n")
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        mine = plain_config(compose(config_name=primary, overrides=[f"{group}=mine"]))[group]
    base = composed(primary, [f"{group}={name}"])[group]
    assert mine == {**base, "name": "mine"}
    stated = {k for k in OmegaConf.load(Path(CONFIGS) / group / f"{name}.yaml").get(group, {})}
    assert {k: v for k, v in base.items() if k not in stated} == \
        {k: v for k, v in defaults(schema).items() if k not in stated}


def test_the_base_files_state_no_default_again():
    """No file under configs/ restates a value the schema it builds on gives (the defaults' one place)."""
    sections = {"model": {"dqn": DQNModelSchema, "ddpg": DDPGModelSchema},
                "dog_model": {"dqn": DQNDogModelSchema, "ddpg": DDPGDogModelSchema}}
    for group, schemas in sections.items():
        for name, schema in schemas.items():
            stated = OmegaConf.to_container(OmegaConf.load(Path(CONFIGS) / group / f"{name}.yaml")).get(group, {})
            assert not {k for k, v in stated.items() if defaults(schema)[k] == v}, (group, name)
    for primary in ("dqn", "ddpg", "selfplay"):
        text = (Path(CONFIGS) / f"{primary}.yaml").read_text()
        assert not re.search(r"^(trainer|seed|eval_seed|num_threads|resume|overwrite):", text, re.M), primary


def test_a_plain_config_lacking_a_later_key_gets_its_default(dqn):
    """Keys added to the schemas after configs were saved (TD3's, n_step, select_best, ...):
    a plain config without them resolves to the default, and config_differences reads a
    saved config without them as made with the default."""
    ddpg = composed("ddpg")
    old = changed(changed(ddpg, "model.twin_critics", delete=True), "budget.select_best", delete=True)
    cfg, _ = resolve_config(changed(old, "model.policy_delay", delete=True))
    assert cfg.model.twin_critics is False and cfg.model.policy_delay == 1 and cfg.budget.select_best is False
    assert {k for k, *_ in config_differences(old, ddpg)} == {"budget.select_best"}  # paper's: true, not the default
    assert not config_differences(changed(old, "budget.select_best", True), ddpg)
    assert config_differences(changed(ddpg, "model.twin_critics", True), old)  # true is not what its absence meant
    assert ABSENT_MEANS["model.preactivation_threshold"] == 0.0 and ABSENT_MEANS["selfplay.sheep_selection"] == "last"
    assert "trainer" not in ABSENT_MEANS and "model.lr" not in ABSENT_MEANS


@pytest.mark.parametrize(("key", "value", "allowed"), [
    ("model.gamma", 1.5, "must be a number in (0.0, 1.0]"),
    ("model.n_step", 0, "must be an integer >= 1"),
    ("budget.select_max_truncation", 2.0, "must be a number in [0.0, 1.0]"),
    ("trainer", "sb3", "must be one of ['population', 'collector']"),
    ("trainer", None, "must be a string"),
])
def test_a_bad_value_names_its_key_and_what_is_allowed(dqn, key, value, allowed):
    with pytest.raises(ConfigError, match="^" + re.escape(f"invalid config {key}={value!r}: {allowed}") + "$"):
        resolve_config(changed(dqn, key, value))
    with pytest.raises(ConfigError, match="^" + re.escape(f"invalid config {key}={value!r}: {allowed}") + "$"):
        resolve_config(changed(changed(dqn, "model.n_step", delete=True), key, value))  # a key left to its default


RULED = [training_schema.DQNModelSchema, training_schema.DDPGModelSchema, training_schema.SACModelSchema, training_schema.PPOModelSchema,
         training_schema.PPOContinuousModelSchema, training_schema.DQNDogModelSchema, training_schema.DDPGDogModelSchema, training_schema.EnvSchema,
         training_schema.CollectorSchema, training_schema.BudgetSchema, training_schema.LoggerSchema, training_schema.SelfPlaySchema]


@pytest.mark.parametrize("section", RULED, ids=lambda s: s.__name__)
def test_every_rule_is_of_a_key_of_its_schema_and_every_default_keeps_its_rule(section):
    """The ranges and choices sit beside the keys (schema_rules): a rule names a key its schema has,
    and each schema's defaults are allowed by its own rules and relations."""
    ruled = rules(section)
    assert ruled and set(ruled) <= set(training_schema.keys(section))
    check_values(training_schema.defaults(section), section, "x")
    if hasattr(section, "relations"):
        assert section.relations(training_schema.defaults(section), "x") == []
    assert set(rules(training_schema.RunSchema)) <= set(training_schema.keys(training_schema.RunSchema))


def test_a_rule_says_what_it_allows_and_an_interval_may_end_at_another_key():
    gamma = Interval("(0, 1]")
    assert gamma.problem(1.0, {}) is None and gamma.problem(0.5, {}) is None
    for bad in (0.0, 1.5, float("nan"), float("inf"), True):
        assert gamma.problem(bad, {}) == "must be a number in (0.0, 1.0]"
    assert Interval("[0, inf)").problem(0, {}) is None and Interval("[0, inf)").problem(float("inf"), {})
    eps_end = Interval("[0, eps_init]")
    assert eps_end.problem(0.5, {"eps_init": 0.9}) is None
    assert eps_end.problem(0.95, {"eps_init": 0.9}) == "must be a number in [0.0, 0.9]"
    assert OneOf(("a", "b")).problem("c", {}) == "must be one of ['a', 'b']"
    assert AtLeast(1).problem(0, {}) == "must be an integer >= 1" and AtLeast(1).problem(1, {}) is None


def test_a_learner_key_breaking_a_relation_is_refused_naming_both_keys(dqn):
    with pytest.raises(ConfigError, match=re.escape("invalid config model.buffer_size=32: must be >= model.batch_size=64")):
        resolve_config(changed(dqn, "model.buffer_size", 32))
    with pytest.raises(ConfigError, match=re.escape("invalid config model.eps_end=0.95: must be a number in [0.0, 0.9]")):
        resolve_config(changed(dqn, "model.eps_end", 0.95))
