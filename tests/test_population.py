"""Population training (dogsheep_marl.training.population): members are independent runs.

What stacking must not change: a member's network is its plain network, its
gradient is its standalone gradient, its clip is its own. What a population
must do: train every member to its own budget, write each member's files in
the standalone format, learn, refuse members that cannot share it, and resume
a killed population exactly (tests/test_faults.py kills one with SIGKILL; here
it is stopped after a checkpoint in-process).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl import evaluation
from dogsheep_marl.errors import ConfigError
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog, make_policy
from dogsheep_marl.training import load_policy, models
from dogsheep_marl.training.population import (
    STATE_FILE, Population, StackedMLP, StackedReplay, clip_per_member, dqn_losses, train_population,
)

torch.set_num_threads(1)
CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
TINY = ["logger=none", "logger.progress_bar=false", "budget.train_episodes=40", "budget.eval_episodes=300",
        "budget.eval_every=20", "budget.periodic_eval_episodes=50", "budget.checkpoint_every=10",
        "budget.log_every=5", "budget.resolution_error=false", "model.learning_starts=50",
        "model.hidden=[16,16]", "model.batch_size=16"]


def member(run_dir, primary="dqn", *extra):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name=primary, overrides=[f"run_dir={run_dir}", *TINY, *extra])


# -- stacking changes nothing -------------------------------------------------------------------
def test_a_member_computes_what_its_plain_network_computes():
    torch.manual_seed(0)
    plain = [models.q_network(7, 2, [16, 16], "relu") for _ in range(3)]
    stacked = StackedMLP(3, 7, 2, [16, 16], "relu")
    for m, net in enumerate(plain):
        stacked.load_member(m, net)
    x = torch.randn(3, 5, 7)
    out = stacked(x)
    for m, net in enumerate(plain):
        torch.testing.assert_close(out[m], net(x[m]), rtol=1e-6, atol=1e-6)
        back = stacked.export_member(m, models.q_network(7, 2, [16, 16], "relu"))
        assert all(torch.equal(a, b) for a, b in zip(back.state_dict().values(), net.state_dict().values()))


def test_each_member_gets_its_standalone_gradient_and_its_own_clip():
    """The summed loss's gradient, member by member, is the member's own loss's
    gradient; the clip scales each member as clip_grad_norm_ would alone."""
    torch.manual_seed(1)
    plain = [models.q_network(7, 2, [8, 8], "relu") for _ in range(2)]
    stacked, target = StackedMLP(2, 7, 2, [8, 8], "relu"), StackedMLP(2, 7, 2, [8, 8], "relu")
    for m, net in enumerate(plain):
        stacked.load_member(m, net)
        target.load_member(m, net)
    cfg = type("C", (), {"double_dqn": False, "gamma": 0.9, "loss": "l2"})
    batch = {"features": torch.randn(2, 16, 7) * 5, "next_features": torch.randn(2, 16, 7),
             "action": torch.randint(0, 2, (2, 16, 1)).float(), "reward": torch.randn(2, 16, 1) * 10,
             "terminated": (torch.rand(2, 16, 1) < 0.3).float()}
    dqn_losses(stacked, target, batch, cfg).sum().backward()
    clip_per_member(stacked.flat_parameters(), 1.0)
    for m, net in enumerate(plain):
        one = {k: v[m : m + 1] for k, v in batch.items()}
        single, single_target = StackedMLP(1, 7, 2, [8, 8], "relu"), StackedMLP(1, 7, 2, [8, 8], "relu")
        single.load_member(0, net)
        single_target.load_member(0, net)
        dqn_losses(single, single_target, one, cfg).sum().backward()
        norm = torch.nn.utils.clip_grad_norm_(single.flat_parameters(), 1.0)
        assert norm > 1.0  # the clip bites
        for a, b in zip(stacked.flat_parameters(), single.flat_parameters()):
            torch.testing.assert_close(a.grad[m], b.grad[0], rtol=1e-5, atol=1e-6)


def test_each_member_samples_only_its_own_memory():
    replay = StackedReplay(3, 5, {"x": 1}, "cpu")
    for step in range(8):  # wraps around: holds steps 3..7
        replay.add(x=torch.tensor([[100.0 + step], [200.0 + step], [300.0 + step]]))
    rows = replay.sample(200, torch.Generator().manual_seed(0))["x"].squeeze(-1)
    for m in range(3):
        assert set(rows[m].tolist()) == {100.0 * (m + 1) + s for s in range(3, 8)}


# -- a population of runs -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("population")
    cfgs = [member(root / "a", "dqn", "seed=0", "env.speed_ratio=2.0"),
            member(root / "b", "dqn", "seed=1", "env.speed_ratio=3.0", "budget.train_episodes=30"),
            member(root / "c", "dqn", "model=dqn_t", "seed=0", "env.speed_ratio=2.5")]
    results = train_population(cfgs, str(root / "state"))
    return root, cfgs, results


def test_every_member_trains_its_own_budget_and_writes_a_standalone_run(trained):
    root, cfgs, results = trained
    for name, r, episodes, model, eta in zip("abc", results, (40, 30, 40), ("dqn", "dqn", "dqn_t"), (2.0, 3.0, 2.5)):
        folder = root / name
        assert {"checkpoint.pt", "results.json", "learning_curve.png"} <= {p.name for p in folder.iterdir()}
        saved = json.loads((folder / "results.json").read_text())
        assert saved == json.loads(json.dumps(r))
        assert (r["train_episodes"], r["model"], r["speed_ratio"]) == (episodes, model, eta)
        assert r["population"]["members"] == 3 and r["train_frames"] <= r["population"]["frames"]
        policy = load_policy(str(folder / "checkpoint.pt"))
        assert policy.params == GameParams(speed_ratio=eta, timeout_reward=model == "dqn")
        ev = evaluation.evaluate(policy, ScriptedDog(policy.params), policy.params, 300, 0)
        assert ev["escape_rate"] == r["grade"]["escape_rate"]  # the checkpoint is the graded policy
        assert [e["episodes"] for e in r["learning_curve"]["eval"]] == [20, 40][: episodes // 20]
    assert not (root / "state" / STATE_FILE).exists()  # dropped once every member is graded


def test_a_rerun_of_a_finished_population_trains_nothing(trained, capsys):
    root, cfgs, results = trained
    before = (root / "a" / "results.json").read_bytes()
    again = train_population(cfgs, str(root / "state"))
    assert again == [json.loads(json.dumps(r)) for r in results]
    assert capsys.readouterr().out.count("already finished with this config") == 3
    assert (root / "a" / "results.json").read_bytes() == before


def test_a_dqn_population_learns(tmp_path):
    """Two members, 150 episodes each: both beat the untrained policy and the random sheep."""
    extra = ["budget.train_episodes=150", "model.eps_annealing_episodes=100", "budget.eval_every=0",
             "budget.eval_episodes=1000", "model.hidden=[32,32]", "model.batch_size=32"]
    cfgs = [member(tmp_path / f"m{s}", "dqn", f"seed={s}", *extra) for s in (0, 1)]
    results = train_population(cfgs, str(tmp_path / "state"))
    params = GameParams()
    random_sheep = evaluation.evaluate(make_policy("random", params, seed=0), ScriptedDog(params), params, 1000, 0)
    for r in results:
        assert r["grade"]["escape_rate"] > random_sheep["escape_rate"] + 0.1
        assert r["grade"]["escape_rate"] > r["grade"]["baselines"]["straight"]


def test_a_ddpg_population_trains_and_grades(tmp_path):
    cfgs = [member(tmp_path / f"m{eta}", "ddpg", f"env.speed_ratio={eta}", "model.actor_hidden=[16,16]",
                   "budget.train_episodes=15") for eta in (2.0, 3.5)]
    results = train_population(cfgs, str(tmp_path / "state"))
    assert [r["train_episodes"] for r in results] == [15, 15]
    assert all(0 <= r["grade"]["escape_rate"] <= 1 and r["algorithm"] == "ddpg" for r in results)
    assert load_policy(str(tmp_path / "m3.5" / "checkpoint.pt")).params.speed_ratio == 3.5


def test_a_population_stopped_after_a_checkpoint_resumes_exactly(tmp_path, monkeypatch):
    """Stopped after its third checkpoint (member b, with the smaller budget, has
    finished and been compacted out of the stacked tensors by then), resumed:
    every member's results and final weights are the unstopped population's."""
    def cfgs(root):
        return [member(root / "a", "dqn", "seed=0", "env.speed_ratio=3.0", "resume=true"),
                member(root / "b", "dqn", "seed=1", "resume=true", "budget.train_episodes=25")]

    reference = train_population(cfgs(tmp_path / "ref"), str(tmp_path / "ref" / "state"))

    class Stopped(Exception):
        pass

    saves = {"n": 0}
    original = Population._save_state

    def save_then_stop(self):
        original(self)
        saves["n"] += 1
        if saves["n"] == 3:  # after b has finished and left the stacks
            assert self.slots == [0]
            raise Stopped

    monkeypatch.setattr(Population, "_save_state", save_then_stop)
    with pytest.raises(Stopped):
        train_population(cfgs(tmp_path / "run"), str(tmp_path / "run" / "state"))
    assert (tmp_path / "run" / "state" / STATE_FILE).exists()
    monkeypatch.setattr(Population, "_save_state", original)
    resumed = train_population(cfgs(tmp_path / "run"), str(tmp_path / "run" / "state"))
    for ref, got, name in zip(reference, resumed, "ab"):
        for key in ("train_episodes", "train_frames", "updates", "grade", "learning_curve"):
            assert got[key] == ref[key], key
        a = torch.load(tmp_path / "run" / name / "checkpoint.pt", weights_only=True)["policy"]["state_dict"]
        b = torch.load(tmp_path / "ref" / name / "checkpoint.pt", weights_only=True)["policy"]["state_dict"]
        assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize(("second", "message"), [
    (["model.lr=0.01"], r"model\.lr differs between members"),
    (["model=dqn_a"], r"env\.sheep_action differs between members"),
    (["budget.eval_every=7"], r"budget\.eval_every differs"),
    (["+init=/nowhere.pt"], r"init=.*trainer=collector"),
    (["env.dog=checkpoint:/nowhere.pt"], r"env\.dog differs"),
])
def test_members_that_cannot_share_a_population_are_refused_naming_the_key(tmp_path, second, message):
    with pytest.raises(ConfigError, match=message):
        Population([member(tmp_path / "a"), member(tmp_path / "b", "dqn", *second)])


def test_a_population_refuses_a_shared_run_dir_and_another_dog(tmp_path):
    with pytest.raises(ConfigError, match="share a run_dir"):
        Population([member(tmp_path / "a"), member(tmp_path / "a", "dqn", "seed=1")])
    with pytest.raises(ConfigError, match="scripted dog"):
        Population([member(tmp_path / "a", "dqn", "env.dog=checkpoint:/nowhere.pt")])


def test_a_population_trains_on_the_gpu_where_there_is_one(tmp_path):
    if not torch.cuda.is_available():
        pytest.skip("no GPU here (benchmarks/training_speed.py --members 1000 --device cuda measures a population of 1,000 on one)")
    cfgs = [member(tmp_path / f"m{s}", "dqn", f"seed={s}", "budget.train_episodes=10") for s in range(4)]
    pop = Population(cfgs, state_dir=str(tmp_path / "state"), device="cuda")
    pop.train()
    assert all(p.episodes == 10 for p in pop.progress)
    assert np.isfinite(pop.member_policy(0)(np.zeros((1, 7), np.float32))).all()
