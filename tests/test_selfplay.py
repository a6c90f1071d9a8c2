"""Self-play (dogsheep_marl.training.selfplay): both sides learn, freezing, pools, checkpoints, configs.

Runs are tiny (at most two hundred short episodes) so the file stays well under a minute
on two shared cores; they show the machinery works, not the documented results.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl import evaluation, grading
from dogsheep_marl.policies import RandomSheep, ScriptedDog
from dogsheep_marl.training import CheckpointError, LearnedDog, TrainingRun, evaluate_checkpoint, load_policy
from dogsheep_marl.training.checkpoint import read_checkpoint, start_from_checkpoint
from dogsheep_marl.grading import reads_relative_state_only
from dogsheep_marl.training.run_base import validation_seed
from dogsheep_marl.training.selfplay import SelfPlayRun, SheepSelection, summary
from dogsheep_marl.training.selfplay_roles import DogSelection
from dogsheep_marl.training.selfplay_config import resolve_selfplay_config

torch.set_num_threads(1)
CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
QUIET = ["logger=none", "logger.progress_bar=false"]
# At speed ratio 5 the scripted dog catches a random sheep 80% of the time and a
# random dog 6%: chasing is worth learning. A dog twice the default speed halves
# the episodes and gives the oracle's DP a quarter of the layers.
GAME = ["env=batched", "env.num_envs=10", "env.speed_ratio=5", "env.dog_speed=32"]
SMALL = ["model.hidden=[32,32]", "dog_model.hidden=[32,32]", "model.learning_starts=100", "dog_model.learning_starts=100"]
TINY = [
    *QUIET, *GAME, *SMALL,
    "budget.train_episodes=200", "budget.eval_every=100", "budget.eval_episodes=100", "budget.periodic_eval_episodes=50",
    "budget.resolution_error=false", "budget.checkpoint_every=100", "selfplay.pool_every=50", "selfplay.opponent_every=20", "selfplay.pool_probability=0.2",
    # Only captures tell the dog's actions apart, and a sheep whose ε is annealed over 40
    # episodes escapes nearly every training game (97% for seed 1, whose dog then caught
    # 0.03): the sheep explores for the whole run so that the dog meets captures to learn
    # from. Measured over seeds 0..4 (tmp script, 300 random-sheep games at eval seed 0):
    # the learned dog catches 0.74 / 0.80 / 0.81 / 0.80 / 0.74, a random dog 0.063 and
    # the untrained (frozen) dog networks 0.03 to 0.17.
    "model.updates_per_frame=0.1", "model.eps_annealing_episodes=200",
    "dog_model.updates_per_frame=1.0", "dog_model.gamma=0.9", "dog_model.eps_annealing_episodes=100",
]


def config(primary: str, overrides=()):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name=primary, overrides=list(overrides))


def network_weights(learner) -> torch.Tensor:
    return learner.net.flat.clone()


def changed(before, learner) -> bool:
    return not torch.equal(before, learner.net.flat)


class RandomDog:
    """A dog drawing stay, +1 or −1 uniformly every step."""

    def __init__(self):
        self.rng = np.random.default_rng(0)

    def seed(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs):
        return self.rng.integers(0, 3, len(obs))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("selfplay")
    run = SelfPlayRun(config("selfplay", [f"run_dir={run_dir}", *TINY]))
    before = {side: network_weights(run.learners[side]) for side in ("dog", "sheep")}
    results = run.run()
    return run, before, results


# -- learning ---------------------------------------------------------------------------------
def test_both_sides_learn_and_the_dog_catches_a_random_sheep_more_than_a_random_dog(tiny_run):
    run, before, _ = tiny_run
    for side in ("dog", "sheep"):
        assert changed(before[side], run.learners[side]), f"the {side}'s parameters did not change"
        assert run.learners[side].updates > 0
    params = run.params.replace(sheep_action="continuous")
    learned = evaluation.evaluate(RandomSheep(params), run.greedy("dog"), params, 300, 0)["capture_rate"]
    random_dog = evaluation.evaluate(RandomSheep(params), RandomDog(), params, 300, 0)["capture_rate"]
    assert learned > random_dog + 0.4, (learned, random_dog)  # measured: at least 0.67 above (TINY's comment)


def test_results_json_grades_both_sides_beside_the_scripted_dog(tiny_run):
    run, _, results = tiny_run
    saved = json.loads((Path(run.run_dir) / "results.json").read_text())
    assert saved["train_episodes"] == 200 and saved["schedule"] == "simultaneous"
    for who in ("dog", "reference_dog"):
        graded = saved[who]
        assert sorted(graded["against_named_sheep"]) == ["away", "kinematic", "random", "straight", "tangent"]
        assert graded["best_response"]["method"] == "oracle"  # the dog reads only (rs, Δθ)
        assert 0.0 <= graded["best_response"]["escape_probability"] <= 1.0
    sheep = saved["sheep"]["grade"]  # the one grade, against the scripted dog
    assert sheep["fraction_of_oracle"] == pytest.approx(sheep["escape_rate"] / sheep["oracle_escape_rate"])
    assert saved["targets"]["sheep_fraction_of_oracle"] == sheep["fraction_of_oracle"]
    # The game's value is the floor: the min-max dog concedes no more than the scripted one, nor than the learned one.
    assert 0 < saved["game_value"] <= saved["reference_dog"]["best_response"]["escape_probability"] + 1e-12
    assert saved["game_value"] <= saved["dog"]["best_response"]["escape_probability"] + 1e-12
    assert saved["targets"]["dog_extra_escapes"] == pytest.approx(
        saved["dog"]["best_response"]["escape_probability"] - saved["reference_dog"]["best_response"]["escape_probability"])
    # Graded after the batch that crosses each multiple of eval_every (10 games finish episodes at once).
    first, last = (row["episodes"] for row in saved["learning_curve"]["eval"])
    assert 100 <= first < 110 and last == 200
    assert (Path(run.run_dir) / "selfplay_curve.png").stat().st_size > 1000
    assert "self-play" in summary(results)


def test_both_exploitabilities_and_their_sum_are_in_results_json_and_in_every_grading(tiny_run):
    run, _, results = tiny_run
    saved = json.loads((Path(run.run_dir) / "results.json").read_text())
    value, e = saved["game_value"], saved["exploitability"]
    assert e["dog"] == pytest.approx(100 * (saved["dog"]["best_response"]["escape_probability"] - value))
    assert e["sheep"] == pytest.approx(100 * (value - saved["sheep"]["worst_case"]["escape_rate"]))
    assert e["sheep_episodes"] == saved["sheep"]["grade"]["episodes"]  # on the final grade's starts
    assert e["nash_conv"] == pytest.approx(e["dog"] + e["sheep"]) and e["negative_beyond_error"] == []
    rows = saved["learning_curve"]["eval"]
    assert [r["frames"] for r in rows] == sorted(r["frames"] for r in rows) and rows[-1]["frames"] == saved["train_frames"]
    for r in rows:  # on the validation starts
        assert r["dog_exploitability"] == pytest.approx(100 * (r["dog_best_response"] - value))
        assert r["sheep_exploitability"] == pytest.approx(100 * (value - r["sheep_worst_case"]))
        assert r["nash_conv"] == pytest.approx(r["dog_exploitability"] + r["sheep_exploitability"])
        low, high = r["sheep_exploitability_ci"]
        assert low <= r["sheep_exploitability"] <= high
    assert summary(results).splitlines()[-1].strip().startswith(f"NashConv {e['nash_conv']:+.2f} escape points")


def check_least_exploitable_choice(results: dict, run_dir: str, params, eval_seed: int) -> None:
    """The run ended with the graded sheep that kept most against its best dog on the
    validation starts (its checkpoint re-plays that number exactly, and it is the sheep
    the final grade graded), and with the graded dog whose exact best response escaped
    least (its checkpoint's best response is that number, and so is its final grade)."""
    rows = results["learning_curve"]["eval"]
    worst = [row["sheep_worst_case"] for row in rows]
    chosen = results["sheep"]["selected"]
    assert results["sheep"]["selection"] == "least_exploitable" and len(worst) >= 2
    assert all(0.0 <= w <= 1.0 for w in worst)
    assert chosen["validation_worst_case"] == max(worst)
    assert chosen["episodes"] == rows[worst.index(max(worst))]["episodes"]
    sheep = load_policy(str(Path(run_dir) / "sheep.pt"))
    again = grading.worst_case(sheep, params, chosen["validation_episodes"], validation_seed(eval_seed))
    assert again["escape_rate"] == chosen["validation_worst_case"]
    graded = results["sheep"]["grade"]
    n = graded["episodes"]
    assert evaluation.evaluate(sheep, ScriptedDog(params), params, n, eval_seed)["escape_rate"] == graded["escape_rate"]
    final = results["sheep"]["worst_case"]  # on the final grade's starts
    assert final["episodes"] == n and final["escape_rate"] <= graded["escape_rate"] + 0.05
    # The dog: the graded one whose exact best response (the DP over the spawn) escaped least.
    conceded = [row["dog_best_response"] for row in rows]
    chosen = results["dog"]["selected"]
    assert results["dog"]["selection"] == "least_exploitable" and None not in conceded
    assert chosen == {"episodes": rows[conceded.index(min(conceded))]["episodes"], "best_response": min(conceded)}
    dog = load_policy(str(Path(run_dir) / "dog.pt"))
    again = grading.best_response(dog, params, 10, eval_seed)["escape_probability"]
    assert again == pytest.approx(chosen["best_response"], abs=1e-9)
    assert results["dog"]["best_response"]["escape_probability"] == pytest.approx(chosen["best_response"], abs=1e-9)


def test_the_sheep_selection_keeps_the_first_best_worst_case_and_a_copy_of_its_weights():
    selection = SheepSelection("least_exploitable", 50, 0)
    weights = torch.zeros(3)
    for episodes, worst in ((100, 0.2), (200, 0.5), (300, 0.5), (400, 0.3)):
        weights += 1
        selection.offer({"episodes": episodes, "sheep_worst_case": worst},
                        {"architecture": {"kind": "x"}, "state_dict": {"w": weights}})
    assert selection.selected() == {"episodes": 200, "validation_worst_case": 0.5, "validation_episodes": 50}
    assert torch.equal(selection.final({"state_dict": {"w": weights}})["state_dict"]["w"], torch.full((3,), 2.0))
    last = SheepSelection("last", 50, 0)
    last.offer({"episodes": 100, "sheep_worst_case": 0.9}, {"architecture": {}, "state_dict": {"w": weights}})
    assert last.selected() is None and last.final({"state_dict": {"w": 7}}) == {"state_dict": {"w": 7}}


def test_the_dog_selection_keeps_the_first_dog_whose_best_response_escapes_least():
    selection = DogSelection("least_exploitable")
    weights = torch.zeros(3)
    for episodes, conceded in ((100, 0.7), (200, None), (300, 0.4), (400, 0.4), (500, 0.6)):
        weights += 1
        selection.offer({"episodes": episodes, "dog_best_response": conceded},
                        {"architecture": {"kind": "x"}, "state_dict": {"w": weights}})
    assert selection.selected() == {"episodes": 300, "best_response": 0.4}
    assert torch.equal(selection.final({"state_dict": {"w": weights}})["state_dict"]["w"], torch.full((3,), 3.0))
    last = DogSelection("last")
    last.offer({"episodes": 100, "dog_best_response": 0.1}, {"architecture": {}, "state_dict": {"w": weights}})
    assert last.selected() is None and last.final({"state_dict": {"w": 7}}) == {"state_dict": {"w": 7}}


def test_the_run_ends_with_its_least_exploitable_graded_sheep_and_dog(tiny_run):
    run, _, results = tiny_run
    check_least_exploitable_choice(results, run.run_dir, run.params, run.cfg.eval_seed)


def test_the_relative_dog_reads_only_rs_and_dtheta(tiny_run):
    run, _, _ = tiny_run
    dog = run.greedy("dog")
    assert reads_relative_state_only(dog)
    obs = np.random.default_rng(1).random((64, 7)).astype(np.float32)
    other_times = obs.copy()
    other_times[:, 4:] = np.random.default_rng(2).random((64, 3))
    np.testing.assert_array_equal(dog(obs), dog(other_times))


# -- freezing ---------------------------------------------------------------------------------
def learner_state(learner) -> dict:
    """Everything of a learner that learning changes: networks, targets, Adam's moments and
    step counts, the replay memory, the update count."""
    return copy.deepcopy(learner.state_dict())


def same(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


def test_alternating_phases_really_freeze_the_frozen_side(tmp_path, monkeypatch):
    records = []
    draw = SelfPlayRun._draw_roles

    def recording_draw(self):
        draw(self)
        records.append((self.progress.episodes, dict(self.roles),
                        {side: learner_state(self.learners[side]) for side in ("dog", "sheep")}))

    monkeypatch.setattr(SelfPlayRun, "_draw_roles", recording_draw)
    cfg = config("selfplay", [f"run_dir={tmp_path}", *QUIET, *GAME, *SMALL, "selfplay.schedule=alternating",
                              "selfplay.phase_episodes=20", "selfplay.first=sheep", "selfplay.pool_every=10",
                              "selfplay.opponent_every=5", "selfplay.pool_probability=0.5", "budget.train_episodes=40",
                              "budget.eval_every=0", "budget.checkpoint_every=0", "selfplay.sheep_selection=last", "selfplay.dog_selection=last",
                              "model.learning_starts=20", "dog_model.learning_starts=20"])
    run = SelfPlayRun(cfg)
    run.train()
    records.append((run.progress.episodes, dict(run.roles), {s: learner_state(run.learners[s]) for s in ("dog", "sheep")}))
    learned = {"dog": False, "sheep": False}
    for (start, roles, state), (_, _, next_state) in zip(records, records[1:]):
        learner = "sheep" if (start // 20) % 2 == 0 else "dog"
        assert roles[learner] == "learn" and roles["dog" if learner == "sheep" else "sheep"] in ("frozen", "past")
        frozen = "dog" if learner == "sheep" else "sheep"
        assert same(state[frozen], next_state[frozen]), f"the frozen {frozen} changed after episode {start}"
        learned[learner] |= not same(state[learner], next_state[learner])
    assert learned == {"dog": True, "sheep": True}
    assert any(roles[side] == "past" for _, roles, _ in records for side in roles)  # the pool was used


# -- checkpoints ------------------------------------------------------------------------------
def training_config(run_dir, *extra):
    """A tiny scripted-dog training in the tiny self-play's game."""
    return config("dqn", [f"run_dir={run_dir}", *QUIET, *GAME, "env.dog_action=discrete", "model.hidden=[32,32]",
                          "budget.train_episodes=10", "budget.eval_every=0", "budget.select_best=false",
                          "budget.checkpoint_every=0", "budget.eval_episodes=50", "model.learning_starts=50", "model.updates_per_frame=0.2", *extra])


def test_the_dog_checkpoint_is_the_dog_of_the_scripted_dog_training_and_of_the_evaluation(tiny_run, tmp_path):
    run, _, _ = tiny_run
    path = str(Path(run.run_dir) / "dog.pt")
    dog = load_policy(path)
    assert isinstance(dog, LearnedDog) and dog.params == run.params
    obs = np.random.default_rng(0).random((32, 7)).astype(np.float32)
    np.testing.assert_array_equal(dog(obs), run.greedy("dog")(obs))
    evaluation.evaluate(RandomSheep(run.params), dog, run.params, 20, 0)
    trained = TrainingRun(training_config(tmp_path, f"env.dog=checkpoint:{path}"))
    np.testing.assert_array_equal(trained.dog_policy(obs), dog(obs))
    assert trained.run()["dog"] == f"checkpoint:{path}"


def test_the_sheep_checkpoint_starts_the_scripted_dog_training_and_is_evaluated(tiny_run, tmp_path):
    run, _, _ = tiny_run
    path = str(Path(run.run_dir) / "sheep.pt")
    assert evaluate_checkpoint(path, 50)["episodes"] == 50
    trained = TrainingRun(training_config(tmp_path, f"+init={path}"))
    saved = read_checkpoint(path)["policy"]["state_dict"]
    for name, value in trained.learner.export(0).state_dict().items():
        assert torch.equal(value, saved[name])
    with pytest.raises(CheckpointError, match="holds a dog learner"):
        start_from_checkpoint(trained.learner, "sheep", str(Path(run.run_dir) / "dog.pt"), trained.params)


def test_selfplay_starts_either_side_from_a_checkpoint(tiny_run, tmp_path):
    run, _, _ = tiny_run
    paths = {side: str(Path(run.run_dir) / f"{side}.pt") for side in ("dog", "sheep")}
    again = SelfPlayRun(config("selfplay", [f"run_dir={tmp_path}", *TINY, f"selfplay.dog_init={paths['dog']}",
                                            f"selfplay.sheep_init={paths['sheep']}"]))
    for side in ("dog", "sheep"):
        saved = read_checkpoint(paths[side])["policy"]["state_dict"]
        for name, value in again.learners[side].export(0).state_dict().items():
            assert torch.equal(value, saved[name]), (side, name)
    again.collector.shutdown()
    with pytest.raises(CheckpointError, match="architecture"):
        SelfPlayRun(config("selfplay", [f"run_dir={tmp_path / 'b'}", *TINY, "model.hidden=[8]",
                                        f"selfplay.sheep_init={paths['sheep']}"]))


def test_a_dog_reading_every_feature_meets_a_freshly_trained_sheep(tmp_path):
    cfg = config("selfplay", [f"run_dir={tmp_path}", *QUIET, *GAME, *SMALL, "dog_model.observation=full",
                              "selfplay.dog_selection=last",
                              "budget.train_episodes=10", "budget.eval_every=10", "budget.eval_episodes=50",
                              "budget.periodic_eval_episodes=20", "budget.checkpoint_every=0",
                              "selfplay.best_response_episodes=10"])
    results = SelfPlayRun(cfg).run()
    best = results["dog"]["best_response"]
    assert best["method"] == "trained dqn sheep (10 episodes)" and 0.0 <= best["escape_rate"] <= 1.0
    assert results["learning_curve"]["eval"][0]["dog_best_response"] is None  # not exact, so not periodic
    assert (tmp_path / "best_response" / "results.json").is_file()


# -- configs ----------------------------------------------------------------------------------
def test_the_default_config_is_a_dqn_dog_against_the_papers_dqn_sheep():
    cfg, params = resolve_selfplay_config(config("selfplay"))
    assert (cfg.model.name, cfg.dog_model.algorithm, cfg.dog_model.observation) == ("dqn", "dqn", "relative")
    assert (params.speed_ratio, params.sheep_action, params.dog_action) == (2.0, "attenuated", "discrete")
    _, params = resolve_selfplay_config(config("selfplay", ["dog_model=ddpg", "model=ddpg"]))
    assert (params.sheep_action, params.dog_action) == ("continuous", "continuous")


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["selfplay.schedule=turns"], "selfplay.schedule"),
        (["selfplay.pool_probability=1.5"], "selfplay.pool_probability"),
        (["selfplay.phase_episodes=0"], "selfplay.phase_episodes"),
        (["selfplay.first=cat"], "selfplay.first"),
        (["selfplay.dog_init=5"], "selfplay.dog_init"),
        (["dog_model.observation=pixels"], "dog_model.observation"),
        (["dog_model.lr=-1"], "dog_model.lr"),
        (["env.dog_action=continuous"], "env.dog_action"),  # a DQN dog needs the discrete actions
        (["collector.kind=multisync"], "collector.kind"),
        (["resume=true", "trainer=collector"], "resume"),
        (["+init=x.pt"], "init"),
        (["model.gamma=2"], "model.gamma"),
        (["selfplay.sheep_selection=best"], "selfplay.sheep_selection"),
        (["budget.eval_every=0"], "selfplay.sheep_selection"),  # least_exploitable chooses among gradings: none
        (["budget.eval_every=0", "selfplay.sheep_selection=last"], "selfplay.dog_selection"),
        (["selfplay.dog_selection=best"], "selfplay.dog_selection"),
        (["dog_model.observation=full"], "selfplay.dog_selection"),  # the DP solves only a relative dog's best response
        (["model.n_step=3"], "model.n_step"),  # n-step returns are for a sheep against the fixed dog
        (["dog_model.n_step=3"], "dog_model.n_step"),
    ],
)
def test_a_bad_config_value_is_refused_naming_its_key(overrides, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        resolve_selfplay_config(config("selfplay", overrides))


def test_a_run_directory_with_outputs_is_not_overwritten_by_accident(tiny_run):
    run, _, _ = tiny_run
    with pytest.raises(ValueError, match="overwrite"):
        SelfPlayRun(config("selfplay", [f"run_dir={run.run_dir}", *TINY]))


def test_the_cli_records_and_grades_a_learned_dog(tiny_run, tmp_path, capsys):
    """`--dog checkpoint:dog.pt` draws the learned dog and grades sheep against it (in the dog's game)."""
    from dogsheep_marl import cli

    run, _, _ = tiny_run
    dog = Path(run.run_dir) / "dog.pt"
    game = []
    for key in cli.DOG_GAME_FIELDS:
        game += [f"--{key.replace('_', '-')}", str(getattr(run.params, key))]
    gif = tmp_path / "dog.gif"
    assert cli.main(["record", "--dog", f"checkpoint:{dog}", *game, "--out", str(gif)]) == 0
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    out = tmp_path / "r.json"
    # In the two-action set the dog was trained against: each row's oracle, solved against the learned
    # dog (uncached, once per row), is the 2-action DP, seconds cheaper than the continuous one.
    assert cli.main(["evaluate", "--quiet", "--episodes", "100", "--sheep", "away,tangent", "--sheep-action",
                     "attenuated", "--dog", f"checkpoint:{dog}", *game, "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["results"]
    assert set(rows) == {"away", "tangent"} and all(0 <= r["escape_rate"] <= 1 for r in rows.values())
    assert all(r["oracle_escape_rate"] is not None and 0 <= r["oracle_escape_rate"] <= 1 for r in rows.values())
    assert all(r["params"]["sheep_action"] == "attenuated" for r in rows.values())
    capsys.readouterr()
    with pytest.raises(SystemExit) as err:  # the dog's own game is required, and the mismatch is named
        cli.main(["record", "--dog", f"checkpoint:{dog}", "--out", str(gif)])
    assert err.value.code == 2 and "trained in another game" in capsys.readouterr().err
