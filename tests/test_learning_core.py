"""The learning core (dogsheep_marl.training.learner and its parts): a member's update is its
standalone update, for every algorithm and option.

A population of three and three one-member learners, fed the same transitions and
the same sampled batches, hold the same weights, targets and Adam moments after K
updates, to float tolerance; a member left out of an update (``rows``) changes in
nothing, as if its standalone run had not stepped.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from dogsheep_marl.rules import N_OBS
from dogsheep_marl.training.config import learner_config
from dogsheep_marl.training.learner import StackedLearner
from dogsheep_marl.training.networks import StackedMLP, unflatten
from dogsheep_marl.training.optim import MemberAdam, clip_per_member

N_ACTIONS = 9  # the attenuated set's size; any size will do


def model_cfg(name: str, **over) -> SimpleNamespace:
    """A model config of ``configs/model/NAME.yaml`` (TD3's on DDPG's), with overrides, as plain attributes."""
    merged = learner_config(name)
    merged.update(over, learning_starts=8, batch_size=16, buffer_size=64)
    return SimpleNamespace(**merged)


def transitions(M: int, T: int, algorithm: str, seed: int = 0):
    """``T`` steps of ``M`` games' random transitions (some games ending, some terminally)."""
    g = torch.Generator().manual_seed(seed)
    for _ in range(T):
        obs, next_obs = torch.rand(M, N_OBS, generator=g), torch.rand(M, N_OBS, generator=g)
        if algorithm == "dqn":
            action = torch.randint(N_ACTIONS, (M,), generator=g)
        else:
            action = torch.rand(M, 1, generator=g) * 2 - 1
        reward = torch.randn(M, generator=g)
        ended = torch.rand(M, generator=g) < 0.2
        terminated = ended & (torch.rand(M, generator=g) < 0.7)
        yield obs, next_obs, action, reward, terminated, ended


def learners(cfg, seeds=(3, 4, 5)):
    n = N_ACTIONS if cfg.algorithm == "dqn" else 1
    return StackedLearner(cfg, n, list(seeds)), [StackedLearner(cfg, n, [s]) for s in seeds]


def fill(pop: StackedLearner, singles: list[StackedLearner], T: int = 40) -> None:
    for obs, next_obs, action, reward, terminated, ended in transitions(len(singles), T, pop.algorithm):
        pop.store(obs, next_obs, action, reward, terminated.float(), ended=ended)
        for m, single in enumerate(singles):
            s = slice(m, m + 1)
            single.store(obs[s], next_obs[s], action[s], reward[s], terminated[s].float(), ended=ended[s])


def assert_members_equal(pop: StackedLearner, singles: list[StackedLearner]) -> None:
    """Equal to float tolerance: a batched product of three members rounds differently
    from one of one, and Adam turns a gradient at rounding level into a step of up to its
    learning rate (1e-3) either way, so a few elements may differ by a few 1e-6; a wrong
    update differs by the learning rate, in many elements."""
    for k in pop.nets:
        for m, single in enumerate(singles):
            for ours, theirs, what in ((pop.nets[k].flat, single.nets[k].flat, "weights"),
                                       (pop.targets[k].flat, single.targets[k].flat, "targets"),
                                       (pop.optimisers[k].exp_avg, single.optimisers[k].exp_avg, "Adam's moments"),
                                       (pop.optimisers[k].steps[:, None], single.optimisers[k].steps[:, None], "steps")):
                torch.testing.assert_close(ours[m], theirs[0], rtol=1e-4, atol=5e-5,
                                           msg=lambda e: f"member {m}'s {k} {what}: {e}")


OPTIONS = [
    ("dqn", {}), ("dqn", {"double_dqn": True}), ("dqn", {"dueling": True}), ("dqn", {"n_step": 3}),
    ("dqn", {"loss": "l2", "double_dqn": True, "dueling": True, "n_step": 2}),
    ("ddpg", {}), ("ddpg", {"preactivation_threshold": 0.0}), ("ddpg", {"preactivation_penalty": 0.0}),
    ("ddpg", {"n_step": 3}), ("ddpg", {"activation": "tanh"}), ("dqn", {"activation": "elu"}),
    ("td3", {}), ("td3", {"n_step": 2, "policy_delay": 3}),
    ("ddpg", {"observation": "relative", "actor_fourier": [8, 2.0]}), ("td3", {"actor_fourier": [8, 2.0]}),
]


@pytest.mark.parametrize("name,over", OPTIONS, ids=[f"{n}-{o}" for n, o in OPTIONS])
def test_a_population_of_three_holds_the_weights_of_three_standalone_runs(name, over):
    cfg = model_cfg(name, **over, max_grad_norm=0.5)  # a tight clip, so that it acts, per member
    pop, singles = learners(cfg)
    fill(pop, singles)
    g = torch.Generator().manual_seed(1)
    for _ in range(7):
        batch = pop.sample(g)
        pop.update(g, batch=batch)
        for m, single in enumerate(singles):
            single.update(g, batch={k: v[m : m + 1] for k, v in batch.items()})
    assert_members_equal(pop, singles)
    assert not torch.equal(pop.net.flat, StackedLearner(cfg, pop.n_actions, [3, 4, 5]).net.flat)  # it learned


@pytest.mark.parametrize("name", ["dqn", "ddpg"])
def test_a_member_left_out_of_an_update_changes_in_nothing(name):
    cfg = model_cfg(name)
    pop, singles = learners(cfg)
    fill(pop, singles)
    g = torch.Generator().manual_seed(2)
    schedule = [[True, True, True], [True, False, True], [False, False, True], [True, True, False]]
    for on in schedule:
        batch = pop.sample(g)
        rows = torch.tensor(on)
        pop.update(g, rows=rows, batch=batch)
        for m, single in enumerate(singles):
            if on[m]:
                single.update(g, batch={k: v[m : m + 1] for k, v in batch.items()})
    assert_members_equal(pop, singles)
    assert pop.optimisers[pop.algorithm == "dqn" and "q" or "actor"].steps.tolist() == [3, 2, 3]


def test_the_clip_is_per_member_as_clip_grad_norm_is_for_one_network():
    torch.manual_seed(0)
    grads = [torch.randn(3, 4, 5) * torch.tensor([0.1, 5.0, 30.0]).reshape(3, 1, 1), torch.randn(3, 1, 5)]
    clipped = [g.clone() for g in grads]
    clip_per_member(clipped, 1.0)
    for m in range(3):
        ps = [torch.nn.Parameter(torch.zeros_like(g[m])) for g in grads]
        for p, g in zip(ps, grads):
            p.grad = g[m].clone()
        torch.nn.utils.clip_grad_norm_(ps, 1.0)
        for p, c in zip(ps, clipped):
            torch.testing.assert_close(c[m], p.grad)


def test_member_adam_is_torch_adam_for_each_member_with_its_own_step_count():
    net = StackedMLP(3, 4, 2, [5], "relu")
    torch.manual_seed(0)
    net.flat = torch.randn(net.flat.shape)
    plain = [torch.nn.Parameter(net.flat[m].clone()) for m in range(3)]
    torch_opts = [torch.optim.Adam([p], lr=0.01) for p in plain]
    ours = MemberAdam(net, 0.01)
    for k in range(6):
        grad = torch.randn(3, net.flat.shape[1])
        rows = torch.tensor([True, k % 2 == 0, k < 2] if k else [True, True, True])
        ours.step(unflatten(grad, net.param_shapes()), rows)
        for m in range(3):
            if rows[m]:
                plain[m].grad = grad[m].clone()
                torch_opts[m].step()
    for m in range(3):
        torch.testing.assert_close(net.flat[m], plain[m].detach())
    assert ours.steps.tolist() == [6, 3, 2]


def test_a_learner_saved_and_loaded_continues_identically():
    cfg = model_cfg("td3", n_step=2)
    a, _ = learners(cfg)
    fill(a, [StackedLearner(cfg, 1, [0])] * 3)
    state = a.state_dict()
    b = StackedLearner(cfg, 1, [7, 8, 9])
    b.load_state_dict(state)
    ga, gb = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    for _ in range(3):
        a.update(ga)
        b.update(gb)
    for k in a.nets:
        torch.testing.assert_close(a.nets[k].flat, b.nets[k].flat)
        torch.testing.assert_close(a.optimisers[k].exp_avg_sq, b.optimisers[k].exp_avg_sq)
