"""Imitation of the oracle: behaviour cloning and DAgger on the oracle's actions.

This is not reinforcement learning. The network is *told the answer*: at every
state of its dataset it is given the action the exact oracle
(:func:`dogsheep_marl.analysis.oracle.solve`, against eq. 11's scripted dog, of
the game's own sheep action set) takes there, and it is fitted to it by
supervised learning. What such a network reaches is the *representational
ceiling* of its architecture: how close a network of that width can get to the
optimum when the learner's search is taken out of the question. Beside an RL row
of the algorithm table it separates "the learner did not find it" (RL far below
imitation) from "the network cannot hold it" (imitation itself below the oracle).

**The networks.** Exactly the RL learners' policy networks, so the rows compare:
for a discrete sheep action set (``attenuated``, ``fixed``, ``discrete``) DQN's
Q-network (:func:`.models.q_network`, its outputs read as logits, acting by
``argmax`` as DQN does), for ``continuous`` DDPG's actor
(:func:`.models.actor_network`, tanh output in ``[−1, 1]``). ``imitation.hidden``
``null`` takes each algorithm's default widths (DQN's ``[64, 64]``, DDPG's actor
``[128, 128]``). One network is trained per run (no stacking of members: a width
sweep is several runs, one per ``imitation.hidden``).

**The dataset.** Observations ``(N, 7)`` (float32, as the env gives them) and the
oracle's action at each (:class:`~dogsheep_marl.analysis.oracle.OracleSheep`
applied to the very same observation, the decision the oracle sheep makes in the
environment and in the grade). The states are visited in
:class:`~dogsheep_marl.envs.batched.BatchedDogSheepEnv` games against the scripted
dog (stepped as :mod:`.run_loop` steps them: ``advance``, ``observe``,
``restart``), from random starts drawn from the run's own seed (never the grade's
start states, :func:`dogsheep_marl.evaluation.start_states`). Each play is
``episodes`` games played to their end, every state of every game kept once.

* **Behaviour cloning** (``imitation.method=bc``): the oracle plays; its states,
  labelled by its own actions, are the dataset; the network is fitted once.
* **DAgger** (Ross, Gordon & Bagnell 2011; ``imitation.method=dagger``): after
  behaviour cloning, ``dagger_iterations`` times: the current network plays
  (at each step of each game the oracle acts instead with probability ``beta``:
  the β-mixture, 0 by default: the network alone), every visited state is
  labelled by the oracle, *added* to the dataset (aggregated, nothing dropped),
  and the network is retrained on the whole dataset (continuing from its weights).

**The loss.** Discrete sets: cross-entropy between the softmax of the network's
outputs and the oracle's action index. Continuous set: the squared error between
the actor's output (tanh, the action in ``[−1, 1]`` units, ``δ = a·π/2``) and the
oracle's action there. Minibatches of ``batch_size`` from the shuffled dataset,
``epochs`` passes per fit, ``torch.optim.Adam`` at ``lr``, gradients by autograd.

**Output.** ``checkpoint.pt`` in the project's standard format
(:func:`.checkpoint.save_checkpoint`: ``group``, ``model``, ``params``,
``config``, ``policy`` = architecture + state dict), so
:func:`dogsheep_marl.training.load_policy`, :func:`dogsheep_marl.grade` and
``dogsheep evaluate --sheep checkpoint:PATH`` read it like an RL checkpoint, and
``results.json``: the grade (:func:`dogsheep_marl.grading.grade` against the
scripted dog, ``eval_episodes`` starts of ``eval_seed``), the dataset's size per
fit and the fitted network's agreement with the oracle on it.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import torch
import torch.nn.functional as F
from hydra.core.config_store import ConfigStore

from .. import grading, rules
from ..actions import sheep_action_space
from ..analysis import oracle as oracle_module
from ..atomic import atomic_write
from ..envs.batched import BatchedDogSheepEnv
from ..errors import ConfigError
from ..ops import torch_ops
from ..params import GameParams
from ..policies import scripted_dog_discrete, scripted_dog_fraction
from . import models
from .checkpoint import save_checkpoint
from .learned import LearnedSheep
from .schema import EnvSchema, defaults

METHODS = ("bc", "dagger")
DEFAULT_HIDDEN = {"dqn": [64, 64], "ddpg": [128, 128]}  # DQNModelSchema.hidden, DDPGModelSchema.actor_hidden
CHECKPOINT, RESULTS = "checkpoint.pt", "results.json"


@dataclass
class ImitationSchema:
    """``imitation``: the dataset, the fits and the network (module docstring)."""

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
    if plain["env"]["dog"] != "scripted":
        _fail("env.dog", plain["env"]["dog"], "imitation is of the oracle against the scripted dog: must be 'scripted'")
    game = {k: v for k, v in plain["env"].items() if k not in ("backend", "num_envs", "dog")}
    try:
        params = GameParams(**game)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"invalid config env: {err}") from None
    return plain, params


# -- the network --------------------------------------------------------------------------------
def network_architecture(params: GameParams, hidden=None, activation: str = "relu") -> dict:
    """The RL policy network's architecture for the game's sheep action set: DQN's
    Q-network for a discrete set, DDPG's actor for the continuous one."""
    space = sheep_action_space(params)
    discrete = params.sheep_action != "continuous"
    algorithm = "dqn" if discrete else "ddpg"
    return {"algorithm": algorithm, "n_obs": rules.N_OBS,
            "n_actions": int(space.n) if discrete else int(space.shape[-1]),
            "hidden": [int(h) for h in (DEFAULT_HIDDEN[algorithm] if hidden is None else hidden)],
            "activation": activation}


def loss_of(arch: dict, net: torch.nn.Module, obs: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Cross-entropy on the oracle's index (discrete), squared error on its action in
    ``[−1, 1]`` units (continuous)."""
    out = net(obs)
    if models.is_discrete(arch["algorithm"]):
        return F.cross_entropy(out, labels)
    return F.mse_loss(out.reshape(-1), labels.reshape(-1))


def agreement(arch: dict, net: torch.nn.Module, obs: torch.Tensor, labels: torch.Tensor) -> float:
    """The share of states where the greedy action is the oracle's (discrete), or
    ``1 − mean |a − a*|/2`` (continuous)."""
    with torch.no_grad():
        action = models.greedy_action(arch, net, obs)
    if models.is_discrete(arch["algorithm"]):
        return float((action == labels).float().mean())
    return float(1.0 - (action.reshape(-1) - labels.reshape(-1)).abs().mean() / 2)


def fit(arch: dict, net: torch.nn.Module, obs: torch.Tensor, labels: torch.Tensor, epochs: int, batch_size: int,
        optimiser: torch.optim.Optimizer, generator: torch.Generator) -> float:
    """``epochs`` passes of minibatch Adam over the dataset; the last epoch's mean loss."""
    net.train()
    n, mean = obs.shape[0], math.nan
    for _ in range(epochs):
        order = torch.randperm(n, generator=generator)
        total = 0.0
        for start in range(0, n, batch_size):
            idx = order[start:start + batch_size]
            loss = loss_of(arch, net, obs[idx], labels[idx])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * idx.numel()
        mean = total / n
    net.eval()
    return mean


# -- the plays ----------------------------------------------------------------------------------
def collect(params: GameParams, oracle, actor, episodes: int, generator: torch.Generator, beta: float = 1.0):
    """Play ``episodes`` games against the scripted dog, each to its end, in one
    :class:`BatchedDogSheepEnv`; returns ``(obs, labels, oracle_acted)``: every state
    visited (float32 ``[S, 7]``), the oracle's action there, and whether the oracle
    (rather than ``actor``) took that step. At each step of each game the oracle acts
    with probability ``beta`` (1: the oracle plays, behaviour cloning's dataset)."""
    env = BatchedDogSheepEnv(episodes, **params.as_dict())
    everyone = torch.arange(episodes)
    u = torch.rand((3, episodes), generator=generator, dtype=torch.float64)
    obs = env.restart(everyone, u)
    alive = torch.ones(episodes, dtype=torch.bool)
    kept_obs, kept_labels, kept_oracle = [], [], []
    continuous = params.sheep_action == "continuous"
    rule = scripted_dog_fraction if params.dog_action == "continuous" else scripted_dog_discrete
    for _ in range(params.max_cycles + 1):
        if not alive.any():
            break
        live = alive.nonzero().squeeze(-1)
        seen = obs[live]
        label = torch.as_tensor(oracle(seen))
        if beta >= 1.0:
            by_oracle = torch.ones(live.numel(), dtype=torch.bool)
            chosen = label
        else:
            by_oracle = torch.rand(live.numel(), generator=generator) < beta
            chosen = torch.where(by_oracle.reshape(-1, *([1] * (label.dim() - 1))), label, actor(seen))
        kept_obs.append(seen)
        kept_labels.append(label)
        kept_oracle.append(by_oracle)
        # The finished games play on in the batch, their states discarded: any valid action.
        action = torch.zeros((episodes, *label.shape[1:]), dtype=label.dtype)
        action[live] = chosen
        _, dtheta = env.relative_state()
        dog = rule(dtheta, env.params, torch_ops())
        flat = action.reshape(-1) if continuous else action
        _, code = env.advance(flat, dog)
        alive &= code == int(rules.Outcome.RUNNING)
        obs = env.observe()
    return torch.cat(kept_obs), torch.cat(kept_labels), torch.cat(kept_oracle)


def oracle_labeller(params: GameParams):
    """The oracle sheep of the game's action set against the scripted dog
    (:func:`~dogsheep_marl.analysis.oracle.solve`, cached as the grade's)."""
    return oracle_module.solve(params).policy()


# -- the run ------------------------------------------------------------------------------------
def imitate(cfg) -> dict:
    """Train (BC, then DAgger's iterations if asked), save the checkpoint, grade it and
    write ``results.json``; returns the results."""
    plain, params = check_config(cfg)
    im = plain["imitation"]
    run_dir = plain["run_dir"]
    for name in (CHECKPOINT, RESULTS):
        path = os.path.join(run_dir, name)
        if os.path.exists(path) and not plain["overwrite"]:
            raise ConfigError(f"invalid config overwrite={plain['overwrite']!r}: {path!r} exists; "
                              "pass overwrite=true to replace it or choose another run_dir")
    os.makedirs(run_dir, exist_ok=True)
    torch.set_num_threads(int(plain["num_threads"]))
    start = time.perf_counter()
    torch.manual_seed(plain["seed"])
    generator = torch.Generator().manual_seed(plain["seed"])
    arch = network_architecture(params, im["hidden"], im["activation"])
    net = models.policy_network(arch).eval()
    sheep = LearnedSheep(net, arch, params)
    oracle = oracle_labeller(params)
    optimiser = torch.optim.Adam(net.parameters(), lr=im["lr"])

    obs, labels, _ = collect(params, oracle, sheep, im["episodes"], generator, beta=1.0)
    fits = [{"kind": "bc", "dataset": int(obs.shape[0]), "added": int(obs.shape[0]), "added_by_network": 0,
             "loss": fit(arch, net, obs, labels, im["epochs"], im["batch_size"], optimiser, generator)}]
    fits[-1]["agreement"] = agreement(arch, net, obs, labels)
    if im["method"] == "dagger":
        for i in range(im["dagger_iterations"]):
            new_obs, new_labels, by_oracle = collect(params, oracle, sheep, im["dagger_episodes"], generator,
                                                     beta=float(im["beta"]))
            obs, labels = torch.cat([obs, new_obs]), torch.cat([labels, new_labels])
            fits.append({"kind": f"dagger{i + 1}", "dataset": int(obs.shape[0]), "added": int(new_obs.shape[0]),
                         "added_by_network": int((~by_oracle).sum()),
                         "loss": fit(arch, net, obs, labels, im["epochs"], im["batch_size"], optimiser, generator)})
            fits[-1]["agreement"] = agreement(arch, net, obs, labels)
    train_seconds = time.perf_counter() - start
    save_checkpoint(os.path.join(run_dir, CHECKPOINT), {
        "group": "sheep", "model": f"imitation_{im['method']}", "params": params.as_dict(), "config": plain,
        "policy": {"architecture": arch, "state_dict": net.state_dict()},
    })
    start = time.perf_counter()
    graded = grading.grade(sheep, params, n_episodes=im["eval_episodes"], seed=plain["eval_seed"],
                           resolution_error=im["resolution_error"])
    from ..provenance import provenance

    results = {"method": im["method"], "architecture": arch, "fits": fits, **graded,
               "train_wall_seconds": train_seconds, "grade_wall_seconds": time.perf_counter() - start,
               "config": plain, "provenance": provenance()}
    atomic_write(os.path.join(run_dir, RESULTS),
                 lambda fh: fh.write(json.dumps(results, indent=2, default=_plain).encode()))
    return results


def _plain(x):
    if isinstance(x, (np.integer, np.floating)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON: {type(x).__name__}")


def train_or_skip(cfg) -> dict:
    """:func:`imitate`, unless the run directory holds the results of the same config by the
    same training code (then those, as a finished population member is skipped); a run of
    another config or code is trained again (``overwrite``). A spec file's imitation
    population (``train/population.py``) runs its members so."""
    from ..provenance import code_hash

    plain, _ = check_config(cfg)
    path = os.path.join(plain["run_dir"], RESULTS)
    if os.path.isfile(path):
        with open(path) as fh:
            saved = json.load(fh)
        same = {**saved.get("config", {}), "overwrite": False} == {**plain, "overwrite": False}
        if same and saved.get("provenance", {}).get("code_hash", {}).get("imitation") == code_hash("imitation"):
            print(f"{plain['run_dir']}: already finished with this config and code (results.json); skipping it",
                  flush=True)
            return saved
    results = imitate({**plain, "overwrite": True})
    print(f"{plain['run_dir']}: {results['method']} escape {results['escape_rate']:.4f}, "
          f"{results['fraction_of_oracle']:.1%} of the oracle", flush=True)
    return results


def main(cfg) -> dict:
    """The entry script's body (``train/imitation.py``): :func:`imitate` and a one-line summary."""
    results = imitate(cfg)
    frac = results.get("fraction_of_oracle")
    print(f"{results['config']['run_dir']}: {results['method']} escape {results['escape_rate']:.4f}, oracle "
          f"{results.get('oracle_escape_rate')}, fraction_of_oracle {frac}")
    return results
