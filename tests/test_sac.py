"""SAC (dogsheep_marl.training.sac): its losses are TorchRL's ``SACLoss``, a population of it is
its standalone runs, a tiny run learns, its checkpoint acts greedily, its config is checked.

The reference is TorchRL's ``SACLoss`` without a value network (its "v2"), with a
``TanhNormal`` actor built from the same weights (its ``loc`` the actor's first output, its
``scale`` ``exp`` of the second clamped to ``[−5, 2]``, as ours), two Q-value networks
(``delay_qvalue=True``, the targets apart from the online critics), ``loss_function="l2"``,
the same ``alpha_init`` and ``target_entropy`` and a TD(0) estimator. Where the definitions
differ the test makes them agree:

* ``SACLoss`` draws its reparameterised actions from torch's global generator inside the
  loss (``Normal.rsample``'s standard normal draws, first at ``s'`` for the target, then at
  ``s`` for the actor); ours are drawn with the batch (``batch["next_noise"]``,
  ``batch["noise"]``): the test hands ours to TorchRL's ``Normal.rsample`` in that order;
* its log-density is ``TanhNormal.rsample_and_log_prob``'s (``Normal.log_prob`` of the
  pre-tanh draw minus ``TanhTransform``'s log-det), ours written out
  (:func:`~dogsheep_marl.training.sac.squashed_sample`): equal to float tolerance;
* ``loss_qvalue`` is the sum over the two critics of the mean squared error (TorchRL's
  ``distance_loss`` ``l2`` has no ½), as ours.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import ProbabilisticActor, TanhNormal
from torchrl.objectives import SACLoss, ValueEstimators

from dogsheep_marl import evaluation
from dogsheep_marl.errors import ConfigError
from dogsheep_marl.policies import ScriptedDog
from dogsheep_marl.rules import N_OBS
from dogsheep_marl.training import load_policy, models
from dogsheep_marl.training.config import resolve_config
from dogsheep_marl.training.learner import StackedLearner
from dogsheep_marl.training.networks import flatten
from dogsheep_marl.training.population import train_population
from dogsheep_marl.training.sac import LOG_STD_MAX, LOG_STD_MIN, sac_loss
from test_learning_core import assert_members_equal, fill, learners, model_cfg
from test_losses import grads_of, one_member, plain, set_params, td_batch

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")


class LocScale(nn.Module):
    """The actor's two outputs as TorchRL's ``TanhNormal`` parameters."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, obs):
        out = self.net(obs)
        return out[..., :1], out[..., 1:].clamp(LOG_STD_MIN, LOG_STD_MAX).exp()


def sac_reference(cfg, learner):
    actor_build = lambda: models.mlp(N_OBS, 2, cfg.actor_hidden, cfg.activation)  # noqa: E731
    critic_build = lambda: models.critic_network(N_OBS, 1, cfg.hidden, cfg.activation)  # noqa: E731
    actor_net = plain(learner.nets["actor"], build=actor_build).train()
    actor = ProbabilisticActor(
        TensorDictModule(LocScale(actor_net), in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], distribution_class=TanhNormal, spec=Bounded(-1.0, 1.0, (1,)))
    wrap = lambda net: TensorDictModule(net, in_keys=["observation", "action"],  # noqa: E731
                                        out_keys=["state_action_value"])
    critics = [plain(learner.nets[k], build=critic_build) for k in ("critic", "critic2")]
    loss = SACLoss(actor, wrap(critics[0]), num_qvalue_nets=2, loss_function="l2",
                   alpha_init=float(learner.nets["log_alpha"].value[0].exp()), target_entropy=cfg.target_entropy,
                   delay_qvalue=True, action_spec=Bounded(-1.0, 1.0, (1,)))
    set_params(loss.qvalue_network_params, [wrap(c) for c in critics])
    set_params(loss.target_qvalue_network_params,
               [wrap(plain(learner.targets[k], build=critic_build)) for k in ("critic", "critic2")])
    set_params(loss.actor_network_params, [actor])
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.gamma)
    return loss, actor_build, critic_build


@pytest.mark.parametrize("alpha", [1.0, 0.2])
def test_the_sac_losses_and_their_gradients_are_torchrls(alpha, monkeypatch):
    cfg, learner = one_member("sac")
    learner.nets["log_alpha"].params[0].fill_(math.log(alpha))
    batch = learner.sample(torch.Generator().manual_seed(0))
    loss, actor_build, critic_build = sac_reference(cfg, learner)
    draws = [batch["next_noise"][0], batch["noise"][0]]  # TorchRL's order: the target's, then the actor's

    def standard_normal(shape, dtype, device):
        eps = draws.pop(0)
        assert tuple(eps.shape) == tuple(shape)
        return eps.to(dtype)

    monkeypatch.setattr(torch.distributions.normal, "_standard_normal", standard_normal)
    theirs = loss(td_batch(batch))
    assert not draws
    (theirs["loss_qvalue"] + theirs["loss_actor"] + theirs["loss_alpha"]).backward()
    weights = {k: learner.nets[k].leaf() for k in learner.nets}
    ours = sac_loss(learner.nets, learner.targets, weights, batch, cfg)
    sum(v.sum() for k, v in ours.items() if k.startswith("loss")).backward()
    for k in ("loss_qvalue", "loss_actor", "loss_alpha"):
        torch.testing.assert_close(ours[k][0], theirs[k].detach(), rtol=1e-5, atol=1e-6, msg=lambda e: f"{k}: {e}")
    critic_grads = [g.grad for g in loss.qvalue_network_params.values(True, True)]  # [2, ...] each
    for i, k in enumerate(("critic", "critic2")):
        for g_ours, g in zip(grads_of(learner.nets[k], weights[k], critic_build), critic_grads, strict=True):
            torch.testing.assert_close(g_ours, g[i], rtol=1e-4, atol=1e-6)
    actor_grads = [g.grad for g in loss.actor_network_params.values(True, True)]
    for g_ours, g in zip(grads_of(learner.nets["actor"], weights["actor"], actor_build), actor_grads, strict=True):
        torch.testing.assert_close(g_ours, g, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(weights["log_alpha"][0].grad.reshape(()), loss.log_alpha.grad.reshape(()))


@pytest.mark.parametrize("over", [{}, {"n_step": 3}])
def test_a_sac_population_of_three_holds_the_weights_of_three_standalone_runs(over):
    cfg = model_cfg("sac", **over, max_grad_norm=0.5)
    pop, singles = learners(cfg)
    for m, single in enumerate(singles):  # each member its own α (Adam moves them alike from one value)
        pop.nets["log_alpha"].params[0][m] = single.nets["log_alpha"].params[0][0] = math.log(0.2 * (m + 1))
    fill(pop, singles)
    g = torch.Generator().manual_seed(1)
    for _ in range(7):
        batch = pop.sample(g)
        pop.update(g, batch=batch)
        for m, single in enumerate(singles):
            single.update(g, batch={k: v[m : m + 1] for k, v in batch.items()})
    assert_members_equal(pop, singles)
    fresh = StackedLearner(cfg, 1, [3, 4, 5])
    for k in ("actor", "log_alpha"):  # it learned, α too
        assert not torch.equal(pop.nets[k].params[0], fresh.nets[k].params[0])


def test_a_sac_checkpoint_acts_as_the_learner_greedily_and_explores_by_its_draws():
    cfg = model_cfg("sac")
    learner = StackedLearner(cfg, 1, [3, 4])
    obs = torch.rand(2, 5, N_OBS, generator=torch.Generator().manual_seed(0))
    greedy = learner.greedy(obs)
    for m in range(2):
        net = learner.export(m)
        torch.testing.assert_close(models.greedy_action(learner.architecture, net, obs[m]), greedy[m])
        torch.testing.assert_close(learner.export(0, flatten(learner.net.params)[m : m + 1])(obs[m]), greedy[m])
    a = learner.act(obs, learner.level(torch.zeros(2)), torch.Generator().manual_seed(1))
    assert a.shape == greedy.shape and (a.abs() < 1).all() and not torch.allclose(a, greedy)


def run_cfg(run_dir, *extra):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name="ddpg", overrides=[f"run_dir={run_dir}", "model=sac", "logger=none",
                                                      "logger.progress_bar=false", "budget.resolution_error=false",
                                                      *extra])


def test_a_tiny_sac_run_beats_the_straight_sheep(tmp_path):
    """One member, 120 episodes against the scripted dog (speed ratio 2): its greedy sheep escapes
    more often than the straight-running sheep from the same starts (the grade's baseline), and
    its checkpoint, loaded as a policy, escapes from the same starts as often."""
    extra = ["budget.train_episodes=120", "budget.eval_every=0", "budget.select_best=false",
             "budget.eval_episodes=500", "budget.checkpoint_every=0", "budget.log_every=10",
             "model.hidden=[32,32]", "model.actor_hidden=[32,32]", "model.batch_size=32",
             "model.learning_starts=200", "model.updates_per_frame=1.0"]
    start = time.perf_counter()
    (r,) = train_population([run_cfg(tmp_path / "m0", "seed=0", *extra)], str(tmp_path / "state"))
    assert r["grade"]["escape_rate"] > r["grade"]["baselines"]["straight"], r["grade"]
    assert time.perf_counter() - start < 60
    sheep = load_policy(str(tmp_path / "m0" / "checkpoint.pt"))  # the checkpoint is a plain actor, read as DDPG's
    assert sheep.architecture["algorithm"] == "sac" and isinstance(sheep.network[-1], nn.Tanh)
    grade = evaluation.evaluate(sheep, ScriptedDog(sheep.params), sheep.params, 500, 0)
    assert grade["escape_rate"] == r["grade"]["escape_rate"]


@pytest.mark.parametrize("key,value,message", [
    ("alpha_init", 0.0, "model.alpha_init=0.0"), ("alpha_lr", -1e-3, "model.alpha_lr=-0.001"),
    ("target_entropy", "nan", "model.target_entropy=nan"), ("actor_lr", 0.0, "model.actor_lr=0.0"),
])
def test_a_bad_sac_value_is_refused_naming_its_key(tmp_path, key, value, message):
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        resolve_config(run_cfg(tmp_path, f"model.{key}={value}"))


def test_sac_acts_only_in_the_continuous_set(tmp_path):
    with pytest.raises(ConfigError, match="env.sheep_action"):
        resolve_config(run_cfg(tmp_path, "env.sheep_action=attenuated"))


def test_a_sac_learner_saved_and_loaded_continues_identically_and_keeps_members():
    """Its state (``log α`` and its Adam moments included) round-trips; a compacted learner
    (``keep``) holds the kept members' rows."""
    cfg = model_cfg("sac", hidden=[16, 16], actor_hidden=[16, 16])
    a, _ = learners(cfg)
    fill(a, [StackedLearner(cfg, 1, [0])] * 3)
    a.nets["log_alpha"].params[0].copy_(torch.tensor([0.2, 0.4, 0.6]).log().reshape(3, 1, 1))  # each its own
    g = torch.Generator().manual_seed(2)
    a.update(g)
    b = StackedLearner(cfg, 1, [7, 8, 9])
    b.load_state_dict(a.state_dict())
    ga, gb = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    for _ in range(3):
        a.update(ga)
        b.update(gb)
    for k in a.nets:
        torch.testing.assert_close(a.nets[k].flat, b.nets[k].flat)
        torch.testing.assert_close(a.optimisers[k].exp_avg_sq, b.optimisers[k].exp_avg_sq)
    alphas = a.nets["log_alpha"].flat.clone()
    a.keep(torch.tensor([0, 2]))
    torch.testing.assert_close(a.nets["log_alpha"].flat, alphas[[0, 2]])
    a.update(ga)  # and it still learns
