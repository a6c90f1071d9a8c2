"""Our losses against TorchRL's loss modules, the reference (dogsheep_marl.training.dqn, .ddpg).

At one member, on the same batch and weights (targets apart from the online
networks), each of our losses and its gradients equals TorchRL's ``DQNLoss``
(with double DQN), ``DDPGLoss`` and ``TD3Loss`` with a TD(0) estimator; and a whole
update of ours (loss, per-member clip, Adam, soft target update) equals TorchRL's
loss with ``clip_grad_norm_``, ``torch.optim.Adam`` and ``SoftUpdate``, in that order.

Where the definitions differ, the test says so:

* TorchRL has no pre-activation penalty (``model.preactivation_penalty``, not in the
  paper): the reference adds it to ``loss_actor`` as its definition says,
  ``λ·mean(excess(z)²)`` on the actor's pre-tanh output;
* ``TD3Loss`` draws its target-smoothing noise from torch's global generator inside
  the loss; ours are drawn with the batch (``batch["target_noise"]``): the test hands
  TorchRL's draws to ours;
* TorchRL's ``loss_qvalue`` of TD3 is the sum of the two critics' losses, ours two
  entries, ``loss_value`` and ``loss_value2``: the test compares their sum.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Bounded, Categorical
from torchrl.modules import QValueModule
from torchrl.objectives import DDPGLoss, DQNLoss, SoftUpdate, TD3Loss, ValueEstimators

from dogsheep_marl.rules import N_OBS
from dogsheep_marl.training import models
from dogsheep_marl.training.ddpg import ddpg_loss
from dogsheep_marl.training.dqn import dqn_loss
from dogsheep_marl.training.networks import flatten
from test_learning_core import N_ACTIONS, fill, learners, model_cfg


def one_member(name: str, **over):
    """A one-member learner with a filled memory, its targets moved away from its online networks."""
    cfg = model_cfg(name, **over)
    learner, singles = learners(cfg, seeds=(3,))
    fill(learner, singles)
    g = torch.Generator().manual_seed(5)
    for target in learner.targets.values():
        target.flat += 0.05 * torch.randn(target.flat.shape, generator=g)
    return cfg, learner


def plain(stacked, flat=None, build=None) -> torch.nn.Module:
    """A plain network of ``build()``'s shape with the weights ``flat`` (one row; default: the stacked member's)."""
    net = build()
    src = stacked if flat is None else stacked.with_rows(flat)
    return src.export_member(0, net)


def td_batch(batch: dict, discrete: bool = False) -> TensorDict:
    """Member 0's batch as TorchRL's loss modules read it (a discrete action as its index)."""
    b = {k: v[0] for k, v in batch.items()}
    if discrete:
        b["action"] = b["action"].squeeze(-1).long()
    done = b["terminated"].bool()
    return TensorDict({
        "observation": b["observation"], "action": b["action"],
        "next": {"observation": b["next_observation"], "reward": b["reward"], "done": done, "terminated": done},
    }, batch_size=[b["observation"].shape[0]])


def set_params(params: TensorDict, modules) -> None:
    """Copy plain modules' parameters into a TorchRL loss's parameter TensorDict (stacked for several)."""
    source = [TensorDict.from_module(m).data for m in modules]
    source = source[0] if len(source) == 1 else torch.stack(source)
    for key in params.keys(True, True):
        params[key].data.copy_(source[key])


SPEC = Categorical(N_ACTIONS)


def dqn_actor(net):
    """A Q-network as TorchRL's greedy actor (Q-values, then their argmax)."""
    return TensorDictSequential(
        TensorDictModule(net, in_keys=["observation"], out_keys=["action_value"]),
        QValueModule(spec=SPEC, action_value_key="action_value",
                     out_keys=["action", "action_value", "chosen_action_value"]))


def dqn_reference(cfg, learner):
    q = learner.export(0).train()
    loss = DQNLoss(dqn_actor(q), loss_function=cfg.loss, delay_value=True, double_dqn=cfg.double_dqn, action_space=SPEC)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.gamma)
    target = plain(learner.targets["q"], build=lambda: models.policy_network(learner.architecture))
    set_params(loss.target_value_network_params, [dqn_actor(target)])
    return loss, q


def grads_of(stacked, leaf, build) -> list[torch.Tensor]:
    """A leaf's gradient, laid out as the plain network's parameters."""
    return [p.detach() for p in plain(stacked, flatten([w.grad for w in leaf]), build).parameters()]


@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("distance", ["smooth_l1", "l2"])
def test_the_dqn_loss_and_its_gradient_are_torchrls(double, distance):
    cfg, learner = one_member("dqn", double_dqn=double, loss=distance)
    batch = learner.sample(torch.Generator().manual_seed(0))
    loss, q = dqn_reference(cfg, learner)
    theirs = loss(td_batch(batch, discrete=True))["loss"]
    theirs.backward()
    leaf = learner.net.leaf()
    ours = dqn_loss(learner.net, learner.targets["q"], leaf, batch, cfg)["loss"]
    ours.sum().backward()
    torch.testing.assert_close(ours[0], theirs.detach())
    for g_ours, p in zip(grads_of(learner.net, leaf, lambda: models.policy_network(learner.architecture)),
                         q.parameters(), strict=True):
        torch.testing.assert_close(g_ours, p.grad, rtol=1e-4, atol=1e-6)


def ddpg_reference(cfg, learner, td3: bool):
    arch = learner.architecture
    actor_net = learner.export(0).train()

    def critic_net(k):
        return plain(learner.nets[k], build=lambda: models.critic_network(N_OBS, 1, cfg.hidden, cfg.activation))

    actor = TensorDictModule(actor_net, in_keys=["observation"], out_keys=["action"])
    critics = [critic_net(k) for k in ("critic", "critic2") if k in learner.nets]
    critic = TensorDictModule(critics[0], in_keys=["observation", "action"], out_keys=["state_action_value"])
    if td3:
        loss = TD3Loss(actor, critic, action_spec=Bounded(-1.0, 1.0, (1,)), num_qvalue_nets=2,
                       policy_noise=cfg.target_noise, noise_clip=cfg.target_noise_clip, loss_function="l2")
        wrap = lambda net: TensorDictModule(net, in_keys=["observation", "action"],  # noqa: E731
                                            out_keys=["state_action_value"])
        set_params(loss.qvalue_network_params, [wrap(c) for c in critics])
        targets = [plain(learner.targets[k], build=lambda: models.critic_network(N_OBS, 1, cfg.hidden, cfg.activation))
                   for k in ("critic", "critic2")]
        set_params(loss.target_qvalue_network_params, [wrap(t) for t in targets])
        set_params(loss.actor_network_params, [actor])
    else:
        loss = DDPGLoss(actor, critic, delay_actor=True, delay_value=True, loss_function="l2")
        target_critic = plain(learner.targets["critic"],
                              build=lambda: models.critic_network(N_OBS, 1, cfg.hidden, cfg.activation))
        set_params(loss.target_value_network_params,
                   [TensorDictModule(target_critic, in_keys=["observation", "action"], out_keys=["state_action_value"])])
    target_actor = plain(learner.targets["actor"], build=lambda: models.policy_network(arch))
    set_params(loss.target_actor_network_params,
               [TensorDictModule(target_actor, in_keys=["observation"], out_keys=["action"])])
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.gamma)
    return loss, actor_net, critics


@pytest.mark.parametrize("penalty,threshold", [(0.0, 0.0), (0.5, 0.0), (0.5, 0.3)])
def test_the_ddpg_losses_and_their_gradients_are_torchrls(penalty, threshold):
    cfg, learner = one_member("ddpg", preactivation_penalty=penalty, preactivation_threshold=threshold)
    batch = learner.sample(torch.Generator().manual_seed(0))
    loss, actor_net, (critic_net,) = ddpg_reference(cfg, learner, td3=False)
    td = td_batch(batch)
    theirs = loss(td)
    actor_loss = theirs["loss_actor"]
    if penalty:  # not TorchRL's: the definition, on the actor's pre-tanh output
        z = models.actor_preactivation(actor_net, td["observation"])
        actor_loss = actor_loss + penalty * models.preactivation_excess(z, threshold).square().mean()
    (theirs["loss_value"] + actor_loss).backward()
    weights = {k: learner.nets[k].leaf() for k in ("actor", "critic")}
    ours = ddpg_loss(learner.nets, learner.targets, weights, batch, cfg)
    sum(v.sum() for k, v in ours.items() if k.startswith("loss")).backward()
    torch.testing.assert_close(ours["loss_value"][0], theirs["loss_value"].detach())
    torch.testing.assert_close((ours["loss_actor"] + ours.get("loss_penalty", 0.0))[0], actor_loss.detach())
    builds = {"actor": lambda: models.policy_network(learner.architecture),
              "critic": lambda: models.critic_network(N_OBS, 1, cfg.hidden, cfg.activation)}
    for k, net in (("actor", actor_net), ("critic", critic_net)):
        for g_ours, p in zip(grads_of(learner.nets[k], weights[k], builds[k]), net.parameters(), strict=True):
            torch.testing.assert_close(g_ours, p.grad, rtol=1e-4, atol=1e-6)


def test_the_td3_losses_and_their_gradients_are_torchrls():
    cfg, learner = one_member("td3", preactivation_penalty=0.0)
    batch = learner.sample(torch.Generator().manual_seed(0))
    loss, actor_net, critics = ddpg_reference(cfg, learner, td3=True)
    torch.manual_seed(11)  # TD3Loss draws its smoothing noise from the global generator, first thing
    batch["target_noise"] = torch.randn(batch["action"][0].shape).unsqueeze(0)
    torch.manual_seed(11)
    theirs = loss(td_batch(batch))
    (theirs["loss_qvalue"] + theirs["loss_actor"]).backward()
    weights = {k: learner.nets[k].leaf() for k in learner.nets}
    ours = ddpg_loss(learner.nets, learner.targets, weights, batch, cfg)
    sum(v.sum() for k, v in ours.items() if k.startswith("loss")).backward()
    torch.testing.assert_close((ours["loss_value"] + ours["loss_value2"])[0], theirs["loss_qvalue"].detach())
    torch.testing.assert_close(ours["loss_actor"][0], theirs["loss_actor"].detach())
    critic_grads = [g.grad for g in loss.qvalue_network_params.values(True, True)]  # [2, ...] each
    build = lambda: models.critic_network(N_OBS, 1, cfg.hidden, cfg.activation)  # noqa: E731
    for i, k in enumerate(("critic", "critic2")):
        for g_ours, g in zip(grads_of(learner.nets[k], weights[k], build), critic_grads, strict=True):
            torch.testing.assert_close(g_ours, g[i], rtol=1e-4, atol=1e-6)
    actor_grads = [g.grad for g in loss.actor_network_params.values(True, True)]
    for g_ours, g in zip(grads_of(learner.net, weights["actor"], lambda: models.policy_network(learner.architecture)),
                         actor_grads, strict=True):
        torch.testing.assert_close(g_ours, g, rtol=1e-4, atol=1e-6)


def test_a_whole_dqn_update_is_torchrls_loss_then_the_clip_then_adam_then_the_soft_update():
    cfg, learner = one_member("dqn", double_dqn=True, max_grad_norm=0.3)
    loss, q = dqn_reference(cfg, learner)
    optimiser = torch.optim.Adam(q.parameters(), lr=cfg.lr)
    updater = SoftUpdate(loss, tau=cfg.tau)
    updater.init_()  # TorchRL's first step would copy the online weights into the targets: done now, then undone
    build = lambda: models.policy_network(learner.architecture)  # noqa: E731
    set_params(loss.target_value_network_params, [dqn_actor(plain(learner.targets["q"], build=build))])
    g = torch.Generator().manual_seed(0)
    for _ in range(6):
        batch = learner.sample(g)
        learner.update(g, batch=batch)
        optimiser.zero_grad()
        loss(td_batch(batch, discrete=True))["loss"].backward()
        torch.nn.utils.clip_grad_norm_(q.parameters(), cfg.max_grad_norm)
        optimiser.step()
        updater.step()
    for ours, theirs in zip(plain(learner.net, build=build).parameters(), q.parameters(), strict=True):
        torch.testing.assert_close(ours, theirs.detach(), rtol=1e-4, atol=1e-5)
    target = TensorDict.from_module(dqn_actor(plain(learner.targets["q"], build=build)))
    for key, value in loss.target_value_network_params.items(True, True):
        torch.testing.assert_close(target[key], value.data, rtol=1e-4, atol=1e-5)
