"""The algorithm table's preset (``configs/reproduce/algorithms.yaml``, ``kind: algorithms``), checked once.

Where the paper's presets name Table 2's and Fig. 8's models, this one names the
*rows* of the algorithm table (issue #28): every learner row is a run name (its
``model.name``, the folder its runs go to) with a model config of ``configs/model/``
and the Hydra overrides that put it in its action set and give it its budget; every
imitation row is a run name with a method (``bc``, ``dagger``) and the action set
whose RL policy network it imitates with (``dogsheep_marl.training.imitation``), and
optionally the imitation config it composes (``config``, default ``imitation``:
``configs/imitation_knife_edge.yaml`` is a recipe of its own, its runs trained one per process).
A learner row may start its actor from an imitation row's networks (``start_from: <row>``:
each run from that row's run of the same speed ratio and seed, ``model.init_actor``,
imitation pre-training then RL); such a row trains after the imitation rows, one run per
population (:func:`.sweep.planned_populations`).
Every row is trained at every speed ratio of ``speed_ratios`` and every seed of
``seeds``. A bad key or value is refused naming it and what is allowed.
"""

from __future__ import annotations

import re

from ..errors import ConfigError
from ..params import SHEEP_ACTION_SETS
from . import preset as presets

KIND = "algorithms"
KEYS = {
    "": ("name", "kind", "speed_ratios", "seeds", "learners", "imitation", "training", "ship_checkpoints",
         "n_jobs", "launcher"),
    "training": ("common", "imitation"),
}
ROW_NAME = re.compile(r"[A-Za-z][\w\-]*")  # a run folder's name, and a Hydra override's value unquoted
LEARNER_KEYS = ("model", "overrides")
IMITATION_KEYS = ("method", "sheep_action", "overrides")
OPTIONAL_KEYS = {"imitation": ("config",),  # config: the imitation config a row composes (configs/<config>.yaml)
                 "learners": ("start_from",)}  # start_from: the imitation row whose networks start its actors


def is_algorithms(preset: dict) -> bool:
    """Whether ``preset`` is an algorithm table's (``kind: algorithms``)."""
    return preset.get("kind") == KIND


def check_overrides(key: str, overrides):
    if not isinstance(overrides, list) or not all(isinstance(o, str) and "=" in o for o in overrides):
        presets.refuse(key, overrides, "must be a list of Hydra overrides 'key=value'")


def _check_row(section: str, name, row, keys):
    if not isinstance(name, str) or not ROW_NAME.fullmatch(name):
        presets.refuse(f"{section}", name, "row names must be run names: a letter, then letters, digits, _ or -")
    if not isinstance(row, dict):
        presets.refuse(f"{section}.{name}", row, f"must be a mapping with keys {list(keys)}")
    unknown = sorted(set(row) - set(keys) - set(OPTIONAL_KEYS.get(section, ())))
    missing = [k for k in keys if k not in row]
    if unknown or missing:
        raise ConfigError(f"preset keys: unknown {[f'{section}.{name}.{k}' for k in unknown]}, missing "
                          f"{[f'{section}.{name}.{k}' for k in missing]}; allowed: {[f'{section}.{name}.{k}' for k in keys]}")
    check_overrides(f"{section}.{name}.overrides", row["overrides"])


def check(preset: dict) -> dict:
    """Check an algorithm table's preset; returns it with speed ratios as floats. ``populations``
    (optional) pins which runs train together (:mod:`.pinning`)."""
    pins = preset.pop("populations", None)
    presets.check_keys_of(preset, KEYS[""], "")
    if not isinstance(preset["training"], dict):
        presets.refuse("training", preset["training"], "must be a mapping")
    presets.check_keys_of(preset["training"], KEYS["training"], "training")
    if not isinstance(preset["name"], str) or not preset["name"] or "/" in preset["name"]:
        presets.refuse("name", preset["name"], "must be a non-empty name without '/'")
    presets.check_list("speed_ratios", preset["speed_ratios"], presets.check_ratio)
    preset["speed_ratios"] = [float(v) for v in preset["speed_ratios"]]
    presets.check_list("seeds", preset["seeds"], presets.check_seed)
    for section, keys in (("learners", LEARNER_KEYS), ("imitation", IMITATION_KEYS)):
        rows = preset[section]
        if not isinstance(rows, dict) or (section == "learners" and not rows):
            presets.refuse(section, rows, "must be a mapping of row name -> row" + (" (at least one)" if section ==
                                                                                   "learners" else ""))
        for name, row in rows.items():
            _check_row(section, name, row, keys)
    both = sorted(set(preset["learners"]) & set(preset["imitation"]))
    if both:
        presets.refuse(f"imitation.{both[0]}", both[0], "is a learner's row name too: every row needs a name of its own")
    for name, row in preset["learners"].items():
        if row["model"] not in presets.models():
            presets.refuse(f"learners.{name}.model", row["model"],
                          f"must name a model config of configs/model/, from {presets.models()}")
        if "start_from" in row and row["start_from"] not in preset["imitation"]:
            presets.refuse(f"learners.{name}.start_from", row["start_from"],
                          f"must name an imitation row of this preset, from {list(preset['imitation'])}")
    from ..training.imitation_config import METHODS

    for name, row in preset["imitation"].items():
        if row["method"] not in METHODS:
            presets.refuse(f"imitation.{name}.method", row["method"], f"must be one of {list(METHODS)}")
        if row["sheep_action"] not in SHEEP_ACTION_SETS:
            presets.refuse(f"imitation.{name}.sheep_action", row["sheep_action"],
                          f"must be one of {list(SHEEP_ACTION_SETS)}")
        config = row.get("config", "imitation")
        if not isinstance(config, str) or not config.startswith("imitation") or \
                not (presets.config_dir() / f"{config}.yaml").is_file():
            presets.refuse(f"imitation.{name}.config", config,
                          "must name an imitation config of configs/ (imitation, or one built on it: imitation_*.yaml)")
    for key in KEYS["training"]:
        check_overrides(f"training.{key}", preset["training"][key])
    presets.check_run_keys(preset)
    return presets.check_pinned(preset, pins)


def learner(preset: dict, name: str) -> tuple[str, list[str]]:
    """The model config a learner row trains (``configs/model/<config>.yaml``) and its overrides;
    the row's name is its runs' ``model.name``."""
    row = preset["learners"][name]
    return row["model"], [f"model.name={name}", *row["overrides"]]


def start_from(preset: dict, name: str) -> str | None:
    """The imitation row whose networks start learner row ``name``'s actors (``None``: its own draws)."""
    return preset["learners"][name].get("start_from")


def planned_runs(preset: dict) -> list[tuple[str, float, int]]:
    """Every learner run ``(row, speed ratio, seed)``, in launch order."""
    return [(name, eta, seed) for name in preset["learners"] for eta in preset["speed_ratios"] for seed in preset["seeds"]]


def planned_imitation(preset: dict) -> list[tuple[str, float, int]]:
    """Every imitation run ``(row, speed ratio, seed)``."""
    return [(name, eta, seed) for name in preset["imitation"] for eta in preset["speed_ratios"] for seed in preset["seeds"]]


def imitation_config(preset: dict, runs, name: str, speed_ratio: float, seed: int) -> dict:
    """An imitation run's resolved config (``configs/imitation.yaml`` with the preset's overrides)."""
    from .compose import run_config
    from .sweep import run_dir

    row = preset["imitation"][name]
    overrides = [*row["overrides"], *preset["training"]["imitation"], f"imitation.method={row['method']}",
                 f"env.sheep_action={row['sheep_action']}"]
    return run_config(row.get("config", "imitation"), overrides, {"env.speed_ratio": speed_ratio, "seed": seed,
                                               "run_dir": str(run_dir(runs, name, speed_ratio, seed))})
