"""The configs' schemas: every section's keys, their types and their defaults, as dataclasses.

Each key's default is written here once. :func:`register` stores the schemas'
defaults in Hydra's ConfigStore (group ``schema/<section>``) and the files under
``configs/`` build on them in their defaults lists, each stating only what differs
(``configs/model/dqn_t.yaml``: its name and ``env.timeout_reward``). A config
(Hydra's or a plain mapping) must give every key but those made with :func:`optional`
or :func:`later`; :func:`with_defaults` gives it their defaults. A :func:`later` field
was added after configs were first saved: its default is what a saved config without
it means (:func:`absent_means`).

A plain mapping is checked against a schema by :func:`.schema_check.check_schema`.
"""

from __future__ import annotations

import copy
import dataclasses
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from ..params import GameParams
from .schema_rules import POSITIVE, AtLeast, Fourier, Interval, NotEmpty, Null, OneOf, Prefixed, RunName, Widths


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


ACTIVATIONS = ("relu", "tanh", "elu")


def _game_fields() -> list:
    """Every :class:`~dogsheep_marl.params.GameParams` field a game is made with, with its
    type and its default (written once, there)."""
    game, hints = GameParams(), typing.get_type_hints(GameParams)
    return [(f.name, hints[f.name], field(default=getattr(game, f.name))) for f in dataclasses.fields(GameParams)
            if f.init]


EnvSchema = dataclasses.make_dataclass("EnvSchema", [
    ("backend", str, field(default="pettingzoo")),  # pettingzoo: the PettingZoo env; batched: BatchedDogSheepEnv
    ("num_envs", int, field(default=1)),            # games stepped at once (batched backend only)
    ("dog", str, field(default="scripted")),        # the dog's policy: scripted (eq. 11) or checkpoint:PATH
    *_game_fields(),
], namespace={"RULES": {"backend": OneOf(("pettingzoo", "batched")), "num_envs": AtLeast(1)}})
EnvSchema.__module__ = __name__
EnvSchema.__doc__ = """``env``: how the games run (``backend``, ``num_envs``, ``dog``), and every
:class:`~dogsheep_marl.params.GameParams` field with its default."""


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
    RULES: ClassVar[dict] = {
        "name": RunName(), "hidden": Widths(), "activation": OneOf(ACTIVATIONS), "batch_size": AtLeast(1),
        "gamma": Interval("(0, 1]"), "tau": Interval("(0, 1]"), "buffer_size": AtLeast(1),
        "updates_per_frame": POSITIVE, "learning_starts": AtLeast(0), "max_grad_norm": POSITIVE,
        "reward_scale": POSITIVE, "n_step": AtLeast(1)}

    @staticmethod
    def relations(m: Mapping, where: str) -> list[tuple[str, str]]:
        """Each key of the learner ``m`` whose value breaks a relation to another key, with
        what is allowed (``where``: the section's key): a replay holds a batch."""
        if m["buffer_size"] < m["batch_size"]:
            return [("buffer_size", f"must be >= {where}.batch_size={m['batch_size']}")]
        return []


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
    SHEEP_ACTIONS: ClassVar[tuple] = ("attenuated", "fixed", "discrete")  # the action sets it acts in
    RULES: ClassVar[dict] = {"lr": POSITIVE, "loss": OneOf(("l2", "smooth_l1", "l1")), "eps_init": Interval("[0, 1]"),
                             "eps_end": Interval("[0, eps_init]"), "eps_annealing_episodes": AtLeast(1)}


@dataclass
class ActorOptions:
    """A continuous sheep's actor options (DDPG's and TD3's, PPO's continuous one), each off by
    default, added after configs were first saved: what it reads, and what it starts from."""

    init_actor: Optional[str] = later(None)  # checkpoint:PATH: the actor starts from that sheep's network (init_actor.py)
    observation: str = later("full")          # the actor's columns: full, all 7; relative, (rs, dtheta) only
    actor_fourier: Optional[list] = later(None)  # [k, sigma]: Fourier features of those feed the actor (models.py)
    RULES: ClassVar[dict] = {
        "init_actor": Prefixed("checkpoint:", "a sheep checkpoint whose actor starts the learner's"),
        "observation": OneOf(("full", "relative")), "actor_fourier": Fourier()}


@dataclass
class DDPGModelSchema(ActorOptions, ModelSchema):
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
    SHEEP_ACTIONS: ClassVar[tuple] = ("continuous",)
    RULES: ClassVar[dict] = {
        "actor_lr": POSITIVE, "critic_lr": POSITIVE, "actor_hidden": Widths(), "sigma_init": Interval("[0, inf)"),
        "sigma_end": Interval("[0, sigma_init]"), "preactivation_penalty": Interval("[0, inf)"),
        "preactivation_threshold": Interval("[0, inf)"), "target_noise": Interval("[0, inf)"),
        "target_noise_clip": Interval("[0, inf)"), "policy_delay": AtLeast(1), "noise_annealing_episodes": AtLeast(1)}


@dataclass
class SACModelSchema(ModelSchema):
    """SAC (Haarnoja et al. 2018, automatic temperature; not a paper model;
    dogsheep_marl/training/sac.py, configs/model/sac.yaml). The network sizes, discount,
    replay and update rate are DDPG's (DDPGModelSchema), so the two compare on one footing;
    no full-budget run has tuned them."""

    name: str = "sac"
    algorithm: str = "sac"
    hidden: list[int] = widths(128, 128)  # each critic's hidden layers (DDPG's)
    gamma: float = 0.999            # DDPG's
    buffer_size: int = 100000       # DDPG's
    updates_per_frame: float = 2.0  # DDPG's
    actor_lr: float = 1.0e-3
    critic_lr: float = 1.0e-3
    alpha_lr: float = 3.0e-4        # Adam on each member's log(alpha), the entropy temperature
    actor_hidden: list[int] = widths(128, 128)  # the actor's (two outputs: the mean and the log-std)
    alpha_init: float = 1.0         # alpha at the start (TorchRL's SACLoss default)
    target_entropy: float = -1.0    # the policy entropy alpha is tuned toward: minus the action's dimension
    SHEEP_ACTIONS: ClassVar[tuple] = ("continuous",)
    RULES: ClassVar[dict] = {"actor_lr": POSITIVE, "critic_lr": POSITIVE, "alpha_lr": POSITIVE, "actor_hidden": Widths(),
                             "alpha_init": POSITIVE, "target_entropy": Interval("[-inf, inf)")}


@dataclass
class PPOModelSchema(ModelSchema):
    """PPO (Schulman et al. 2017, the clipped surrogate and GAE; not a paper model;
    dogsheep_marl/training/ppo.py, configs/model/ppo.yaml): on-policy, for the discrete sets
    (a categorical policy); ``ppo_continuous`` is the same for the continuous set. The values
    are the common PPO defaults (CleanRL's, Stable-Baselines3's) at this game's scale; no
    full-budget run has tuned them. ``buffer_size``, ``learning_starts`` and ``tau`` mean
    nothing to it (no replay, no targets); ``updates_per_frame`` must be 1 and ``n_step`` 1."""

    name: str = "ppo"
    algorithm: str = "ppo"
    hidden: list[int] = widths(64, 64)        # the value network's hidden layers
    actor_hidden: list[int] = widths(64, 64)  # the policy's (its checkpoint's network)
    gamma: float = 0.99
    buffer_size: int = 1                      # unused (no replay)
    updates_per_frame: float = 1.0            # must be 1: one update (a whole PPO iteration) when a rollout fills
    learning_starts: int = 0                  # unused
    max_grad_norm: Optional[float] = 0.5      # each network's own clip, per member
    batch_size: int = 64                      # the minibatch
    actor_lr: float = 3.0e-4
    critic_lr: float = 3.0e-4
    rollout_steps: int = 1024                 # frames of each member's rollout (a multiple of batch_size)
    epochs: int = 10                          # passes over a rollout
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    value_coef: float = 0.5                   # c_V of the value loss (TorchRL's critic_coeff)
    entropy_coef: float = 0.01                # c_H of the entropy bonus (TorchRL's entropy_coeff)
    normalize_advantage: bool = True          # standardise the advantages over each minibatch
    target_kl: Optional[float] = later(None)  # a member whose approximate KL passes it stops its iteration's steps
    SHEEP_ACTIONS: ClassVar[tuple] = ("attenuated", "fixed", "discrete")
    RULES: ClassVar[dict] = {
        "actor_lr": POSITIVE, "critic_lr": POSITIVE, "actor_hidden": Widths(), "rollout_steps": AtLeast(1),
        "epochs": AtLeast(1), "gae_lambda": Interval("[0, 1]"), "clip_epsilon": Interval("(0, 1)"),
        "value_coef": Interval("[0, inf)"), "entropy_coef": Interval("[0, inf)"), "target_kl": POSITIVE}

    @staticmethod
    def relations(m: Mapping, where: str) -> list[tuple[str, str]]:
        """A rollout of whole minibatches, one update (a whole PPO iteration) when it fills,
        GAE's returns (no n-step window); no replay."""
        out = []
        if m["rollout_steps"] % m["batch_size"]:
            out.append(("rollout_steps", f"must be a multiple of {where}.batch_size={m['batch_size']} (whole minibatches)"))
        if m["updates_per_frame"] != 1:
            out.append(("updates_per_frame", "must be 1 for PPO (one update, a whole PPO iteration, when a rollout fills)"))
        if m["n_step"] != 1:
            out.append(("n_step", "must be 1 for PPO (GAE gives its returns)"))
        return out


@dataclass
class PPOContinuousModelSchema(ActorOptions, PPOModelSchema):
    """PPO for the continuous set: a tanh-squashed Gaussian (dogsheep_marl/training/ppo.py,
    configs/model/ppo_continuous.yaml); the values are PPOModelSchema's. With ``init_actor``
    the mean starts from that sheep's network and the log-std at ``init_log_std``."""

    name: str = "ppo_continuous"
    algorithm: str = "ppo_continuous"
    entropy_coef: float = 0.0                 # the Gaussian's entropy bonus off (CleanRL's continuous default)
    log_std_min: float = later(-5.0)          # the log-std's floor (SAC's); the log-std's ceiling is 2
    init_log_std: float = later(-1.0)         # with init_actor: the started policy's log-std, every state's
    SHEEP_ACTIONS: ClassVar[tuple] = ("continuous",)
    RULES: ClassVar[dict] = {"log_std_min": Interval("[-20, 2)"), "init_log_std": Interval("[log_std_min, 2]")}


@dataclass
class CollectorSchema:
    kind: str = "single"            # torchrl.collectors.Collector in this process (it drives the learner there)
    frames_per_batch: int = 10
    RULES: ClassVar[dict] = {"kind": OneOf(("single",)), "frames_per_batch": AtLeast(1)}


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
    RULES: ClassVar[dict] = {**{k: AtLeast(1) for k in ("train_episodes", "eval_episodes", "periodic_eval_episodes",
                                                         "log_every")},
                             "eval_every": AtLeast(0), "checkpoint_every": AtLeast(0),  # 0 turns them off
                             "select_max_truncation": Interval("[0, 1]")}


@dataclass
class LoggerSchema:
    backend: str = "csv"            # csv, tensorboard or none
    progress_bar: bool = True
    RULES: ClassVar[dict] = {"backend": OneOf(("csv", "tensorboard", "none"))}


@dataclass
class RunSchema:
    """A whole run. ``model`` is a :class:`ModelSchema`: the caller sets the
    algorithm's own (``RunSchema(model=DQNModelSchema())``). ``init: null`` is no ``init``."""

    trainer: str = optional("population")  # population: the stacked trainer; collector: TorchRL's Collector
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
    RULES: ClassVar[dict] = {"seed": AtLeast(0), "eval_seed": AtLeast(0), "num_threads": AtLeast(1),
                             "run_dir": NotEmpty("a non-empty path"), "init": NotEmpty("a checkpoint's path (or null)"),
                             "trainer": OneOf(("population", "collector"))}


# Self-play's own sections (:mod:`.selfplay_config`): the dog's learners, the sheep's machinery.
@dataclass
class DQNDogModelSchema(DQNModelSchema):
    name: str = "dqn_dog"
    observation: str = "relative"   # relative: the policy reads only (rs, dtheta); full: all 7 features
    RULES: ClassVar[dict] = {"observation": OneOf(("full", "relative"))}


@dataclass
class DDPGDogModelSchema(DDPGModelSchema):
    name: str = "ddpg_dog"
    hidden: list[int] = widths(64, 64)
    gamma: float = 0.95
    buffer_size: int = 10000
    updates_per_frame: float = 1.0
    actor_hidden: list[int] = widths(64, 64)
    observation: str = "relative"   # relative: the actor reads only (rs, dtheta); full: all 7 features
    RULES: ClassVar[dict] = {"init_actor": Null("a dog's learner starts from selfplay.dog_init, not a sheep's actor")}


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
    # last: the final dog; least_exploitable: the graded dog whose exact best response escapes least
    dog_selection: str = later("last")
    RULES: ClassVar[dict] = {
        "schedule": OneOf(("simultaneous", "alternating")), "phase_episodes": AtLeast(1), "first": OneOf(("dog", "sheep")),
        "pool_size": AtLeast(0), "pool_every": AtLeast(1), "pool_probability": Interval("[0, 1]"),
        "opponent_every": AtLeast(1), "dog_init": NotEmpty("a checkpoint's path or null"),
        "sheep_init": NotEmpty("a checkpoint's path or null"), "best_response_episodes": AtLeast(1),
        "sheep_selection": OneOf(("last", "least_exploitable")), "dog_selection": OneOf(("last", "least_exploitable"))}


MODEL_SCHEMAS = {"dqn": DQNModelSchema, "ddpg": DDPGModelSchema, "sac": SACModelSchema, "ppo": PPOModelSchema,
                 "ppo_continuous": PPOContinuousModelSchema}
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
