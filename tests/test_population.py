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
from dogsheep_marl.training.run_base import validation_seed
from dogsheep_marl.training.networks import StackedMLP
from dogsheep_marl.training.population import STATE_FILE, Population, train_population
from dogsheep_marl.training.replay import NStepWindow, StackedReplay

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


def test_each_member_samples_only_its_own_memory():
    replay = StackedReplay(3, 5, {"x": 1}, "cpu")
    for step in range(8):  # wraps around: holds steps 3..7
        replay.add(x=torch.tensor([[100.0 + step], [200.0 + step], [300.0 + step]]))
    rows = replay.sample(200, torch.Generator().manual_seed(0))["x"].squeeze(-1)
    for m in range(3):
        assert set(rows[m].tolist()) == {100.0 * (m + 1) + s for s in range(3, 8)}


def _n_step_reference(steps, n, gamma):
    """Every n-step transition of one slot's steps (brute force): ``steps`` is a list of
    ``(obs, reward, next_obs, terminated, ended)``; a game still running at the end
    completes only the windows of ``n`` whole steps."""
    games, game = [], []
    for step in steps:
        game.append(step)
        if step[4]:
            games.append((game, True))
            game = []
    games.append((game, False))
    out = []
    for game, over in games:
        for j in range(len(game)):
            k = min(n, len(game) - j)
            if k < n and not over:
                continue  # pending: the window is not complete yet
            last = game[j + k - 1]
            out.append((game[j][0], sum(gamma ** i * game[j + i][1] for i in range(k)), last[2],
                        float(last[3] and j + k == len(game)), gamma ** k))
    return sorted(out)


@pytest.mark.parametrize(("n", "seed"), [(1, 0), (2, 1), (3, 2), (5, 3)])
def test_the_n_step_window_completes_every_step_once(n, seed):
    """Each step of a game starts exactly one transition: ``n`` steps of discounted
    reward and the observation ``n`` steps on, or, where the game ends sooner (an
    escape or a capture: terminated; the time-out: not), the steps left and the game's
    last observation (Sutton & Barto §7.1; TorchRL's ``MultiStep``)."""
    g = torch.Generator().manual_seed(seed)
    S, T, gamma = 3, 40, 0.9
    window = NStepWindow(S, n, gamma, 1, 1, "cpu")
    got, steps = [[] for _ in range(S)], [[] for _ in range(S)]
    for t in range(T):
        obs = torch.tensor([[1000.0 * s + t] for s in range(S)])
        nxt = obs + 0.5
        reward = torch.randn(S, generator=g)
        ended = torch.rand(S, generator=g) < 0.2
        terminated = ended & (torch.rand(S, generator=g) < 0.5)
        for s in range(S):
            steps[s].append((obs[s, 0].item(), reward[s].item(), nxt[s, 0].item(), bool(terminated[s]), bool(ended[s])))
        for mask, f in window.push(obs, torch.zeros(S), reward, nxt, terminated, ended):
            for s in mask.nonzero().squeeze(-1).tolist():
                got[s].append(tuple(f[k][s, 0].item() for k in
                                    ("observation", "reward", "next_observation", "terminated", "discount")))
    for s in range(S):
        want = _n_step_reference(steps[s], n, gamma)
        assert [w[0] for w in want] == sorted(row[0] for row in got[s])  # one transition per step, no other
        np.testing.assert_allclose(np.array(sorted(got[s])), np.array(want), rtol=1e-5, atol=1e-5)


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


def test_a_member_is_graded_as_it_finishes_while_the_others_train_on(trained):
    """The members finish at different frames (their budgets and speed ratios differ). The
    first to finish is graded before the last finishes: its results.json is older than the
    last one's checkpoint (written as that member finishes), and its population fields are
    the loop's when it finished, so a sweep reports each run as it ends."""
    root, _, results = trained
    order = sorted(range(3), key=lambda i: results[i]["population"]["frames"])
    first, last = ("abc"[order[0]], "abc"[order[-1]])
    assert results[order[0]]["population"]["frames"] < results[order[-1]]["population"]["frames"]
    assert (root / first / "results.json").stat().st_mtime_ns < (root / last / "checkpoint.pt").stat().st_mtime_ns


def test_a_rerun_of_a_finished_population_trains_nothing(trained, capsys):
    root, cfgs, results = trained
    before = (root / "a" / "results.json").read_bytes()
    again = train_population(cfgs, str(root / "state"))
    assert again == [json.loads(json.dumps(r)) for r in results]
    assert capsys.readouterr().out.count("already finished with this config") == 3
    assert (root / "a" / "results.json").read_bytes() == before


@pytest.mark.parametrize(("training", "grade", "regrades", "outcome", "line"), [
    (True, True, True, "kept", "already finished with this config and code"),
    (False, True, True, "trained", "finished, but by other training code; training it again"),
    (True, False, True, "regraded", "graded by other grading code; grading its checkpoint again"),
    (True, False, False, "trained", "graded by other grading code; training it again"),  # self-play: no regrade
])
def test_a_finished_run_is_kept_only_if_made_by_this_code(tmp_path, capsys, training, grade, regrades, outcome, line):
    """A results.json of the same config is kept only if its training code is this one (else the
    run trains again) and its grading code too (else its checkpoint is graded again, or, for a
    trainer that cannot regrade, it trains again); each case says so in a line."""
    from omegaconf import OmegaConf

    from dogsheep_marl.provenance import code_hash
    from dogsheep_marl.training.config import resolve_config
    from dogsheep_marl.training.population import finished_member

    cfg = resolve_config(member(tmp_path / "run", "dqn"))[0]
    hashes = {"training": code_hash("training") if training else "0" * 64, "grade": code_hash("grade") if grade else "0" * 64}
    saved = {"config": OmegaConf.to_container(cfg), "provenance": {"code_hash": hashes}}
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "results.json").write_text(json.dumps(saved))
    regrade = (lambda c, done: {**done, "regraded": True}) if regrades else None
    got = finished_member(cfg, regrade)
    assert {"kept": got == saved, "trained": got is None, "regraded": got is not None and got.get("regraded")}[outcome]
    assert line in capsys.readouterr().out


def test_a_finished_self_play_run_is_kept_only_if_made_by_this_self_play_code(tmp_path, capsys):
    """Self-play's finished runs are checked against the ``selfplay`` code group (the training
    group and the self-play modules): a results.json whose training hash matches but whose
    self-play hash does not is trained again."""
    from omegaconf import OmegaConf

    from dogsheep_marl.provenance import CODE_GROUPS, code_hash
    from dogsheep_marl.training.config import resolve_config
    from dogsheep_marl.training.population import finished_member

    assert set(CODE_GROUPS["training"]) < set(CODE_GROUPS["selfplay"])
    assert "training/selfplay_roles.py" in CODE_GROUPS["selfplay"]
    cfg = resolve_config(member(tmp_path / "run", "dqn"))[0]
    (tmp_path / "run").mkdir()
    for selfplay, outcome in (("0" * 64, None), (code_hash("selfplay"), "kept")):
        hashes = {"training": code_hash("training"), "grade": code_hash("grade"), "selfplay": selfplay}
        saved = {"config": OmegaConf.to_container(cfg), "provenance": {"code_hash": hashes}}
        (tmp_path / "run" / "results.json").write_text(json.dumps(saved))
        got = finished_member(cfg, trained_by="selfplay")
        assert (got == saved) if outcome == "kept" else got is None
    assert "finished, but by other training code; training it again" in capsys.readouterr().out


def test_a_dqn_population_learns(tmp_path):
    """Two members, 150 episodes each: both beat the untrained policy and the random sheep."""
    extra = ["budget.train_episodes=150", "model.eps_annealing_episodes=100", "budget.eval_every=0", "budget.select_best=false",
             "budget.eval_episodes=1000", "model.hidden=[32,32]", "model.batch_size=32"]
    cfgs = [member(tmp_path / f"m{s}", "dqn", f"seed={s}", *extra) for s in (0, 1)]
    results = train_population(cfgs, str(tmp_path / "state"))
    params = GameParams()
    random_sheep = evaluation.evaluate(make_policy("random", params, seed=0), ScriptedDog(params), params, 1000, 0)
    for r in results:
        # the training games' outcomes are counted (ε anneals to 0.01 by episode 100)
        assert r["train_escape_rate"] > random_sheep["escape_rate"] - 0.1
        assert r["grade"]["escape_rate"] > random_sheep["escape_rate"] + 0.1
        assert r["grade"]["escape_rate"] > r["grade"]["baselines"]["straight"]


def test_a_dueling_dqn_population_learns_and_its_checkpoint_is_a_dueling_network(tmp_path):
    """DQN with the dueling Q-network (``model.dueling``) on the paper's two actions: it
    beats the straight-running sheep, its checkpoint rebuilds the value-and-advantage
    network, and that network plays the member's graded result."""
    extra = ["budget.train_episodes=150", "model.eps_annealing_episodes=100", "budget.eval_every=0", "budget.select_best=false",
             "budget.eval_episodes=1000", "model.hidden=[32,32]", "model.batch_size=32", "model.dueling=true"]
    (r,) = train_population([member(tmp_path / "m", "dqn", *extra)], str(tmp_path / "state"))
    assert r["grade"]["escape_rate"] > r["grade"]["baselines"]["straight"]
    policy = load_policy(str(tmp_path / "m" / "checkpoint.pt"))
    assert policy.architecture["dueling"] is True
    assert isinstance(policy.network[-1], models.DuelingHead) and policy.network[0][-1].out_features == 3
    again = evaluation.evaluate(policy, ScriptedDog(policy.params), policy.params, 1000, 0)
    assert again["escape_rate"] == r["grade"]["escape_rate"]


def test_the_dueling_aggregation_keeps_the_greedy_action_and_centres_the_advantages():
    """Q = V + A − mean A (Wang et al. 2016, eq. 9): the mean Q is V, argmax Q is argmax A."""
    x = torch.randn(50, 1 + 9, generator=torch.Generator().manual_seed(0))
    q = models.dueling_q(x)
    torch.testing.assert_close(q.mean(-1), x[:, 0])
    assert torch.equal(q.argmax(-1), x[:, 1:].argmax(-1))


def test_an_n_step_ddpg_population_learns(tmp_path):
    """DDPG with 3-step returns, two members of 100 episodes: both beat the straight-running sheep
    by 5 points (measured: 0.80 and 0.79 against its 0.66). An actor that never learns runs nearly
    straight (0.67 for both seeds): the margin is what tells learning apart."""
    extra = ["budget.train_episodes=100", "budget.eval_every=0", "budget.select_best=false", "budget.eval_episodes=1000",
             "model.hidden=[32,32]", "model.actor_hidden=[32,32]", "model.batch_size=32", "model.n_step=3"]
    results = train_population([member(tmp_path / f"m{s}", "ddpg", f"seed={s}", *extra) for s in (0, 1)],
                               str(tmp_path / "state"))
    for r in results:
        assert r["grade"]["escape_rate"] > r["grade"]["baselines"]["straight"] + 0.05


def test_a_ddpg_population_trains_and_grades(tmp_path):
    # Two games whose continuous oracle tables the session solves anyway (η = 4: tests/test_evaluation.py's CLI)
    cfgs = [member(tmp_path / f"m{eta}", "ddpg", f"env.speed_ratio={eta}", "model.actor_hidden=[16,16]",
                   "budget.train_episodes=15") for eta in (2.0, 4.0)]
    results = train_population(cfgs, str(tmp_path / "state"))
    # The loop flushes denormal floats; the process gets them back afterwards.
    assert np.float64(5e-324) * 2 > 0 and torch.tensor(1e-40) * 2 > 0
    assert [r["train_episodes"] for r in results] == [15, 15]
    assert all(0 <= r["grade"]["escape_rate"] <= 1 and r["algorithm"] == "ddpg" for r in results)
    assert load_policy(str(tmp_path / "m4.0" / "checkpoint.pt")).params.speed_ratio == 4.0


def test_select_best_keeps_the_best_validation_policy(tmp_path):
    """With ``budget.select_best`` the final policy (checkpoint and grade) is the one
    of the best periodic evaluation, and those evaluations' starts are not the grade's."""
    cfg = member(tmp_path / "a", "dqn", "budget.select_best=true", "budget.eval_every=10", "env.speed_ratio=3.0")
    (r,) = train_population([cfg], str(tmp_path / "state"))
    curve = r["learning_curve"]["eval"]
    eligible = [e for e in curve if e["truncation_rate"] <= 0.01] or curve  # budget.select_max_truncation
    best = max(e["escape_rate"] for e in eligible)
    chosen = next(e for e in eligible if e["escape_rate"] == best)
    assert r["selected"] == {"episodes": chosen["episodes"], "validation_escape_rate": best,
                             "validation_truncation_rate": chosen["truncation_rate"], "validation_episodes": 50}
    policy = load_policy(str(tmp_path / "a" / "checkpoint.pt"))
    params = policy.params
    again = evaluation.evaluate(policy, ScriptedDog(params), params, 50, validation_seed(0))
    assert again["escape_rate"] == best
    assert not np.allclose(evaluation.start_states(50, params, validation_seed(0))[0],
                           evaluation.start_states(50, params, 0)[0])
    graded = evaluation.evaluate(policy, ScriptedDog(params), params, 300, 0)
    assert graded["escape_rate"] == r["grade"]["escape_rate"]


@pytest.mark.parametrize(("select_best", "n_step"), [(False, 1), (True, 1), (False, 3)])
def test_a_population_stopped_after_a_checkpoint_resumes_exactly(tmp_path, monkeypatch, select_best, n_step):
    """Stopped after its third checkpoint (member b, with the smaller budget, has
    finished and been compacted out of the stacked tensors by then), resumed:
    every member's results and final weights are the unstopped population's
    (with ``budget.select_best``, the best policies so far are in the saved state;
    with n-step returns, the games' pending steps)."""
    def cfgs(root):
        extra = ["budget.select_best=true", "budget.eval_every=5"] if select_best else ["budget.select_best=false"]
        extra.append(f"model.n_step={n_step}")
        return [member(root / "a", "dqn", "seed=0", "env.speed_ratio=3.0", "resume=true", *extra),
                member(root / "b", "dqn", "seed=1", "resume=true", "budget.train_episodes=25", *extra)]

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
        for key in ("train_episodes", "train_frames", "updates", "grade", "learning_curve", "selected"):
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
