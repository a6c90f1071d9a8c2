"""PPO (dogsheep_marl.training.ppo): its losses are TorchRL's ``ClipPPOLoss``, its advantages
TorchRL's functional GAE, a population of it is its standalone runs, its checkpoint acts
greedily, its config is checked, a tiny run learns.

The reference is TorchRL's ``ClipPPOLoss`` (``loss_critic_type="l2"``, ``critic_coeff`` our
``value_coef``, ``entropy_coeff`` our ``entropy_coef``, ``normalize_advantage=False``) with a
policy and a value network built from the same weights, on the same minibatch (the
observations, actions, old log-probabilities, advantages and value targets). Where the
definitions differ the test makes them agree:

* the advantage: ours is standardised over the minibatch in the learner before the loss
  (``model.normalize_advantage``), so both losses are handed the same advantage, TorchRL's
  with its own normalisation off;
* the discrete policy is ``torch.distributions.Categorical`` over the actor's logits (its
  entropy closed-form, as ours);
* the continuous policy is TorchRL's ``TanhNormal`` (``loc`` the actor's first output,
  ``scale`` ``exp`` of the second clamped to ``[−5, 2]``, as ours), whose log-density is ours
  to float tolerance; it has no closed-form entropy, and ``ClipPPOLoss`` would take a
  one-sample Monte-Carlo estimate: ours is the pre-squash Gaussian's, so the test's
  ``TanhNormal`` gives that as its ``entropy()`` (:class:`GaussianEntropyTanhNormal`);
* ``loss_critic``'s ``distance_loss`` ``l2`` has no ½, as ours.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.modules import ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value.functional import generalized_advantage_estimate

from dogsheep_marl import evaluation
from dogsheep_marl.errors import ConfigError
from dogsheep_marl.policies import ScriptedDog
from dogsheep_marl.rules import N_OBS
from dogsheep_marl.training import load_policy, models
from dogsheep_marl.training.config import resolve_config
from dogsheep_marl.training.learner import StackedLearner
from dogsheep_marl.training.networks import flatten
from dogsheep_marl.training.population import train_population
from dogsheep_marl.training.ppo import ppo_loss
from dogsheep_marl.training.rollout import RolloutStorage
from test_learning_core import N_ACTIONS, assert_members_equal, model_cfg
from test_losses import grads_of, plain
from test_sac import LocScale  # the actor's two outputs as TanhNormal's parameters

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
T = 32  # the tests' rollout


def _cfg(name: str, **over):
    cfg = model_cfg(name, **over)
    cfg.rollout_steps, cfg.batch_size = over.get("rollout_steps", T), over.get("batch_size", 8)
    cfg.epochs = over.get("epochs", 3)
    return cfg


def n_actions(cfg) -> int:
    return N_ACTIONS if cfg.algorithm == "ppo" else 1


def play(learners_and_rows, steps: int = T, seed: int = 0, M: int = 3) -> None:
    """``steps`` frames of ``M`` games' random transitions (some ending, some terminally), each
    learner storing its own rows of them with actions drawn by the first learner."""
    g = torch.Generator().manual_seed(seed)
    first = learners_and_rows[0][0]
    for _ in range(steps):
        obs, next_obs = torch.rand(M, N_OBS, generator=g), torch.rand(M, N_OBS, generator=g)
        action = first.act(obs, first.level(torch.zeros(M)), g)
        reward = torch.randn(M, generator=g)
        ended = torch.rand(M, generator=g) < 0.15
        terminated = ended & (torch.rand(M, generator=g) < 0.6)
        for learner, rows in learners_and_rows:
            learner.store(obs[rows], next_obs[rows], action[rows], reward[rows], terminated[rows].float(),
                          ended=ended[rows])


def population(cfg, seeds=(3, 4, 5)):
    n = n_actions(cfg)
    pop, singles = StackedLearner(cfg, n, list(seeds)), [StackedLearner(cfg, n, [s]) for s in seeds]
    return pop, singles


# -- the loss ------------------------------------------------------------------------------------
class GaussianEntropyTanhNormal(TanhNormal):
    """TorchRL's ``TanhNormal`` whose entropy is its pre-squash Gaussian's (ours; module docstring)."""

    def entropy(self):
        return self.root_dist.entropy().sum(-1)


def minibatch(learner: StackedLearner) -> dict:
    """Member 0's whole rollout as one minibatch, with its GAE advantages (standardised) and targets."""
    c, d = learner.mcfg, learner.rollout.data
    with torch.no_grad():
        adv, ret = learner.rollout.advantages(learner.nets["value"](d["next_observation"]).squeeze(-1),
                                              c.gamma, c.gae_lambda)
    adv = (adv - adv.mean(-1, keepdim=True)) / (adv.std(-1, keepdim=True) + 1e-8)
    return {"features": learner.policy_input(d["observation"]), "observation": d["observation"],
            "action": d["action"], "log_prob": d["log_prob"], "advantage": adv, "value_target": ret}


def ppo_reference(cfg, learner):
    discrete = cfg.algorithm == "ppo"
    n_out = N_ACTIONS if discrete else 2
    actor_build = lambda: models.mlp(N_OBS, n_out, cfg.actor_hidden, cfg.activation)  # noqa: E731
    value_build = lambda: models.mlp(N_OBS, 1, cfg.hidden, cfg.activation)  # noqa: E731
    actor_net = plain(learner.nets["actor"], build=actor_build)
    if discrete:
        actor = ProbabilisticActor(TensorDictModule(actor_net, in_keys=["observation"], out_keys=["logits"]),
                                   in_keys=["logits"], distribution_class=torch.distributions.Categorical)
    else:
        actor = ProbabilisticActor(
            TensorDictModule(LocScale(actor_net), in_keys=["observation"], out_keys=["loc", "scale"]),
            in_keys=["loc", "scale"], distribution_class=GaussianEntropyTanhNormal)
    value = TensorDictModule(plain(learner.nets["value"], build=value_build), in_keys=["observation"],
                             out_keys=["state_value"])
    loss = ClipPPOLoss(actor, value, clip_epsilon=cfg.clip_epsilon, entropy_bonus=True,
                       entropy_coeff=cfg.entropy_coef, critic_coeff=cfg.value_coef, loss_critic_type="l2",
                       normalize_advantage=False)
    return loss, actor_build, value_build


@pytest.mark.parametrize("name", ["ppo", "ppo_continuous"])
def test_the_ppo_losses_and_their_gradients_are_torchrls(name):
    cfg = _cfg(name, entropy_coef=0.05, clip_epsilon=0.1)  # an entropy bonus in both; a tight clip, that acts
    learner = StackedLearner(cfg, n_actions(cfg), [3])
    play([(learner, slice(0, 1))], M=1)
    g = torch.Generator().manual_seed(5)  # the policy moved on since it acted: ratios off 1, some clipped
    learner.nets["actor"].flat = learner.nets["actor"].flat + 0.1 * torch.randn(learner.nets["actor"].flat.shape,
                                                                                  generator=g)
    batch = minibatch(learner)
    loss, actor_build, value_build = ppo_reference(cfg, learner)
    b = {k: v[0] for k, v in batch.items()}
    td = TensorDict({"observation": b["observation"],
                     "action": b["action"].squeeze(-1).long() if name == "ppo" else b["action"],
                     loss.tensor_keys.sample_log_prob: b["log_prob"], "advantage": b["advantage"][:, None],
                     "value_target": b["value_target"][:, None]}, batch_size=[T])
    theirs = loss(td)
    assert 0 < float(theirs["clip_fraction"]) < 1  # the clip acts on some of the batch, not all
    (theirs["loss_objective"] + theirs["loss_critic"] + theirs["loss_entropy"]).backward()
    weights = {k: learner.nets[k].leaf() for k in learner.nets}
    ours = ppo_loss(learner.nets, weights, batch, cfg, name == "ppo")
    sum(v.sum() for k, v in ours.items() if k.startswith("loss")).backward()
    for k in ("loss_objective", "loss_critic", "loss_entropy"):
        torch.testing.assert_close(ours[k][0], theirs[k].detach(), rtol=1e-5, atol=1e-6, msg=lambda e: f"{k}: {e}")
    torch.testing.assert_close(ours["clip_fraction"][0], theirs["clip_fraction"])
    for k, params, build in (("actor", loss.actor_network_params, actor_build),
                             ("value", loss.critic_network_params, value_build)):
        for g_ours, g_theirs in zip(grads_of(learner.nets[k], weights[k], build),
                                    [p.grad for p in params.values(True, True)], strict=True):
            torch.testing.assert_close(g_ours, g_theirs, rtol=1e-4, atol=1e-6, msg=lambda e: f"{k}: {e}")


# -- GAE -----------------------------------------------------------------------------------------
def test_the_rollouts_advantages_are_torchrls_gae_per_member_and_the_recursion():
    """The stacked ``[M, T]`` rollout's GAE is TorchRL's functional GAE of each member's
    trajectory alone, and the docstring's recursion (a time-out bootstraps, a terminal step
    does not, an ended step cuts the trace)."""
    M, gamma, lmbda = 3, 0.9, 0.8
    g = torch.Generator().manual_seed(0)
    r = RolloutStorage(M, T, N_OBS)
    for _ in range(T):
        ended = torch.rand(M, generator=g) < 0.25
        r.add(observation=torch.rand(M, N_OBS, generator=g), next_observation=torch.rand(M, N_OBS, generator=g),
              action=torch.rand(M, 1, generator=g), log_prob=torch.randn(M, generator=g),
              value=torch.randn(M, generator=g), reward=torch.randn(M, generator=g),
              terminated=(ended & (torch.rand(M, generator=g) < 0.5)).float(), ended=ended.float())
    assert bool(r.full().all())
    d = r.data
    assert (d["ended"].bool() & ~d["terminated"].bool()).any() and d["terminated"].bool().any()
    next_value = torch.randn(M, T, generator=g)
    adv, target = r.advantages(next_value, gamma, lmbda)
    for m in range(M):
        a, t = generalized_advantage_estimate(gamma, lmbda, d["value"][m, :, None], next_value[m, :, None],
                                              d["reward"][m, :, None], d["ended"][m, :, None].bool(),
                                              d["terminated"][m, :, None].bool())
        torch.testing.assert_close(adv[m], a.squeeze(-1))
        torch.testing.assert_close(target[m], t.squeeze(-1))
        running = 0.0
        for s in reversed(range(T)):
            delta = (d["reward"][m, s] + gamma * (1 - d["terminated"][m, s]) * next_value[m, s] - d["value"][m, s])
            running = delta + gamma * lmbda * (1 - d["ended"][m, s]) * running
            torch.testing.assert_close(adv[m, s], running, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(target[m], adv[m] + d["value"][m])


# -- the population ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["ppo", "ppo_continuous"])
def test_a_ppo_population_of_three_holds_the_weights_of_three_standalone_runs(name):
    cfg = _cfg(name, max_grad_norm=0.5)  # a tight clip, so that it acts, per member
    pop, singles = population(cfg)
    g = torch.Generator().manual_seed(1)
    for it in range(2):  # two rollouts, each a whole update (epochs × minibatches)
        play([(pop, slice(None))] + [(s, slice(m, m + 1)) for m, s in enumerate(singles)], seed=it)
        assert bool(pop.ready().all()) and all(bool(s.ready().all()) for s in singles)
        for m, single in enumerate(singles):  # stored under each one's own weights, alike
            torch.testing.assert_close(pop.rollout.data["log_prob"][m], single.rollout.data["log_prob"][0])
        order = torch.stack([torch.rand(3, T, generator=g).argsort(-1) for _ in range(cfg.epochs)])
        out = pop.update(g, batch={"order": order})
        for m, single in enumerate(singles):
            theirs = single.update(g, batch={"order": order[:, m : m + 1]})
            torch.testing.assert_close(out["loss_objective"][m], theirs["loss_objective"][0], rtol=1e-4, atol=1e-6)
        assert not bool(pop.ready().any())  # the rollouts were cleared
    assert_members_equal(pop, singles)
    assert pop.updates == 2 * cfg.epochs * (T // cfg.batch_size)
    assert not torch.equal(pop.net.flat, StackedLearner(cfg, pop.n_actions, [3, 4, 5]).net.flat)  # it learned


@pytest.mark.parametrize("name", ["ppo", "ppo_continuous"])
def test_each_minibatch_of_an_update_is_its_frames_of_the_rollout_with_their_advantages(name, monkeypatch):
    """An update's minibatches are the rollout's frames in the drawn order, each field (the
    advantage, standardised over the minibatch, and the value target included) of the same frames."""
    cfg = _cfg(name, epochs=2)
    pop, _ = population(cfg)
    play([(pop, slice(None))])
    c, d = pop.mcfg, pop.rollout.data
    with torch.no_grad():
        adv, ret = pop.rollout.advantages(pop.nets["value"](d["next_observation"]).squeeze(-1), c.gamma, c.gae_lambda)
    seen = []
    update = pop._update
    monkeypatch.setattr(pop, "_update", lambda g, rows, batch: seen.append(batch) or update(g, rows, batch))
    order = torch.stack([torch.rand(3, T, generator=torch.Generator().manual_seed(e)).argsort(-1) for e in range(2)])
    pop.update(torch.Generator(), batch={"order": order})
    assert len(seen) == 2 * T // cfg.batch_size
    for i, batch in enumerate(seen):
        idx = order[i // (T // cfg.batch_size), :, (i % (T // cfg.batch_size)) * cfg.batch_size:][:, : cfg.batch_size]
        rows = torch.arange(3)[:, None]
        a = adv[rows, idx]
        torch.testing.assert_close(batch["advantage"], (a - a.mean(-1, keepdim=True)) / (a.std(-1, keepdim=True) + 1e-8))
        torch.testing.assert_close(batch["value_target"], ret[rows, idx])
        for k in ("observation", "action", "log_prob"):
            torch.testing.assert_close(batch[k], d[k][rows, idx])


def test_a_ppo_member_left_out_changes_in_nothing_and_keeps_its_rollout():
    cfg = _cfg("ppo")
    pop, _ = population(cfg)
    play([(pop, slice(None))])
    before = {k: n.flat.clone() for k, n in pop.nets.items()}
    rows = torch.tensor([True, False, True])
    pop.update(torch.Generator().manual_seed(0), rows)
    for k, n in pop.nets.items():
        assert torch.equal(n.flat[1], before[k][1]) and not torch.equal(n.flat[0], before[k][0])
    assert pop.ready().tolist() == [False, True, False]


# -- the checkpoint, the state ---------------------------------------------------------------------
@pytest.mark.parametrize("name", ["ppo", "ppo_continuous"])
def test_a_ppo_checkpoint_acts_as_the_learner_greedily(name):
    cfg = _cfg(name)
    learner = StackedLearner(cfg, n_actions(cfg), [3, 4])
    obs = torch.rand(2, 5, N_OBS, generator=torch.Generator().manual_seed(0))
    greedy = learner.greedy(obs)
    for m in range(2):
        net = learner.export(m)
        assert torch.equal(models.greedy_action(learner.architecture, net, obs[m]), greedy[m]) or \
            torch.allclose(models.greedy_action(learner.architecture, net, obs[m]), greedy[m])
        torch.testing.assert_close(models.greedy_action(learner.architecture,
                                                        learner.export(0, flatten(learner.net.params)[m : m + 1]),
                                                        obs[m]), greedy[m])
    a = learner.act(obs, learner.level(torch.zeros(2)), torch.Generator().manual_seed(1))
    assert a.shape == greedy.shape and not torch.equal(a, greedy)


def test_a_ppo_learner_saved_and_loaded_continues_identically_and_keeps_members():
    cfg = _cfg("ppo_continuous")
    a, _ = population(cfg)
    play([(a, slice(None))], steps=T // 2)  # half a rollout, saved with it
    b = StackedLearner(cfg, 1, [7, 8, 9])
    b.load_state_dict(a.state_dict())
    play([(a, slice(None))], steps=T // 2, seed=1)
    play([(b, slice(None))], steps=T // 2, seed=1)
    a.update(torch.Generator().manual_seed(3))
    b.update(torch.Generator().manual_seed(3))
    for k in a.nets:
        torch.testing.assert_close(a.nets[k].flat, b.nets[k].flat)
        torch.testing.assert_close(a.optimisers[k].exp_avg_sq, b.optimisers[k].exp_avg_sq)
    flat = a.net.flat.clone()
    a.keep(torch.tensor([0, 2]))
    torch.testing.assert_close(a.net.flat, flat[[0, 2]])
    play([(a, slice(None))], M=2)
    a.update(torch.Generator().manual_seed(4))  # and it still learns


# -- the config --------------------------------------------------------------------------------
def run_cfg(run_dir, model, *extra):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name="ddpg" if model == "ppo_continuous" else "dqn",
                       overrides=[f"run_dir={run_dir}", f"model={model}", "logger=none",
                                  "logger.progress_bar=false", "budget.resolution_error=false", *extra])


@pytest.mark.parametrize("key,value,message", [
    ("rollout_steps", 100, "model.rollout_steps=100"), ("updates_per_frame", 2.0, "model.updates_per_frame=2.0"),
    ("clip_epsilon", 0.0, "model.clip_epsilon=0.0"), ("gae_lambda", 1.5, "model.gae_lambda=1.5"),
    ("epochs", 0, "model.epochs=0"), ("entropy_coef", -0.1, "model.entropy_coef=-0.1"),
    ("n_step", 3, "model.n_step=3"),
])
def test_a_bad_ppo_value_is_refused_naming_its_key(tmp_path, key, value, message):
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        resolve_config(run_cfg(tmp_path, "ppo", f"model.{key}={value}"))


@pytest.mark.parametrize("key,value,message", [
    ("target_kl", 0.0, "model.target_kl=0.0"), ("log_std_min", -30, "model.log_std_min=-30"),
    ("init_log_std", -8, r"model.init_log_std=-8.*\[-5.0, 2.0\]"), ("observation", "polar", "model.observation='polar'"),
])
def test_a_bad_continuous_ppo_value_is_refused_naming_its_key(tmp_path, key, value, message):
    """The continuous PPO's keys of its start (``init_log_std`` at least ``log_std_min``), its
    inputs and its KL stop."""
    with pytest.raises(ConfigError, match=message.replace("model.", r"model\.")):
        resolve_config(run_cfg(tmp_path, "ppo_continuous", f"model.{key}={value}"))


def test_each_ppo_acts_only_in_its_set(tmp_path):
    resolve_config(run_cfg(tmp_path / "a", "ppo"))
    resolve_config(run_cfg(tmp_path / "b", "ppo_continuous"))
    with pytest.raises(ConfigError, match="env.sheep_action"):
        resolve_config(run_cfg(tmp_path / "c", "ppo", "env.sheep_action=continuous"))
    with pytest.raises(ConfigError, match="env.sheep_action"):
        resolve_config(run_cfg(tmp_path / "d", "ppo_continuous", "env.sheep_action=attenuated"))


TINY = ["seed=0", "budget.eval_every=0", "budget.select_best=false", "budget.eval_episodes=500",
        "budget.checkpoint_every=0", "budget.log_every=10", "model.hidden=[32,32]", "model.actor_hidden=[32,32]",
        "model.actor_lr=1e-3", "model.critic_lr=1e-3", "model.epochs=10"]


@pytest.mark.parametrize("name", ["ppo", "ppo_continuous"])
def test_a_tiny_ppo_run_beats_the_straight_sheep_and_its_untrained_self(tmp_path, name):
    """One member, 400 episodes against the scripted dog (speed ratio 2), rollouts of 512 frames:
    its greedy sheep escapes more often than the straight-running sheep from the same starts
    (the grade's baseline) and than its own untrained network (the same seed, a rollout never
    full: no update), and its checkpoint, loaded as a policy, escapes from the same starts as often."""
    start = time.perf_counter()
    (r,) = train_population([run_cfg(tmp_path / "m0", name, *TINY, "budget.train_episodes=400",
                                     "model.rollout_steps=512")], str(tmp_path / "state"))
    assert time.perf_counter() - start < 60
    (untrained,) = train_population([run_cfg(tmp_path / "u0", name, *TINY, "budget.train_episodes=2",
                                             "model.rollout_steps=65536")], str(tmp_path / "ustate"))
    grade = r["grade"]
    assert grade["escape_rate"] > grade["baselines"]["straight"], grade
    assert grade["escape_rate"] > untrained["grade"]["escape_rate"] + 0.05, (grade, untrained["grade"])
    sheep = load_policy(str(tmp_path / "m0" / "checkpoint.pt"))
    assert sheep.architecture["algorithm"] == name
    again = evaluation.evaluate(sheep, ScriptedDog(sheep.params), sheep.params, 500, 0)
    assert again["escape_rate"] == grade["escape_rate"]


def test_a_member_past_target_kl_takes_no_more_steps_in_its_iteration(monkeypatch):
    """``model.target_kl``: without it every minibatch of every epoch steps; at a target every
    member passes after a step, the iteration ends (break: the stop ignored fails it)."""
    steps = {}
    for kl in (None, 1e-9):
        cfg = _cfg("ppo_continuous", target_kl=kl)
        pop, _ = population(cfg)
        play([(pop, slice(None))])
        seen = []
        update = pop._update
        monkeypatch.setattr(pop, "_update", lambda g, rows, batch: seen.append(rows) or update(g, rows, batch))
        pop.update(torch.Generator().manual_seed(0))
        steps[kl] = seen
    assert len(steps[None]) == cfg.epochs * T // cfg.batch_size and all(r is None for r in steps[None])
    assert len(steps[1e-9]) <= 2  # every member's KL is past 1e-9 after its first step: none is left


def test_target_kl_stops_each_member_by_its_own_kl(monkeypatch):
    """Member 1's approximate KL is made 1 on every minibatch, the others' 0: at
    ``target_kl=0.5`` member 1 steps on the first minibatch only, the others on every one."""
    cfg = _cfg("ppo_continuous", target_kl=0.5)
    pop, _ = population(cfg)
    play([(pop, slice(None))])
    loss = pop.algo.loss

    def made_up(*args):
        out = loss(*args)
        out["kl_approx"] = torch.tensor([0.0, 1.0, 0.0])
        return out

    seen = []
    update = pop._update
    monkeypatch.setattr(pop.algo, "loss", made_up)
    monkeypatch.setattr(pop, "_update", lambda g, rows, batch: seen.append(rows) or update(g, rows, batch))
    before = pop.nets["actor"].flat.clone()
    pop.update(torch.Generator().manual_seed(0))
    assert len(seen) == cfg.epochs * T // cfg.batch_size and seen[0] is None
    assert all(r.tolist() == [True, False, True] for r in seen[1:])
    assert not torch.equal(pop.nets["actor"].flat[1], before[1])  # its one step
