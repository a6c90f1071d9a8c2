"""The config of an imitation run (``train/imitation.py``, ``configs/imitation.yaml``): its
schema, every default and type once (registered in Hydra's ConfigStore as
``schema/imitation`` and ``schema/imitation_run``), and its check, which names the first
bad key and what it allows. What each key does: :mod:`.imitation`, :mod:`.imitation_teacher`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from hydra.core.config_store import ConfigStore

from ..errors import ConfigError
from ..params import GameParams
from . import models
from .imitation_teacher import TEACHERS
from .schema import EnvSchema, defaults

METHODS = ("bc", "dagger")
SCHEDULES = ("constant", "one_cycle")


@dataclass
class ImitationSchema:
    """``imitation``: the dataset, the fits and the network (:mod:`.imitation`'s docstring)."""

    method: str = "bc"              # bc: behaviour cloning; dagger: BC, then DAgger iterations
    hidden: Optional[list[int]] = None  # the network's hidden widths (null: DQN's [64, 64] / DDPG's actor [128, 128])
    activation: str = "relu"
    episodes: int = 2000            # games the oracle plays for the behaviour-cloning dataset
    dagger_iterations: int = 4      # dagger: plays of the current network, each labelled, aggregated and refitted
    dagger_episodes: int = 1000     # dagger: games per iteration
    beta: float = 0.0               # dagger: probability that the oracle takes a step instead of the network
    epochs: int = 30                # passes over the dataset per fit
    batch_size: int = 512
    lr: float = 1.0e-3
    eval_episodes: int = 10000      # the grade's starts
    resolution_error: bool = True   # the grade also solves the oracle at the fine resolution
    teacher: str = "oracle"         # who labels the states: oracle, or hold (continuous; imitation_teacher)
    hold_shift: float = 0.0         # hold: its dash's action from radius 100 on, moved this towards the radial
    knife_weight: float = 0.0       # added to the loss weight of the knife-edge states (imitation_teacher)
    schedule: str = "constant"      # constant: lr throughout; one_cycle: each fit its own Adam, lr its one-cycle peak
    features: str = "full"          # the observation columns the network reads (models.OBSERVATION_FEATURES)
    fourier: Optional[list] = None  # [k, sigma]: Fourier features of those columns feed it (models.FourierFeatures)


@dataclass
class ImitationRunSchema:
    seed: int = 0                   # torch's init, the starts of the plays, the minibatches, the beta draws
    eval_seed: int = 0              # the grade's start states
    num_threads: int = 1
    run_dir: str = "runs/imitation/${env.sheep_action}/eta${env.speed_ratio}/seed${seed}"
    overwrite: bool = False
    env: EnvSchema = field(default_factory=EnvSchema)
    imitation: ImitationSchema = field(default_factory=ImitationSchema)


def register() -> None:
    """Store the schemas' defaults in Hydra's ConfigStore (``schema/imitation``, ``schema/imitation_run``)."""
    store = ConfigStore.instance()
    store.store(group="schema/imitation", name="default", node=defaults(ImitationSchema))
    top = {k: v for k, v in defaults(ImitationRunSchema).items() if not isinstance(v, dict)}
    store.store(group="schema/imitation_run", name="default", node=top)


register()


# -- the config ---------------------------------------------------------------------------------
def _fail(key: str, value, why: str):
    raise ConfigError(f"invalid config {key}={value!r}: {why}")


def _int(cfg, key, low):
    v = cfg[key.split(".")[-1]]
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        _fail(key, v, f"must be an integer >= {low}")
    return v


def check_config(cfg) -> tuple[dict, GameParams]:
    """The run's config as plain containers, checked (a :class:`ConfigError` naming the
    first bad key), and its game."""
    from omegaconf import DictConfig, OmegaConf

    plain = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    for section, schema in (("imitation", ImitationSchema), ("env", EnvSchema)):
        if not isinstance(plain.get(section), dict):
            _fail(section, plain.get(section), "must be a mapping")
        unknown = sorted(set(plain[section]) - {f for f in defaults(schema)})
        if unknown:
            _fail(f"{section}.{unknown[0]}", plain[section][unknown[0]], f"unknown key; known: {sorted(defaults(schema))}")
        plain[section] = {**defaults(schema), **plain[section]}
    im = plain["imitation"]
    if im["method"] not in METHODS:
        _fail("imitation.method", im["method"], f"must be one of {list(METHODS)}")
    hidden = im["hidden"]
    if hidden is not None and (not isinstance(hidden, list) or not hidden or not all(
            isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden)):
        _fail("imitation.hidden", hidden, "must be null or a non-empty list of integers >= 1")
    if im["activation"] not in models.ACTIVATIONS:
        _fail("imitation.activation", im["activation"], f"must be one of {sorted(models.ACTIVATIONS)}")
    for key, low in (("episodes", 1), ("dagger_iterations", 0), ("dagger_episodes", 1), ("epochs", 1),
                     ("batch_size", 1), ("eval_episodes", 1)):
        _int(im, f"imitation.{key}", low)
    beta = im["beta"]
    if isinstance(beta, bool) or not isinstance(beta, (int, float)) or not 0.0 <= beta <= 1.0:
        _fail("imitation.beta", beta, "must be a number in [0, 1]")
    lr = im["lr"]
    if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not 0.0 < lr < math.inf:
        _fail("imitation.lr", lr, "must be a finite number > 0")
    if not isinstance(im["resolution_error"], bool):
        _fail("imitation.resolution_error", im["resolution_error"], "must be true or false")
    for key, allowed in (("teacher", TEACHERS), ("schedule", SCHEDULES), ("features", tuple(models.OBSERVATION_FEATURES))):
        if im[key] not in allowed:
            _fail(f"imitation.{key}", im[key], f"must be one of {list(allowed)}")
    for key in ("hold_shift", "knife_weight"):
        v = im[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v < math.inf:
            _fail(f"imitation.{key}", v, "must be a finite number >= 0")
    fourier = im["fourier"]
    if fourier is not None:
        fourier = list(fourier) if isinstance(fourier, (list, tuple)) else fourier
        if isinstance(fourier, list) and len(fourier) == 2 and isinstance(fourier[0], float) and fourier[0].is_integer():
            fourier[0] = int(fourier[0])  # [256.0, 8] from a typed list
        if not models.valid_fourier(fourier):
            _fail("imitation.fourier", im["fourier"], models.FOURIER_RULE.problem(fourier, {}))
        im["fourier"] = [fourier[0], float(fourier[1])]
    for key in ("seed", "eval_seed"):
        if isinstance(plain.get(key), bool) or not isinstance(plain.get(key), int):
            _fail(key, plain.get(key), "must be an integer")
    if isinstance(plain.get("num_threads"), bool) or not isinstance(plain.get("num_threads"), int) \
            or plain["num_threads"] < 1:
        _fail("num_threads", plain.get("num_threads"), "must be an integer >= 1")
    if not isinstance(plain.get("overwrite"), bool):
        _fail("overwrite", plain.get("overwrite"), "must be true or false")
    if not isinstance(plain.get("run_dir"), str) or not plain["run_dir"]:
        _fail("run_dir", plain.get("run_dir"), "must be a non-empty path")
    if im["teacher"] == "hold" and plain["env"]["sheep_action"] != "continuous":
        _fail("imitation.teacher", "hold", "the hold turns by any deflection: env.sheep_action must be 'continuous' "
              f"(it is {plain['env']['sheep_action']!r}); use teacher=oracle")
    if plain["env"]["dog"] != "scripted":
        _fail("env.dog", plain["env"]["dog"], "imitation is of the oracle against the scripted dog: must be 'scripted'")
    game = {k: v for k, v in plain["env"].items() if k not in ("backend", "num_envs", "dog")}
    try:
        params = GameParams(**game)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"invalid config env: {err}") from None
    return plain, params
