"""Self-play on the population trainer (``trainer: population``, the default of
``configs/selfplay.yaml``): members are whole self-play runs, both sides stacked
learners; a side that does not learn changes in nothing; the results are the
collector trainer's format."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl import evaluation
from dogsheep_marl.errors import ConfigError
from dogsheep_marl.policies import RandomSheep
from dogsheep_marl.training.checkpoint import load_policy
from dogsheep_marl.training.learner import StackedLearner
from dogsheep_marl.training.replay import StackedReplay
from dogsheep_marl.training.selfplay import SelfPlayPopulation, summary, train

torch.set_num_threads(1)
CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
# As tests/test_selfplay.py's game: at η = 5 with a dog twice the default speed the
# scripted dog catches a random sheep 80% of the time and a random dog 6%.
TINY = ["logger=none", "logger.progress_bar=false", "env.speed_ratio=5", "env.dog_speed=32",
        "model.hidden=[32,32]", "dog_model.hidden=[32,32]", "model.learning_starts=100", "dog_model.learning_starts=100",
        "budget.train_episodes=300", "budget.eval_every=150", "budget.eval_episodes=200",
        "budget.periodic_eval_episodes=50", "budget.checkpoint_every=100", "budget.resolution_error=false",
        "selfplay.pool_every=50", "selfplay.opponent_every=20",
        "model.updates_per_frame=0.1", "model.eps_annealing_episodes=300",
        "dog_model.gamma=0.9", "dog_model.eps_annealing_episodes=150"]


def config(*overrides):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name="selfplay", overrides=list(overrides))


@pytest.fixture(scope="module")
def population(tmp_path_factory):
    root = tmp_path_factory.mktemp("selfplay_population")
    pop = SelfPlayPopulation([config(f"run_dir={root / f's{s}'}", f"seed={s}", *TINY) for s in (0, 1)])
    untrained = {side: pop.learners[side].net.flat.clone() for side in ("dog", "sheep")}
    # Each member's last weights when it finishes: the loop then drops its slot from the stacks.
    pop.last, done = {}, pop._done

    def recording(m):
        s = pop.slot(m)
        pop.last[m] = {side: (pop.learners[side].net.flat[s].clone(), pop.learners[side].export(s).state_dict())
                       for side in ("dog", "sheep")}
        done(m)

    pop._done = recording
    return root, pop, untrained, pop.run()


def test_every_member_ends_with_its_least_exploitable_graded_sheep(population):
    from test_selfplay import check_least_exploitable_choice

    root, pop, _, results = population
    for m, r in enumerate(results):
        check_least_exploitable_choice(r, pop.run_dirs[m], pop.params[m], pop.cfgs[m].eval_seed)
        saved = load_policy(str(Path(pop.run_dirs[m]) / "sheep.pt")).network.state_dict()
        last = pop.last[m]["sheep"][1]
        same = all(torch.equal(saved[k], last[k]) for k in last)
        assert same == (r["sheep"]["selected"]["episodes"] == r["learning_curve"]["eval"][-1]["episodes"])


def test_both_sides_of_every_member_learn_and_each_dog_catches_more_than_a_random_dog(population):
    root, pop, untrained, results = population
    for side in ("dog", "sheep"):
        moved = (torch.stack([pop.last[m][side][0] for m in range(2)]) - untrained[side]).abs().amax(1)
        assert (moved > 0).all(), side
        assert all(n > 0 for n in pop.updates[side])
    params = pop.params[0].replace(sheep_action="continuous")
    random_dog = evaluation.evaluate(RandomSheep(params), lambda obs: torch.randint(0, 3, (len(obs),)).numpy(),
                                     params, 300, 0)["capture_rate"]
    for m in range(2):
        learned = evaluation.evaluate(RandomSheep(params), pop.greedy("dog", m), params, 300, 0)["capture_rate"]
        assert learned > random_dog + 0.3, (m, learned, random_dog)


def test_every_member_writes_the_collector_trainers_results_and_checkpoints(population):
    root, pop, _, results = population
    for s, r in zip((0, 1), results):
        folder = root / f"s{s}"
        assert {"dog.pt", "sheep.pt", "results.json", "selfplay_curve.png"} <= {p.name for p in folder.iterdir()}
        saved = json.loads((folder / "results.json").read_text())
        assert saved == json.loads(json.dumps(r))
        assert saved["kind"] == "selfplay" and saved["trainer"] == "population" and saved["seed"] == s
        assert saved["train_episodes"] == 300 and saved["population"]["members"] == 2
        assert saved["dog"]["best_response"]["method"] == "oracle"  # the dog reads only (rs, Δθ)
        assert saved["game_value"] <= saved["dog"]["best_response"]["escape_probability"] + 1e-12
        exploitability = saved["dog"]["best_response"]["escape_probability"] - saved["game_value"]
        assert saved["targets"]["dog_above_game_value"] == pytest.approx(exploitability)
        assert saved["targets"]["dog_value_target_met"] == (exploitability <= 0.01)
        assert [row["episodes"] for row in saved["learning_curve"]["eval"]] == [150, 300]
        dog = load_policy(str(folder / "dog.pt"))  # the final greedy dog, as graded
        assert evaluation.evaluate(RandomSheep(pop.params[s]), dog, pop.params[s], 200, 0)["escape_rate"] == \
            evaluation.evaluate(RandomSheep(pop.params[s]), pop.greedy("dog", s), pop.params[s], 200, 0)["escape_rate"]
        assert "self-play" in summary(r)


def test_a_side_that_does_not_learn_changes_in_nothing():
    """An update with ``rows`` leaves the other members' weights, targets and Adam state as they were."""
    c = type("C", (), {})()
    vars(c).update(algorithm="ddpg", hidden=[8, 8], actor_hidden=[8, 8], activation="relu", actor_lr=1e-2,
                   critic_lr=1e-2, batch_size=4, gamma=0.9, tau=0.1, buffer_size=50, learning_starts=4,
                   max_grad_norm=1.0, reward_scale=1.0, sigma_init=0.5, sigma_end=0.1, noise_annealing_episodes=10)
    learner = StackedLearner(c, 1, [0, 1, 2], "cpu", uneven=True)
    g = torch.Generator().manual_seed(0)
    for _ in range(6):
        obs = torch.randn(3, 7, generator=g)
        learner.store(obs, obs + 0.1, torch.rand(3, 1, generator=g), torch.randn(3, generator=g),
                      torch.zeros(3, dtype=torch.bool))
    state = lambda: [t.clone() for k in learner.nets for t in (learner.nets[k].flat, learner.targets[k].flat,  # noqa: E731
                                                              learner.optimisers[k].exp_avg)]
    before = state()
    rows = torch.tensor([True, False, True])
    for _ in range(3):
        learner.update(g, rows)
    for a, b in zip(before, state()):
        assert torch.equal(a[1], b[1])
        assert not torch.equal(a[0], b[0]) and not torch.equal(a[2], b[2])


def test_an_uneven_memory_stores_only_where_asked_and_samples_each_members_own_rows():
    replay = StackedReplay(2, 4, {"x": 1}, "cpu", uneven=True)
    for step in range(6):
        replay.add(mask=torch.tensor([True, step % 2 == 0]), x=torch.tensor([[100.0 + step], [200.0 + step]]))
    assert replay.size.tolist() == [4, 3] and replay.holds(4).tolist() == [True, False]
    rows = replay.sample(300, torch.Generator().manual_seed(0))["x"].squeeze(-1)
    assert set(rows[0].tolist()) == {102.0, 103.0, 104.0, 105.0}
    assert set(rows[1].tolist()) == {200.0, 202.0, 204.0}


def test_a_population_stopped_after_a_member_left_the_stacks_resumes_exactly(tmp_path, monkeypatch):
    """Member b (the smaller budget) finishes, is compacted out of every stacked tensor (the
    run loop's rule, the sheep's as self-play's), the state is saved, the run stops; resumed,
    every member ends with the unstopped population's counters, curves, roles and final
    policies of both sides."""
    extra = ["budget.eval_every=0", "selfplay.sheep_selection=last", "selfplay.dog_selection=last", "budget.checkpoint_every=10", "resume=true",
             "selfplay.pool_every=10", "selfplay.pool_probability=0.5", "selfplay.opponent_every=5"]

    def population_in(root):
        return SelfPlayPopulation([config(f"run_dir={root / 'a'}", "seed=0", *TINY, *extra, "budget.train_episodes=80"),
                                   config(f"run_dir={root / 'b'}", "seed=1", *TINY, *extra, "budget.train_episodes=40")])

    reference = population_in(tmp_path / "ref")
    reference.train()

    class Stopped(Exception):
        pass

    original = SelfPlayPopulation._save_state

    def save_then_stop(self):
        original(self)
        if self.slots == [0]:  # b has finished and left the stacks
            raise Stopped

    monkeypatch.setattr(SelfPlayPopulation, "_save_state", save_then_stop)
    with pytest.raises(Stopped):
        population_in(tmp_path / "run").train()
    monkeypatch.setattr(SelfPlayPopulation, "_save_state", original)
    resumed = population_in(tmp_path / "run")
    assert resumed.slots == [0] and 1 in resumed.final
    resumed.train()
    for m in range(2):
        for key in ("episodes", "frames", "escapes", "history"):
            assert getattr(resumed.progress[m], key) == getattr(reference.progress[m], key), (m, key)
        for side in ("dog", "sheep"):
            assert resumed.updates[side][m] == reference.updates[side][m] > 0
            assert resumed.trained[side][m] == reference.trained[side][m]
            got, want = resumed.final[m][side]["state_dict"], reference.final[m][side]["state_dict"]
            assert all(torch.equal(got[k], want[k]) for k in want), (m, side)


@pytest.mark.parametrize(("second", "message"), [
    (["dog_model.lr=0.01"], r"dog_model\.lr differs between members"),
    (["selfplay.schedule=alternating"], r"selfplay\.schedule differs"),
    (["selfplay.sheep_init=/nowhere.pt"], r"selfplay\.sheep_init.*trainer=collector"),
])
def test_members_that_cannot_share_a_population_are_refused_naming_the_key(tmp_path, second, message):
    with pytest.raises(ConfigError, match=message):
        SelfPlayPopulation([config(f"run_dir={tmp_path / 'a'}", *TINY),
                            config(f"run_dir={tmp_path / 'b'}", *TINY, *second)])


def test_the_default_trainer_is_the_population_and_the_collector_one_is_a_key_away(tmp_path, monkeypatch):
    from dogsheep_marl.training import selfplay

    ran = []
    monkeypatch.setattr(selfplay.SelfPlayPopulation, "run", lambda self: ran.append("population") or [{}])
    monkeypatch.setattr(selfplay.SelfPlayRun, "run", lambda self: ran.append("collector") or {})
    train(config(f"run_dir={tmp_path / 'a'}", *TINY))
    train(config(f"run_dir={tmp_path / 'b'}", *TINY, "trainer=collector"))
    assert ran == ["population", "collector"]


# -- the shipped learned dogs (results/selfplay/dogs, python -m dogsheep_marl.report.ship) ----------
# results/selfplay/dogs: train/reproduce.py selfplay's; results/selfplay_3000/dogs: the 3,000-episode runs before it.
RESULTS = Path(__file__).resolve().parents[1] / "results"
SHIPPED_DOGS = [p for folder in ("selfplay", "selfplay_3000") for p in sorted((RESULTS / folder / "dogs").glob("*.pt"))]
FIRST_OF_EACH = {p for folder in ("selfplay", "selfplay_3000") for p in sorted((RESULTS / folder / "dogs").glob("*.pt"))[:1]}


@pytest.mark.skipif(not SHIPPED_DOGS, reason="no shipped dogs in results/selfplay/dogs/")
@pytest.mark.parametrize("path", SHIPPED_DOGS, ids=[f"{p.parents[1].name}/{p.name}" for p in SHIPPED_DOGS])
def test_the_shipped_dogs_load_and_concede_what_they_were_reported_to(path):
    """CI checks the first of each folder; DOGSHEEP_ALL_SHIPPED=1 checks every one."""
    import os

    from dogsheep_marl import grading

    if path not in FIRST_OF_EACH and os.environ.get("DOGSHEEP_ALL_SHIPPED") != "1":
        pytest.skip("DOGSHEEP_ALL_SHIPPED=1 checks every shipped dog")
    dog = load_policy(str(path))
    trained = torch.load(path, weights_only=True)["trained"]
    assert dog.agent == "dog" and path.stat().st_size < 100_000
    graded = grading.grade_dog(dog, dog.params, trained["eval_episodes"], trained["eval_seed"])
    # Within 10 episodes in 10,000: a learned dog's float arithmetic differs a little between
    # library builds (numpy 2.4, torch's CPU kernels), and a near-tie capture can go either way.
    assert graded["against_named_sheep"] == pytest.approx(trained["against_named_sheep"], abs=1e-3)
    assert graded["best_response"]["escape_probability"] == pytest.approx(trained["best_response_escape_probability"],
                                                                          abs=1e-12)


def test_a_past_opponent_the_pool_drops_leaves_its_seat_and_the_opponents_are_drawn_again(tmp_path):
    """With a pool of one snapshot taken every 2 episodes and opponents drawn every 3, a seated past
    opponent is dropped from the pool before the next draw; its seat is drawn again at once
    (it used to stay, and the next change of roles looked it up in the pool: a KeyError)."""
    extra = ["budget.eval_every=0", "selfplay.sheep_selection=last", "selfplay.dog_selection=last", "budget.train_episodes=24", "selfplay.pool_size=1",
             "selfplay.pool_every=2", "selfplay.pool_probability=1.0", "selfplay.opponent_every=3"]
    pop = SelfPlayPopulation([config(f"run_dir={tmp_path / f's{s}'}", f"seed={s}", *TINY, *extra) for s in (0, 1)])
    seated, changed = [], pop._roles_changed

    def checked():
        for side in ("dog", "sheep"):
            for m in pop.slots:
                if pop.roles[side][m] == "past":
                    seated.append(pop.opponents[side][m] in dict(pop.pools[side][m]))
        changed()

    pop._roles_changed = checked
    pop.train()
    assert len(seated) > 10 and all(seated)  # past opponents sat, every one of them still in its pool
    assert [p.episodes for p in pop.progress] == [24, 24]
