"""The reproduction presets: ``configs/reproduce/<name>.yaml``, checked once.

A preset says which runs to train (the Table 2 models at one speed ratio, and
the Fig. 8 models over several; a model is any config of ``configs/model/``; a
preset of ``kind: algorithms`` names the algorithm table's rows instead,
:mod:`.algorithm_preset`),
with which Hydra overrides, and how large the second evaluation is. ``key=value`` overrides (OmegaConf dot-list syntax, e.g.
``n_jobs=1`` or ``table.seeds=[0]``) change it for one invocation.
"""

from __future__ import annotations

import importlib.util
import math

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ..errors import ConfigError
from ..resources import config_dir, launcher_dir, preset_dir

# submitit_local: the submitit plugin's own local launcher (Hydra's hydra/launcher=submitit_local, no file
# here): slurm's launcher code with submitit's local executor, one process per run on this machine, so the
# cluster path is tested without a cluster (docs/reproduce.md). Both need the cluster extra
# (pip install "dogsheep-marl[cluster]": hydra-submitit-launcher).
PLUGIN_LAUNCHERS = ("submitit_local",)
SUBMITIT_LAUNCHERS = ("slurm", "submitit_local")
KEYS = {
    "": ("name", "table", "improvement", "training", "evaluation", "trajectories", "ship_checkpoints",
         "n_jobs", "launcher"),
    "table": ("speed_ratio", "models", "seeds"),
    "improvement": ("speed_ratios", "models", "seeds"),
    "training": ("common", "dqn", "ddpg"),
    "evaluation": ("large_episodes", "seed", "resolution_error"),
}


def available() -> list[str]:
    """The names of the shipped presets."""
    return sorted(p.stem for p in preset_dir().glob("*.yaml"))


def models() -> list[str]:
    """The models a preset may train: the model configs in ``configs/model/`` (the paper's five,
    and any other, e.g. ``td3`` or ``dqn_fine``); each run's algorithm is its config's."""
    return sorted(p.stem for p in (config_dir() / "model").glob("*.yaml"))


def launchers() -> list[str]:
    """The launchers a preset may name: the configs in ``configs/hydra/launcher/`` and ``submitit_local``."""
    return sorted({p.stem for p in launcher_dir().glob("*.yaml")} | set(PLUGIN_LAUNCHERS))


def refuse(key: str, value, allowed: str):
    raise ConfigError(f"invalid preset {key}={value!r}: {allowed}")


def _check_keys(mapping, section: str):
    check_keys_of(mapping, KEYS[section], section)


def check_keys_of(mapping, allowed, section: str):
    """Refuse unknown and missing keys of ``mapping`` (the preset's ``section``), naming them."""
    prefix = f"{section}." if section else ""
    unknown = sorted(set(mapping) - set(allowed))
    missing = [k for k in allowed if k not in mapping]
    if unknown or missing:
        raise ConfigError(f"preset keys: unknown {[prefix + k for k in unknown]}, missing {[prefix + k for k in missing]}; "
                         f"allowed: {[prefix + k for k in allowed]}")


def is_int(v, lowest: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= lowest


def check_ratio(key: str, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (1.0 < v < math.inf):
        refuse(key, v, "must be a speed ratio > 1 (the time-out reward takes a logarithm to base η)")


def check_list(key: str, values, check):
    if not isinstance(values, list) or not values or len(set(map(repr, values))) != len(values):
        refuse(key, values, "must be a non-empty list without repeats")
    for v in values:
        check(key, v)


def check_model(key: str, v):
    if v not in models():
        refuse(key, v, f"must name a model config of configs/model/, from {models()}")


def check_seed(key: str, v):
    if not is_int(v, 0):
        refuse(key, v, "must be an integer >= 0")


def check(preset: dict) -> dict:
    """Check a preset's keys and values; returns it with speed ratios as floats. ``populations``
    (optional) pins which runs train together (:mod:`.pinning`)."""
    pins = preset.pop("populations", None)
    _check_keys(preset, "")
    for section in ("table", "improvement", "training", "evaluation"):
        if not isinstance(preset[section], dict):
            refuse(section, preset[section], "must be a mapping")
        _check_keys(preset[section], section)
    if not isinstance(preset["name"], str) or not preset["name"] or "/" in preset["name"]:
        refuse("name", preset["name"], "must be a non-empty name without '/'")
    table, sweep = preset["table"], preset["improvement"]
    check_ratio("table.speed_ratio", table["speed_ratio"])
    table["speed_ratio"] = float(table["speed_ratio"])
    check_list("table.models", table["models"], check_model)
    check_list("table.seeds", table["seeds"], check_seed)
    check_list("improvement.speed_ratios", sweep["speed_ratios"], check_ratio)
    sweep["speed_ratios"] = [float(v) for v in sweep["speed_ratios"]]
    check_list("improvement.models", sweep["models"], check_model)
    check_list("improvement.seeds", sweep["seeds"], check_seed)
    for key, overrides in preset["training"].items():
        if not isinstance(overrides, list) or not all(isinstance(o, str) and "=" in o for o in overrides):
            refuse(f"training.{key}", overrides, "must be a list of Hydra overrides 'key=value'")
    ev = preset["evaluation"]
    if not is_int(ev["large_episodes"], 1):
        refuse("evaluation.large_episodes", ev["large_episodes"], "must be an integer >= 1")
    check_seed("evaluation.seed", ev["seed"])
    if not isinstance(ev["resolution_error"], bool):
        refuse("evaluation.resolution_error", ev["resolution_error"], "must be true or false")
    if not is_int(preset["trajectories"], 1):
        refuse("trajectories", preset["trajectories"], "must be an integer >= 1")
    check_run_keys(preset)
    return check_pinned(preset, pins)


def check_pinned(preset: dict, pins) -> dict:
    """``preset`` with its ``populations`` (``pins``, taken out before its keys were checked;
    ``None``: none) put back, checked against its plan (:mod:`.pinning`): a bad list is
    refused naming the entry."""
    if pins is not None:
        from . import pinning, sweep

        preset["populations"] = pins
        pinning.pinned_populations(preset, sweep.planned_populations(preset))
    return preset


def check_run_keys(preset: dict) -> dict:
    """Check what every kind of preset has: ``ship_checkpoints``, ``n_jobs`` and ``launcher``."""
    if not isinstance(preset["ship_checkpoints"], bool):
        refuse("ship_checkpoints", preset["ship_checkpoints"], "must be true or false")
    if not is_int(preset["n_jobs"], 1):
        refuse("n_jobs", preset["n_jobs"], "must be an integer >= 1 (runs trained at once)")
    if preset["launcher"] not in launchers():
        files = [name for name in launchers() if name not in PLUGIN_LAUNCHERS]
        refuse("launcher", preset["launcher"], f"must be one of {files} (configs/hydra/launcher/), or 'submitit_local' "
              "(slurm's launcher code run on this machine: the cluster path tested without a cluster)")
    if preset["launcher"] in SUBMITIT_LAUNCHERS and importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None:
        refuse("launcher", preset["launcher"], 'needs the cluster extra: pip install "dogsheep-marl[cluster]" '
              "(hydra-submitit-launcher)")
    return preset


def load(name: str, overrides=()) -> dict:
    """The preset ``name`` with ``key=value`` overrides applied, checked."""
    if name not in available():
        raise ConfigError(f"unknown preset {name!r}; available: {available()} (in {preset_dir()})")
    cfg = OmegaConf.load(preset_dir() / f"{name}.yaml")
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"invalid preset override {item!r}: must be key=value (e.g. n_jobs=1)")
    try:
        cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(overrides)))
    except OmegaConfBaseException as err:
        raise ConfigError(f"invalid preset override {list(overrides)}: {err}") from None
    plain = OmegaConf.to_container(cfg, resolve=True)
    from . import algorithm_preset, selfplay_preset

    if selfplay_preset.is_selfplay(plain):
        return selfplay_preset.check(plain)
    return algorithm_preset.check(plain) if algorithm_preset.is_algorithms(plain) else check(plain)
