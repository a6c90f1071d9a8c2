"""One side's learner, for one run or a population of them: networks, exploration, replay, update.

A :class:`StackedLearner` is everything one side (the sheep, or a self-play dog)
needs to learn, for ``M`` members at once (``M = 1`` for a single run): its
stacked networks (:mod:`.networks`) and their targets, its exploration, its replay
memories (:mod:`.replay`), and one gradient step (:meth:`StackedLearner.update`):

1. each member samples its own batch from its own memory;
2. the algorithm's loss (:func:`.dqn.dqn_loss` or :func:`.ddpg.ddpg_loss`), per member;
3. autograd: the sum of the members' losses, backward, so each member's row of the
   gradient is its own loss's;
4. per member: the gradient clip (:func:`.optim.clip_per_member`), then Adam
   (:class:`.optim.MemberAdam`), then the soft target update (:func:`.optim.soft_update`).

A member that does not learn at an update (``rows``: it has finished, or its
side is frozen in this phase of self-play) changes in nothing: no step, no
moments, no step count, no target move. So member ``m``'s update is its
standalone update, and only the random draws (starts, exploration, sampling)
depend on its population.

The algorithm's own part (:data:`ALGORITHMS`; :class:`.dqn.DQN`, :class:`.ddpg.DDPG`,
:class:`.sac.SAC`) gives the networks, the exploration (:mod:`.exploration`), the loss and
which networks step at an update (and, optionally, ``export_member``: how its policy
network's member becomes the checkpoint's plain network, by default
:meth:`.networks.StackedMLP.export_member`); everything else here is every algorithm's.

An on-policy algorithm (``on_policy``: :class:`.ppo.PPO`, :class:`.ppo.PPOContinuous`) learns
from a :class:`~.rollout.RolloutStorage` instead of the replay: :meth:`StackedLearner.store`
adds each step with its log-probability and value, :meth:`StackedLearner.ready` is each
member's rollout being full, and one :meth:`StackedLearner.update` is a whole PPO iteration
(GAE, ``model.epochs`` passes of minibatches, each the gradient step above, then the clear).
"""

from __future__ import annotations

import dataclasses
import itertools
from types import SimpleNamespace

import torch
from torch import nn

from ..rules import N_OBS
from . import models
from .ddpg import DDPG
from .dqn import DQN
from .sac import SAC
from .ppo import PPO, PPOContinuous
from .networks import StackedMLP
from .optim import MemberAdam, clip_per_member, soft_update
from .replay import NStepWindow, StackedReplay
from .rollout import RolloutStorage
from .schema import MODEL_SCHEMAS


def absent_defaults(algorithm: str) -> dict:
    """What each model key a config of ``algorithm`` may leave out means: the optional
    fields of its schema (:data:`~.schema.MODEL_SCHEMAS`, the one place of these defaults;
    a DDPG config without ``policy_delay`` is a delay of 1)."""
    schema = MODEL_SCHEMAS.get(algorithm)
    if schema is None:
        return {}
    instance = schema()
    return {f.name: getattr(instance, f.name) for f in dataclasses.fields(schema) if f.metadata.get("optional")}


def with_defaults(mcfg: SimpleNamespace) -> SimpleNamespace:
    """``mcfg`` with :func:`absent_defaults`' value for each key it lacks."""
    return SimpleNamespace(**{**absent_defaults(mcfg.algorithm), **vars(mcfg)})


# model.algorithm → its part of the learner: networks, exploration, loss (dqn.py, ddpg.py, sac.py).
# An algorithm added to the core is a class of that shape, its schema (schema.MODEL_SCHEMAS) and its config.
# ppo and ppo_continuous: one algorithm (ppo.py), its discrete and its continuous policy; on-policy, a
# class with ``on_policy = True`` learns from a rollout.RolloutStorage (StackedLearner._update_rollout).
ALGORITHMS = {"dqn": DQN, "ddpg": DDPG, "sac": SAC, "ppo": PPO, "ppo_continuous": PPOContinuous}


def action_size(algorithm: str, space) -> int:
    """What a learner of ``algorithm`` is built for in the action ``space`` (a TorchRL spec's
    ``.space``): the size of a discrete set, or 1 (one number in ``[−1, 1]``)."""
    return int(space.n) if ALGORITHMS[algorithm].discrete else 1


class UpdateCredit:
    """``updates_per_frame`` gradient steps per frame, fractions carried over: both drivers'
    cadence (the population steps after every frame, the collector after every batch)."""

    def __init__(self, per_frame: float):
        self.per_frame, self.credit = per_frame, 0.0

    def owed(self, new_frames: int) -> int:
        """The steps owed after ``new_frames`` more frames."""
        self.credit += new_frames * self.per_frame
        n = int(self.credit)
        self.credit -= n
        return n


class LossMeans:
    """Each member's mean of each logged loss over its updates since its last log row
    (a log row reports the steps it covers, not the last one alone)."""

    def __init__(self):
        self.sums: dict[str, torch.Tensor] = {}
        self.counts: dict[str, torch.Tensor] = {}

    def add(self, out: dict, rows: torch.Tensor | None = None) -> None:
        """An update's losses (``rows``: the members that took it; default all)."""
        for k, v in out.items():
            if not k.startswith("loss"):
                continue
            if k not in self.sums:
                self.sums[k], self.counts[k] = torch.zeros_like(v.detach()), torch.zeros_like(v.detach())
            if rows is None:
                self.sums[k].add_(v.detach())
                self.counts[k].add_(1.0)
            else:
                self.sums[k].add_(v.detach() * rows)
                self.counts[k].add_(rows.to(v.dtype))

    def take(self, slot: int) -> dict[str, float]:
        """Member ``slot``'s means since its last call, then zero them (none where it took no step)."""
        out = {k: float(self.sums[k][slot] / self.counts[k][slot]) for k in self.sums if self.counts[k][slot] > 0}
        for k in self.sums:
            self.sums[k][slot] = 0.0
            self.counts[k][slot] = 0.0
        return out

    def keep(self, idx: torch.Tensor) -> None:
        self.sums = {k: v[idx] for k, v in self.sums.items()}
        self.counts = {k: v[idx] for k, v in self.counts.items()}

    def state_dict(self) -> dict:
        return {"sums": {k: v.clone() for k, v in self.sums.items()},
                "counts": {k: v.clone() for k, v in self.counts.items()}}

    def load_state_dict(self, state: dict) -> None:
        self.sums = {k: v.clone() for k, v in state["sums"].items()}
        self.counts = {k: v.clone() for k, v in state["counts"].items()}


class StackedLearner:
    """One side's learner for ``M`` members (module docstring): the algorithm's part
    (:data:`ALGORITHMS`: DQN, Algorithm 1, a Q-network and ε-greedy; DDPG, Algorithm 2, an
    actor and a critic and Gaussian action noise, TD3 with its options), the targets,
    Adam, the replay.

    ``mcfg``: the model config (plain attributes); ``n_actions``: the action set's
    size for DQN (1 for DDPG); ``seeds``: member ``m`` starts from the weights that
    ``torch.manual_seed(seeds[m])`` gives the plain networks, as a standalone run of
    that seed does. The policy network reads the observation columns
    ``models.features_of(mcfg)``; DDPG's critic reads all of them. ``uneven``: the
    memories may store for some members only (:class:`~.replay.StackedReplay`)."""

    def __init__(self, mcfg: SimpleNamespace, n_actions: int, seeds, device="cpu", uneven: bool = False):
        M, dev = len(seeds), device
        self.features = models.features_of(vars(mcfg))
        self.architecture = models.architecture(vars(mcfg), N_OBS, n_actions)
        c = with_defaults(mcfg)
        self.mcfg, self.algorithm, self.n_actions = c, c.algorithm, n_actions
        self._columns = None if self.features is None else list(self.features)
        n_features = N_OBS if self.features is None else len(self.features)
        self.algo = ALGORITHMS[self.algorithm](c, n_features, n_actions, M, dev)
        self.nets = self.algo.nets
        self.net = self.nets[self.algo.policy]  # the policy network: what acts and what a checkpoint holds
        for m, seed in enumerate(seeds):
            torch.manual_seed(seed)
            self.algo.init_member(m, self.architecture)
        self.targets = {k: net.copy() for k, net in self.nets.items()}
        self.optimisers = {k: MemberAdam(net, self.algo.lrs[k]) for k, net in self.nets.items()}
        self.updates = 0  # gradient steps taken (TD3's delayed actor steps every model.policy_delay-th)
        fields = {"observation": N_OBS, "next_observation": N_OBS, "action": 1, "reward": 1, "terminated": 1}
        self.window = None
        self.rollout = None  # an on-policy algorithm's (PPO's): no replay
        if getattr(self.algo, "on_policy", False):
            self.rollout, self.replay = RolloutStorage(M, c.rollout_steps, N_OBS, dev), None
            return
        if c.n_step > 1:  # n-step returns: a slot stores 0 to n transitions a step
            self.window = NStepWindow(M, c.n_step, c.gamma, N_OBS, 1, dev)
            fields["discount"] = 1
            uneven = True
        self.replay = StackedReplay(M, c.buffer_size, fields, dev, uneven=uneven)

    # -- acting -----------------------------------------------------------------------------
    def policy_input(self, obs: torch.Tensor) -> torch.Tensor:
        """The columns of ``obs`` the policy network reads."""
        return obs if self._columns is None else obs[..., self._columns]

    def level(self, episodes: torch.Tensor) -> torch.Tensor:
        """Every slot's exploration level (ε or σ) after ``episodes`` finished training episodes."""
        return self.algo.level(episodes)

    def _policy_out(self, obs: torch.Tensor, net: StackedMLP | None) -> torch.Tensor:
        """The policy network's last layer for ``obs`` ``[M, 7]`` (one slot per member) or
        ``[M, N, 7]`` (``N`` per member): ``[M, n]`` or ``[M, N, n]``."""
        x = self.policy_input(obs)
        out = (net or self.net)(x.unsqueeze(1) if x.dim() == 2 else x)
        return out.squeeze(1) if x.dim() == 2 else out

    @torch.no_grad()
    def greedy(self, obs: torch.Tensor, net: StackedMLP | None = None) -> torch.Tensor:
        """Every slot's greedy action for its observation ``[M, 7]`` or ``[M, N, 7]`` (``net``:
        another policy network of this shape, such as past snapshots): integers ``[M(, N)]``
        for DQN, ``[M(, N), 1]`` in (−1, 1) for DDPG."""
        return self.algo.greedy(self._policy_out(obs, net))

    @torch.no_grad()
    def act(self, obs: torch.Tensor, level: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """Every slot's exploring action (shapes as :meth:`greedy`'s), ``level`` ``[M]`` being
        each member's ε or σ (:mod:`.exploration`)."""
        return self.algo.explore(lambda: self._policy_out(obs, None), obs, level, generator)

    # -- storing ----------------------------------------------------------------------------
    def store(self, obs, next_obs, action, reward, terminated, mask=None, ended=None) -> None:
        """Every slot's transition (reward scaled by ``model.reward_scale``); with ``mask``
        only the slots where it is true store theirs. With ``model.n_step > 1`` the step
        goes through the :class:`~.replay.NStepWindow` (``ended``: ``[M]`` booleans, the
        games that ended with this step, the time-out included)."""
        if self.mcfg.reward_scale != 1.0:  # (times 1 is the identity: no copy)
            reward = reward * self.mcfg.reward_scale
        if self.rollout is not None:
            self._store_rollout(obs, next_obs, action, reward, terminated, mask, ended)
            return
        if self.window is None:
            self.replay.add(mask=mask, observation=obs, next_observation=next_obs, action=action.reshape(-1, 1),
                            reward=reward.unsqueeze(-1), terminated=terminated.unsqueeze(-1))
            return
        if ended is None or mask is not None:
            raise ValueError("an n-step learner stores every slot's step with the games that ended (ended=...)")
        for rows, fields in self.window.push(obs, action.to(torch.float32), reward.to(torch.float32), next_obs,
                                             terminated, ended):
            self.replay.add(mask=rows, **fields)

    def _store_rollout(self, obs, next_obs, action, reward, terminated, mask, ended) -> None:
        """An on-policy learner's step: into each member's rollout, with the log-probability of its
        action and the value of its state under the weights that acted (they change only at an
        update, which clears the rollout). ``ended`` (default: ``terminated``): the games that ended."""
        M = obs.shape[0]
        act = action.reshape(M, 1, 1).to(torch.float32)
        with torch.no_grad():
            log_prob = self.algo.evaluate(self.net(self.policy_input(obs).unsqueeze(1)), act).reshape(M)
            value = self.nets["value"](obs.unsqueeze(1)).reshape(M)
        self.rollout.add(mask=mask, observation=obs, next_observation=next_obs, action=act.reshape(M, 1),
                         log_prob=log_prob, value=value, reward=reward, terminated=terminated,
                         ended=terminated if ended is None else ended)

    def ready(self) -> torch.Tensor | bool:
        """Whether each slot's memory holds enough to learn from (``model.learning_starts``): a
        bool, or ``[M]`` booleans for memories that fill unevenly (self-play's, n-step ones).
        On-policy (PPO): each member's rollout is full, ``[M]`` booleans."""
        if self.rollout is not None:
            return self.rollout.full()
        return self.replay.holds(max(self.mcfg.learning_starts, self.mcfg.batch_size))

    # -- learning ---------------------------------------------------------------------------
    def sample(self, generator: torch.Generator) -> dict:
        """Every member's batch from its own memory (``[M, B, ·]`` per field), with the
        policy network's input columns and the draws the algorithm's loss reads (TD3's
        target policy smoothing noise)."""
        batch = self.replay.sample(self.mcfg.batch_size, generator)
        batch["features"] = self.policy_input(batch["observation"])
        batch["next_features"] = self.policy_input(batch["next_observation"])
        self.algo.add_draws(batch, generator)
        return batch

    def update(self, generator: torch.Generator, rows: torch.Tensor | None = None, batch: dict | None = None) -> dict:
        """One gradient step of every member, or with ``rows`` (``[M]`` booleans) of those
        members only (module docstring), on ``batch`` (default: :meth:`sample`'s); returns
        the loss's dict (per-member ``[M]`` losses, the TD errors). On-policy (PPO) it is the
        whole iteration of :meth:`_update_rollout`, ``batch`` optionally ``{"order": ...}``, the
        minibatches' order."""
        with torch.inference_mode(False), torch.enable_grad():  # a loop in inference mode: autograd here only
            if self.rollout is not None:
                return self._update_rollout(generator, rows, None if batch is None else batch["order"])
            return self._update(generator, rows, batch)

    def _update_rollout(self, generator: torch.Generator, rows: torch.Tensor | None,
                        order: torch.Tensor | None) -> dict:
        """An on-policy learner's update (:mod:`.ppo`): each member's GAE on its full rollout,
        ``model.epochs`` passes over it in minibatches of ``model.batch_size`` (each a gradient
        step, :meth:`_update`), then the rollout of the members ``rows`` (default all) is
        cleared; a member whose rollout is not full takes no step (none full: no step at all,
        ``{}``). ``order`` ``[epochs, M, T]``: each pass's order of each member's frames
        (default: drawn from ``generator``, a random permutation per member and epoch). Returns
        the means over the steps of the loss's ``[M]`` values."""
        c, r = self.mcfg, self.rollout
        full = r.full()
        if not bool(full.all()):  # only full rollouts learn (the collector may owe more than one update)
            rows = full if rows is None else rows & full
            if not bool(rows.any()):
                return {}
        d, (M, T), B = r.data, r.data["reward"].shape, c.batch_size
        with torch.no_grad():
            next_value = self.nets["value"](d["next_observation"]).squeeze(-1)
            advantage, value_target = r.advantages(next_value, c.gamma, c.gae_lambda)
        if order is None:
            dev = advantage.device
            order = torch.stack([torch.rand((M, T), generator=generator, device=dev).argsort(-1)
                                 for _ in range(c.epochs)])
        fields = {"features": self.policy_input(d["observation"]), "observation": d["observation"],
                  "action": d["action"], "log_prob": d["log_prob"], "advantage": advantage,
                  "value_target": value_target}
        sums, n, stepping = {}, 0, rows
        for epoch, start in itertools.product(range(c.epochs), range(0, T - B + 1, B)):
            idx = order[epoch, :, start : start + B]
            batch = {k: v.gather(1, idx) if v.dim() == 2 else v.gather(1, idx[..., None].expand(-1, -1, v.shape[-1]))
                     for k, v in fields.items()}
            if c.normalize_advantage:
                a = batch["advantage"]
                batch["advantage"] = (a - a.mean(-1, keepdim=True)) / (a.std(-1, keepdim=True) + 1e-8)
            out = self._update(generator, stepping, batch)
            for k, v in out.items():
                if v.dim() == 1:
                    sums[k] = v.detach() if k not in sums else sums[k] + v.detach()
            n += 1
            if c.target_kl is not None:  # a member past it (before this step) takes no more steps
                stepping = (full if stepping is None else stepping) & (out["kl_approx"] <= c.target_kl)
                if not bool(stepping.any()):
                    break
        r.clear(rows)
        return {k: v / n for k, v in sums.items()}

    def _update(self, generator: torch.Generator, rows: torch.Tensor | None, batch: dict | None) -> dict:
        batch = self.sample(generator) if batch is None else batch
        stepping, move_targets = self.algo.stepping(self.updates)
        weights = {k: self.nets[k].leaf() for k in stepping}
        out = self.algo.loss(self.nets, self.targets, weights, batch, move_targets)
        total = None  # the sum of the members' losses (its gradient: 1 for each)
        for k, v in out.items():
            if k.startswith("loss"):
                total = v.sum() if total is None else total + v.sum()
        total.backward()
        with torch.no_grad():
            self._step({k: [w.grad if w.grad is not None else torch.zeros_like(w) for w in weights[k]]
                        for k in stepping}, rows, move_targets)
        self.updates += 1
        return out

    def _step(self, gradients: dict, rows, move_targets: bool) -> None:
        """The clip, Adam and (with ``move_targets``) the soft target update of the networks
        that got a gradient (``gradients``: each one's, by name)."""
        c = self.mcfg
        for k, grads in gradients.items():
            clip_per_member(grads, c.max_grad_norm)
            self.optimisers[k].step(grads, rows)
            if move_targets:  # TD3 moves the targets with the actor (every step without a delay)
                soft_update(self.targets[k], self.nets[k], c.tau, rows)

    # -- members ----------------------------------------------------------------------------
    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the slots ``idx``: weights, targets, Adam's moments, memories."""
        for k, net in self.nets.items():
            net.keep(idx)
            self.targets[k].keep(idx)
            self.optimisers[k].keep(idx)
        if self.rollout is not None:
            self.rollout.keep(idx)
            return
        self.replay.keep(idx)
        if self.window is not None:
            self.window.keep(idx)

    def export(self, slot: int, flat: torch.Tensor | None = None) -> nn.Module:
        """The plain policy network (the format of every checkpoint) with the weights of
        ``slot`` (or of ``flat``, one row of a policy network's parameters)."""
        net = models.policy_network(self.architecture)
        stacked, m = (self.net, slot) if flat is None else (self.net.with_rows(flat), 0)
        export = getattr(self.algo, "export_member", None)  # an algorithm's own (SAC's: the mean's row)
        return (stacked.export_member(m, net) if export is None else export(stacked, m, net)).eval()

    def state_dict(self) -> dict:
        return {"nets": {k: n.state_dict() for k, n in self.nets.items()},
                "targets": {k: n.state_dict() for k, n in self.targets.items()},
                "optimisers": {k: o.state_dict() for k, o in self.optimisers.items()},
                **({"replay": self.replay.state_dict()} if self.replay is not None else {}),
                **({"rollout": self.rollout.state_dict()} if self.rollout is not None else {}),
                "updates": self.updates,
                **({"window": self.window.state_dict()} if self.window is not None else {})}

    def load_state_dict(self, state: dict) -> None:
        for k, n in self.nets.items():
            n.load_state_dict(state["nets"][k])
            self.targets[k].load_state_dict(state["targets"][k])
            self.optimisers[k].load_state_dict(state["optimisers"][k])
        if self.rollout is not None:
            self.rollout.load_state_dict(state["rollout"])
        else:
            self.replay.load_state_dict(state["replay"])
        self.updates = state.get("updates", 0)
        if self.window is not None:
            self.window.load_state_dict(state["window"])
