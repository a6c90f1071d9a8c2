"""The networks: the paper's 3-layer MLP (§6) as a Q-network (DQN), an actor and a critic (DDPG).

The *policy network* of a learner is the one that decides actions: the
Q-network for DQN (act by ``argmax``), the actor for DDPG (act by its output).
Its *architecture* (a small dict saved in every checkpoint) is all that is needed
to rebuild it, so a checkpoint can be turned into a policy without the config.

A policy network may read only some of the observation's features (a model
config's ``observation`` key, see :data:`OBSERVATION_FEATURES`): it still takes
the whole observation and selects its columns first, so it plugs in wherever a
policy does, and its architecture records the columns under ``features``.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torchrl.modules import MLP

from .schema_rules import Fourier

FOURIER_RULE = Fourier()  # an architecture's fourier: [k, σ] (the config's rule, schema_rules.Fourier)

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
ARCHITECTURE_KEYS = ("algorithm", "n_obs", "n_actions", "hidden", "activation")
OPTIONAL_ARCHITECTURE_KEYS = ("features", "dueling", "fourier")
# The observation columns a policy network reads (spec, *Observations*:
# ``[rs/R, sin Δθ, cos Δθ, Δθ/π, t/max_cycles, r_birth/R, 1/η]``). "relative":
# only the relative state (rs, Δθ), so the policy is a function dog(rs, Δθ) and
# the oracle's best response to it is exact.
OBSERVATION_FEATURES = {"full": None, "relative": (0, 1, 2, 3)}


def mlp(in_features: int, out_features: int, hidden, activation: str) -> MLP:
    """A multilayer perceptron; ``hidden`` of two widths makes the paper's three layers."""
    return MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=list(hidden),
        activation_class=ACTIVATIONS[activation],
    )


class ObservationFeatures(nn.Module):
    """The columns ``features`` of an observation batch ``[..., n_obs]``."""

    def __init__(self, features):
        super().__init__()
        self.features = [int(f) for f in features]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs[..., self.features]

    def extra_repr(self) -> str:
        return f"features={self.features}"


def reading(features, build, n_obs: int, *args) -> nn.Module:
    """``build(n_inputs, *args)``, fed only the observation columns ``features``
    (all ``n_obs`` of them for ``None``)."""
    if features is None:
        return build(n_obs, *args)
    return nn.Sequential(ObservationFeatures(features), build(len(features), *args))


class FourierFeatures(nn.Module):
    """Fourier features of the input (Tancik et al. 2020; not in the paper): ``x`` and
    ``sin``, ``cos`` of ``2π x B``, ``B`` a fixed ``N(0, σ²)`` matrix of ``k`` columns, drawn
    once when the network is built and kept in its state dict (a buffer, never trained).
    An MLP learns fine detail of its input slowly (its spectral bias); fed these it fits the
    η = 4.5 knife-edge dash to a third of the plain actor's error (docs/training.md, *η = 4.5*).
    An architecture's ``fourier: [k, σ]`` puts it in front of the network."""

    def __init__(self, n_in: int, k: int, sigma: float):
        super().__init__()
        self.register_buffer("b", sigma * torch.randn(n_in, k))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        phase = 2 * math.pi * x @ self.b
        return torch.cat([x, phase.sin(), phase.cos()], -1)

    def extra_repr(self) -> str:
        return f"n_in={self.b.shape[0]}, k={self.b.shape[1]}"


def valid_fourier(fourier) -> bool:
    """Whether ``fourier`` is ``[k, σ]``: an integer ``k >= 1`` and a finite ``σ > 0``."""
    return FOURIER_RULE.problem(fourier, {}) is None


def fourier_fed(fourier, build):
    """``build`` (a network of ``n_inputs, *args``) fed :class:`FourierFeatures` of its inputs
    for ``fourier = [k, σ]``; ``build`` itself for ``None``."""
    if fourier is None:
        return build
    k, sigma = int(fourier[0]), float(fourier[1])
    return lambda n_in, *args: nn.Sequential(FourierFeatures(n_in, k, sigma), build(n_in + 2 * k, *args))


def features_of(model_cfg):
    """The observation columns a model config's policy network reads (``None``: all): a
    self-play dog's ``observation``; a sheep's model has none (it reads all)."""
    return OBSERVATION_FEATURES[model_cfg["observation"]] if "observation" in model_cfg else None


def dueling_q(x: torch.Tensor) -> torch.Tensor:
    """The dueling architecture's aggregation (Wang et al. 2016, eq. 9; not in the paper):
    ``x = [V, A_1 … A_n]`` (the last dimension) → ``Q_i = V + A_i − mean_j A_j``. The
    value ``V`` of the state is learned once for all ``n`` actions and the advantages
    only tell them apart, which helps where many actions are worth nearly the same (the
    181 deflections of ``sheep_action=discrete``). ``argmax Q = argmax A``."""
    advantage = x[..., 1:]
    return x[..., :1] + advantage - advantage.mean(-1, keepdim=True)


class DuelingHead(nn.Module):
    """:func:`dueling_q` as a module without parameters: an MLP of ``1 + n`` outputs
    followed by it is the dueling Q-network (one stream whose last layer gives the value
    and the advantages, rather than Wang et al.'s two heads on shared layers)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dueling_q(x)


def q_network(n_obs: int, n_actions: int, hidden, activation: str, dueling: bool = False) -> nn.Module:
    """DQN: observation → one Q-value per action; with ``dueling`` (``model.dueling``)
    through :class:`DuelingHead` from ``1 + n_actions`` outputs."""
    if dueling:
        return nn.Sequential(mlp(n_obs, n_actions + 1, hidden, activation), DuelingHead())
    return mlp(n_obs, n_actions, hidden, activation)


def actor_network(n_obs: int, n_actions: int, hidden, activation: str) -> nn.Module:
    """DDPG's actor: observation → an action in (−1, 1), the continuous action space."""
    return nn.Sequential(mlp(n_obs, n_actions, hidden, activation), nn.Tanh())


def actor_preactivation(actor: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """The output of an actor (:func:`actor_network`, possibly reading only some
    features, :func:`reading`) before its final tanh."""
    if isinstance(actor[0], (ObservationFeatures, FourierFeatures)):
        return actor_preactivation(actor[1], actor[0](obs))
    return actor[0](obs)


def preactivation_excess(z: torch.Tensor, threshold: float = 0.0) -> torch.Tensor:
    """How far an actor's pre-tanh output ``z`` lies beyond ``±threshold``:
    ``sign(z)·max(|z| − threshold, 0)`` (``z`` itself for threshold 0). The
    pre-activation penalty (``model.preactivation_penalty`` λ,
    ``model.preactivation_threshold`` z₀; not in the paper) is ``λ·excess²``, its
    gradient ``2λ·excess``: with z₀ = 0 it taxes every turn (``λ·z²``), with z₀ > 0
    only the near-saturated ones (``|a| > tanh z₀``), as rl_games' bounds loss taxes a
    mean beyond its bounds; docs/training.md."""
    return torch.sign(z) * (z.abs() - threshold).clamp(min=0.0)


def critic_network(n_obs: int, n_actions: int, hidden, activation: str) -> nn.Module:
    """DDPG's critic: (observation, action) → Q (the MLP concatenates its inputs)."""
    return mlp(n_obs + n_actions, 1, hidden, activation)


def is_discrete(algorithm: str) -> bool:
    """Whether ``algorithm``'s policy acts by an index of a discrete set (a Q-network) rather
    than by a continuous actor (:data:`.learner.ALGORITHMS`' ``discrete``); an algorithm this
    code does not know is taken as a continuous actor (a checkpoint's check refuses it)."""
    from .learner import ALGORITHMS  # the learner imports this module

    algo = ALGORITHMS.get(algorithm)
    return bool(algo is not None and algo.discrete)


def architecture(model_cfg, n_obs: int, n_actions: int) -> dict:
    """The record that rebuilds a learner's policy network (see :func:`policy_network`)."""
    algorithm = model_cfg["algorithm"]
    # the policy network's widths: a Q-network's (hidden), or an actor's (actor_hidden; PPO's discrete one too)
    hidden = model_cfg["hidden"] if is_discrete(algorithm) and "actor_hidden" not in model_cfg else model_cfg["actor_hidden"]
    arch = {
        "algorithm": algorithm,
        "n_obs": int(n_obs),
        "n_actions": int(n_actions),
        "hidden": [int(h) for h in hidden],
        "activation": model_cfg["activation"],
    }
    features = features_of(model_cfg)
    if features is not None:
        arch["features"] = list(features)
    if algorithm == "dqn" and model_cfg["dueling"]:
        arch["dueling"] = True
    if model_cfg.get("actor_fourier") is not None:  # DDPG's (and TD3's) actor
        arch["fourier"] = [int(model_cfg["actor_fourier"][0]), float(model_cfg["actor_fourier"][1])]
    return arch


def policy_network(arch: dict) -> nn.Module:
    """The untrained policy network of an :func:`architecture` record (or of an imitation's,
    which may add ``fourier``)."""
    fourier = arch.get("fourier")
    if is_discrete(arch["algorithm"]):
        return reading(arch.get("features"), fourier_fed(fourier, q_network), arch["n_obs"], arch["n_actions"],
                       arch["hidden"], arch["activation"], bool(arch.get("dueling", False)))
    return reading(arch.get("features"), fourier_fed(fourier, actor_network), arch["n_obs"], arch["n_actions"],
                   arch["hidden"], arch["activation"])


def greedy_action(arch: dict, net: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """The action the policy network takes without exploration: ``argmax`` of the
    Q-values (int64, shape ``[N]``) or the actor's output (float32, ``[N, 1]``; DDPG's and
    SAC's: a checkpoint's SAC actor is its mean, squashed)."""
    out = net(obs)
    if is_discrete(arch["algorithm"]):
        return out.argmax(-1)
    return out
