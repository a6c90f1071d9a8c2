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
sweep is several runs, one per ``imitation.hidden``). ``imitation.features`` and
``imitation.fourier`` change what it reads (the relative state only; Fourier features
of it, :class:`.models.FourierFeatures`), η = 4.5's recipe
(``configs/imitation_knife_edge.yaml``).

**The teacher** (``imitation.teacher``): the oracle, or the hold
(:mod:`.imitation_teacher`), which labels the states instead of the oracle; what follows
says "the oracle" for whichever teaches.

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
``epochs`` passes per fit, ``torch.optim.Adam`` at ``lr``, gradients by autograd; each
state's loss weighted by :func:`.imitation_teacher.knife_weights` (all 1 by default), and
with ``schedule=one_cycle`` a fresh Adam per fit on a one-cycle rate peaking at ``lr``.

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
from typing import Optional

import numpy as np
import torch
import torch.nn.functional as F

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
from .imitation_config import check_config
from .imitation_teacher import knife_weights, teacher
from .learned import LearnedSheep

DEFAULT_HIDDEN = {"dqn": [64, 64], "ddpg": [128, 128]}  # DQNModelSchema.hidden, DDPGModelSchema.actor_hidden
CHECKPOINT, RESULTS = "checkpoint.pt", "results.json"


# -- the network --------------------------------------------------------------------------------
def network_architecture(params: GameParams, hidden=None, activation: str = "relu", features: str = "full",
                         fourier=None) -> dict:
    """The RL policy network's architecture for the game's sheep action set: DQN's
    Q-network for a discrete set, DDPG's actor for the continuous one; reading the
    observation columns ``features`` and, with ``fourier`` ``[k, σ]``, their Fourier features."""
    space = sheep_action_space(params)
    discrete = params.sheep_action != "continuous"
    algorithm = "dqn" if discrete else "ddpg"
    arch = {"algorithm": algorithm, "n_obs": rules.N_OBS,
            "n_actions": int(space.n) if discrete else int(space.shape[-1]),
            "hidden": [int(h) for h in (DEFAULT_HIDDEN[algorithm] if hidden is None else hidden)],
            "activation": activation}
    if models.OBSERVATION_FEATURES[features] is not None:
        arch["features"] = list(models.OBSERVATION_FEATURES[features])
    if fourier is not None:
        arch["fourier"] = [int(fourier[0]), float(fourier[1])]
    return arch


def loss_of(arch: dict, net: torch.nn.Module, obs: torch.Tensor, labels: torch.Tensor,
            weights: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Cross-entropy on the oracle's index (discrete), squared error on its action in
    ``[−1, 1]`` units (continuous); the ``weights``' weighted mean over the states (the plain mean without)."""
    out = net(obs)
    if models.is_discrete(arch["algorithm"]):
        each = F.cross_entropy(out, labels, reduction="none")
    else:
        each = (out.reshape(-1) - labels.reshape(-1)).square()
    return each.mean() if weights is None else (weights * each).sum() / weights.sum()


def agreement(arch: dict, net: torch.nn.Module, obs: torch.Tensor, labels: torch.Tensor) -> float:
    """The share of states where the greedy action is the oracle's (discrete), or
    ``1 − mean |a − a*|/2`` (continuous)."""
    with torch.no_grad():
        action = models.greedy_action(arch, net, obs)
    if models.is_discrete(arch["algorithm"]):
        return float((action == labels).float().mean())
    return float(1.0 - (action.reshape(-1) - labels.reshape(-1)).abs().mean() / 2)


def fit(arch: dict, net: torch.nn.Module, obs: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor, im: dict,
        optimiser: torch.optim.Optimizer, generator: torch.Generator) -> float:
    """``im["epochs"]`` passes of minibatch Adam over the dataset, each state's loss weighted
    by ``weights``: with ``optimiser`` at a constant rate, or (``schedule=one_cycle``) a fresh
    Adam whose rate follows one cycle up to ``lr`` and down to ``lr``/25,000; the last epoch's mean loss."""
    net.train()
    n, mean, batch_size, schedule = obs.shape[0], math.nan, im["batch_size"], None
    if im["schedule"] == "one_cycle":
        optimiser = torch.optim.Adam(net.parameters(), lr=im["lr"])
        schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=im["lr"], pct_start=0.1, final_div_factor=1e3,
                                                       total_steps=im["epochs"] * math.ceil(n / batch_size))
    for _ in range(im["epochs"]):
        order = torch.randperm(n, generator=generator)
        total = 0.0
        for start in range(0, n, batch_size):
            idx = order[start:start + batch_size]
            loss = loss_of(arch, net, obs[idx], labels[idx], weights[idx])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            if schedule is not None:
                schedule.step()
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
    arch = network_architecture(params, im["hidden"], im["activation"], im["features"], im["fourier"])
    net = models.policy_network(arch).eval()
    sheep = LearnedSheep(net, arch, params)
    solution = oracle_module.solve(params)  # against the scripted dog, cached as the grade's
    labeller = teacher(im["teacher"], params, solution, im["hold_shift"])
    optimiser = torch.optim.Adam(net.parameters(), lr=im["lr"])

    def weighted(states):
        return knife_weights(solution, params, states, im["knife_weight"])

    obs, labels, _ = collect(params, labeller, sheep, im["episodes"], generator, beta=1.0)
    weights = weighted(obs)
    fits = [{"kind": "bc", "dataset": int(obs.shape[0]), "added": int(obs.shape[0]), "added_by_network": 0,
             "loss": fit(arch, net, obs, labels, weights, im, optimiser, generator)}]
    fits[-1]["agreement"] = agreement(arch, net, obs, labels)
    if im["method"] == "dagger":
        for i in range(im["dagger_iterations"]):
            new_obs, new_labels, by_oracle = collect(params, labeller, sheep, im["dagger_episodes"], generator,
                                                     beta=float(im["beta"]))
            obs, labels = torch.cat([obs, new_obs]), torch.cat([labels, new_labels])
            weights = torch.cat([weights, weighted(new_obs)])
            fits.append({"kind": f"dagger{i + 1}", "dataset": int(obs.shape[0]), "added": int(new_obs.shape[0]),
                         "added_by_network": int((~by_oracle).sum()),
                         "loss": fit(arch, net, obs, labels, weights, im, optimiser, generator)})
            fits[-1]["agreement"] = agreement(arch, net, obs, labels)
    train_seconds = time.perf_counter() - start
    save_checkpoint(os.path.join(run_dir, CHECKPOINT), {
        "group": "sheep", "model": f"imitation_{im['method']}", "params": params.as_dict(), "config": plain,
        "policy": {"architecture": arch, "state_dict": net.state_dict()},
    })
    start = time.perf_counter()
    graded = grading.grade(sheep, params, n_episodes=im["eval_episodes"], seed=plain["eval_seed"],
                           resolution_error=im["resolution_error"])
    if im["teacher"] != "oracle":  # what the network was shown, graded on the same starts
        shown = grading.grade(labeller, params, n_episodes=im["eval_episodes"], seed=plain["eval_seed"],
                              resolution_error=False, baselines=False)
        graded["teacher_grade"] = {k: shown[k] for k in ("escape_rate", "fraction_of_oracle", "regret_points")}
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
