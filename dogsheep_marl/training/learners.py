"""Per-group learners: DQN (paper §5.2, Algorithm 1) and DDPG (§5.3, Algorithm 2).

A learner owns everything one agent group needs to learn: its policy network,
the exploration module the collector acts with, the TorchRL loss, optimiser(s),
soft target updates and a replay buffer of the group's own transitions
``(s_t, a_t, r_t, s_{t+1})``. It reads and writes only the group's keys
(``(group, "observation")``, ``(group, "action")``, ``("next", group, ...)``), so
the sheep learns today and a dog can learn with the same machinery (self-play).

A learner can be *frozen* (:meth:`GroupLearner.freeze`), as the side that does
not train in a phase of self-play is: it then stores nothing, anneals nothing and
takes no gradient step, so its parameters and optimiser states stay exactly as
they were. Its policy network reads the observation columns of the model
config's ``observation`` key (:func:`models.features_of`; DDPG's critic always
reads them all: the value depends on the time features through eq. 20 even when
the policy does not).

Exploration is annealed per finished *episode* (the paper's unit): ε linearly
from ``eps_init`` to ``eps_end`` for DQN (the paper: 0.9 → 0.01), the standard
deviation of Gaussian action noise from ``sigma_init`` to ``sigma_end`` for DDPG.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Composite, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import AdditiveGaussianModule, EGreedyModule, QValueModule
from torchrl.objectives import DDPGLoss, DQNLoss, SoftUpdate, ValueEstimators

from . import models

TRANSITION_KEYS = ("observation", "action")
NEXT_KEYS = ("observation", "reward", "done", "terminated")


def _bind_loss(loss, group: str, gamma: float, **keys) -> None:
    """Point a TorchRL loss at one agent group's entries (reward, done flags,
    priority, plus the loss's own ``keys``) and give it a TD(0) estimator."""
    loss.set_keys(reward=(group, "reward"), done=(group, "done"), terminated=(group, "terminated"),
                  priority=(group, "td_error"), **keys)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)


class GroupLearner:
    """The common machinery; subclasses build the networks, loss and optimisers.

    Attributes: ``group``, ``policy`` (greedy, writes ``(group, "action")``),
    ``exploration`` (the TorchRL exploration module), ``explore_policy``
    (``policy`` followed by ``exploration``),
    ``buffer``, ``updates`` (gradient steps taken so far), ``frozen``.
    """

    algorithm = ""

    def __init__(self, model_cfg, group: str, action_spec: Composite, n_obs: int):
        self.cfg = model_cfg
        self.group = group
        # The group's action spec without batch dimensions, e.g. Categorical(2, shape=(1,)).
        self.action_spec = Composite({group: action_spec[group]})
        self.n_obs = n_obs
        self.n_actions = self._n_actions(self.action_spec[group, "action"])
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(model_cfg["buffer_size"]), batch_size=model_cfg["batch_size"]
        )
        self.updates = 0
        self.frozen = False
        self._update_credit = 0.0  # fractional updates owed under updates_per_frame
        self._frames_seen = 0
        self.keys = [(group, k) for k in TRANSITION_KEYS] + [("next", group, k) for k in NEXT_KEYS]
        self._build()

    @staticmethod
    def _n_actions(spec) -> int:
        raise NotImplementedError

    def _build(self):
        raise NotImplementedError

    def _optimise(self, batch: TensorDictBase) -> dict:
        raise NotImplementedError

    def freeze(self, frozen: bool = True):
        """Stop (or restart) learning: while frozen, :meth:`add`,
        :meth:`exploration_step` and :meth:`learn` change nothing."""
        self.frozen = bool(frozen)

    # -- acting -----------------------------------------------------------------------------
    def exploration_step(self, episodes: int):
        """Anneal the exploration by ``episodes`` finished episodes."""
        if episodes and not self.frozen:
            self.exploration.step(episodes)

    @property
    def exploration_level(self) -> float:
        """The current ε (DQN) or noise scale σ (DDPG)."""
        raise NotImplementedError

    def architecture(self) -> dict:
        return models.architecture(self.cfg, self.n_obs, self.n_actions)

    # -- learning ---------------------------------------------------------------------------
    def add(self, data: TensorDictBase):
        """Store the group's transitions of a batch of frames (batch shape ``[T]``)."""
        if self.frozen:
            return
        transitions = data.select(*self.keys).clone()
        reward_key = ("next", self.group, "reward")
        transitions.set(reward_key, transitions.get(reward_key) * self.cfg["reward_scale"])
        self.buffer.extend(transitions)
        self._frames_seen += data.numel()

    def learn(self, new_frames: int) -> dict | None:
        """Take ``updates_per_frame`` gradient steps per new frame (fractions carry
        over) once ``learning_starts`` frames are stored; returns the mean losses,
        or ``None`` if no step was taken."""
        if self.frozen or self._frames_seen < max(self.cfg["learning_starts"], self.cfg["batch_size"]):
            return None
        self._update_credit += new_frames * self.cfg["updates_per_frame"]
        n = int(self._update_credit)
        self._update_credit -= n
        totals: dict[str, float] = {}
        for _ in range(n):
            for name, value in self._optimise(self.buffer.sample()).items():
                totals[name] = totals.get(name, 0.0) + value
            self.target_updater.step()
            self.updates += 1
        return {name: value / n for name, value in totals.items()} if n else None

    def _step(self, loss: torch.Tensor, optimisers_and_params) -> None:
        """One gradient step of ``loss`` for each ``(optimiser, params)`` pair,
        with the gradient norm of each clipped to ``max_grad_norm``."""
        for optimiser, _ in optimisers_and_params:
            optimiser.zero_grad()
        loss.backward()
        for optimiser, params in optimisers_and_params:
            if self.cfg["max_grad_norm"] is not None:
                nn.utils.clip_grad_norm_(params, self.cfg["max_grad_norm"])
            optimiser.step()

    # -- persistence ------------------------------------------------------------------------
    def _optimisers(self) -> list:
        raise NotImplementedError

    def state_dict(self) -> dict:
        """Networks and target networks (the loss module's), optimisers,
        exploration, counters and the replay buffer."""
        return {
            "loss": self.loss.state_dict(),
            "optimisers": [o.state_dict() for o in self._optimisers()],
            "exploration": self.exploration.state_dict(),
            "updates": self.updates,
            "update_credit": self._update_credit,
            "frames_seen": self._frames_seen,
            "buffer": self.buffer.state_dict(),
        }

    def load_state_dict(self, state: dict):
        self.loss.load_state_dict(state["loss"])
        for optimiser, saved in zip(self._optimisers(), state["optimisers"], strict=True):
            optimiser.load_state_dict(saved)
        self.exploration.load_state_dict(state["exploration"])
        self.updates = state["updates"]
        self._update_credit = state["update_credit"]
        self._frames_seen = state["frames_seen"]
        self.buffer.load_state_dict(state["buffer"])

    def policy_state(self) -> dict:
        """What turns into a policy without this learner: the policy network's
        architecture and weights (see :mod:`dogsheep_marl.training.learned`)."""
        return {"architecture": self.architecture(), "state_dict": self.policy_network.state_dict()}


class DQNLearner(GroupLearner):
    """Deep Q-learning (paper Algorithm 1) with ε-greedy exploration and soft target updates."""

    algorithm = "dqn"

    @staticmethod
    def _n_actions(spec) -> int:
        return int(spec.space.n)

    def _build(self):
        g, c = self.group, self.cfg
        self.policy_network = models.reading(models.features_of(c), models.q_network, self.n_obs,
                                             self.n_actions, c["hidden"], c["activation"],
                                             bool(c.get("dueling", False)))
        self.policy = TensorDictSequential(
            TensorDictModule(self.policy_network, in_keys=[(g, "observation")], out_keys=[(g, "action_value")]),
            QValueModule(
                spec=self.action_spec,
                action_value_key=(g, "action_value"),
                out_keys=[(g, "action"), (g, "action_value"), (g, "chosen_action_value")],
            ),
        )
        self.exploration = EGreedyModule(
            spec=self.action_spec,
            eps_init=float(c["eps_init"]),
            eps_end=float(c["eps_end"]),
            annealing_num_steps=c["eps_annealing_episodes"],
            action_key=(g, "action"),
        )
        self.explore_policy = TensorDictSequential(self.policy, self.exploration)
        self.loss = DQNLoss(
            self.policy,
            loss_function=c["loss"],
            delay_value=True,
            double_dqn=c["double_dqn"],
            action_space=self.action_spec[g, "action"],
        )
        _bind_loss(self.loss, g, c["gamma"], action=(g, "action"), action_value=(g, "action_value"),
                   value=(g, "chosen_action_value"))
        self.target_updater = SoftUpdate(self.loss, tau=c["tau"])
        self.q_params = list(self.loss.parameters())
        self.optimiser = torch.optim.Adam(self.q_params, lr=c["lr"])

    def _optimisers(self) -> list:
        return [self.optimiser]

    def _optimise(self, batch) -> dict:
        loss = self.loss(batch)["loss"]
        self._step(loss, [(self.optimiser, self.q_params)])
        return {"loss": loss.item()}

    @property
    def exploration_level(self) -> float:
        return float(self.exploration.eps)


class DDPGLearner(GroupLearner):
    """Deep deterministic policy gradient (paper Algorithm 2): actor and critic,
    both with soft-updated target networks, and Gaussian action noise."""

    algorithm = "ddpg"

    @staticmethod
    def _n_actions(spec) -> int:
        return int(spec.shape[-1])

    def _build(self):
        g, c = self.group, self.cfg
        self.policy_network = models.reading(models.features_of(c), models.actor_network, self.n_obs,
                                             self.n_actions, c["actor_hidden"], c["activation"])
        self.policy = TensorDictModule(self.policy_network, in_keys=[(g, "observation")], out_keys=[(g, "action")])
        critic = TensorDictModule(
            models.critic_network(self.n_obs, self.n_actions, c["hidden"], c["activation"]),
            in_keys=[(g, "observation"), (g, "action")],
            out_keys=[(g, "state_action_value")],
        )
        self.exploration = AdditiveGaussianModule(
            spec=self.action_spec,
            sigma_init=float(c["sigma_init"]),
            sigma_end=float(c["sigma_end"]),
            annealing_num_steps=c["noise_annealing_episodes"],
            action_key=(g, "action"),
        )
        self.explore_policy = TensorDictSequential(self.policy, self.exploration)
        self.loss = DDPGLoss(self.policy, critic, delay_actor=True, delay_value=True, loss_function="l2")
        _bind_loss(self.loss, g, c["gamma"], state_action_value=(g, "state_action_value"))
        self.target_updater = SoftUpdate(self.loss, tau=c["tau"])
        self.actor_params = list(self.loss.actor_network_params.values(True, True))
        self.critic_params = list(self.loss.value_network_params.values(True, True))
        self.actor_optimiser = torch.optim.Adam(self.actor_params, lr=c["actor_lr"])
        self.critic_optimiser = torch.optim.Adam(self.critic_params, lr=c["critic_lr"])

    def _optimisers(self) -> list:
        return [self.actor_optimiser, self.critic_optimiser]

    def _optimise(self, batch) -> dict:
        losses = self.loss(batch)
        actor_loss = losses["loss_actor"]
        penalty = float(self.cfg.get("preactivation_penalty", 0.0))
        if penalty:  # λ·z² (or its excess beyond ±z₀) on the actor's pre-tanh output (docs/training.md)
            z = models.actor_preactivation(self.policy_network, batch[self.group, "observation"])
            excess = models.preactivation_excess(z, float(self.cfg.get("preactivation_threshold", 0.0)))
            actor_loss = actor_loss + penalty * excess.square().mean()
        # The actor's loss reads the critic through detached parameters, so the
        # sum's gradient is the critic's loss for the critic and the actor's for the actor.
        self._step(losses["loss_value"] + actor_loss,
                   [(self.critic_optimiser, self.critic_params), (self.actor_optimiser, self.actor_params)])
        return {"loss_value": losses["loss_value"].item(), "loss_actor": losses["loss_actor"].item()}

    @property
    def exploration_level(self) -> float:
        return float(self.exploration.sigma)


LEARNERS = {"dqn": DQNLearner, "ddpg": DDPGLearner}


def make_learner(model_cfg, group: str, env) -> GroupLearner:
    """The learner of ``model_cfg["algorithm"]`` for one group of ``env``."""
    n_obs = int(env.full_observation_spec_unbatched[group, "observation"].shape[-1])
    return LEARNERS[model_cfg["algorithm"]](model_cfg, group, env.full_action_spec_unbatched, n_obs)
