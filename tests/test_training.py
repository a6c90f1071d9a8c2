"""Training with TorchRL (dogsheep_marl.training): configs, learning, checkpoints, resume.

Runs are tiny (tens of episodes) so the whole file stays well under a minute on
two shared cores; they show the machinery works, not the paper's results.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl import evaluation
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import RandomSheep, ScriptedDog
from dogsheep_marl.training import (
    PAPER_MODELS,
    CheckpointError,
    LearnedSheep,
    TrainingRun,
    dog_module,
    evaluate_checkpoint,
    load_policy,
    make_env,
    resolve_config,
    train,
)
from dogsheep_marl.atomic import atomic_write
from dogsheep_marl.training.checkpoint import read_checkpoint, save_checkpoint
from dogsheep_marl.training.run_base import keep_if_best, validation_seed

torch.set_num_threads(1)
CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
# A tiny run: 30 episodes (a few hundred frames), evaluations and checkpoints every 10.
TINY = [
    "logger=none", "logger.progress_bar=false",
    "budget.train_episodes=30", "budget.eval_episodes=100", "budget.eval_every=10",
    "budget.periodic_eval_episodes=50", "budget.checkpoint_every=10", "budget.log_every=5",
    "budget.resolution_error=false",
    "model.learning_starts=50", "model.updates_per_frame=0.5", "model.hidden=[16,16]", "model.batch_size=16",
]


def config(primary: str = "dqn", overrides=()):
    """A training config; these tests are of the collector trainer (tests/test_population.py: the other)."""
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name=primary, overrides=["trainer=collector", *overrides])


def tiny(run_dir, primary: str = "dqn", *extra):
    return config(primary, [f"run_dir={run_dir}", *TINY, *extra])


def weights(path) -> dict:
    return read_checkpoint(str(path))["policy"]["state_dict"]


# -- configs ----------------------------------------------------------------------------------
@pytest.mark.parametrize("model", sorted(PAPER_MODELS))
def test_each_paper_model_has_a_config_with_the_papers_defaults(model):
    primary = PAPER_MODELS[model]["algorithm"]
    cfg, params = resolve_config(config(primary, [f"model={model}"]))
    assert cfg.model.name == model and cfg.model.algorithm == primary
    assert params.sheep_action == PAPER_MODELS[model]["sheep_action"]
    assert params.timeout_reward == PAPER_MODELS[model]["timeout_reward"]
    assert params == GameParams(sheep_action=params.sheep_action, timeout_reward=params.timeout_reward)
    # The paper gives DQN's discount and replay (0.95 and 10,000, §6); DDPG's are this project's choice (docs/training.md).
    assert (cfg.model.gamma, cfg.model.buffer_size, len(cfg.model.hidden)) == \
        ((0.95, 10_000, 2) if primary == "dqn" else (0.999, 100_000, 2))
    assert (cfg.budget.train_episodes, cfg.budget.eval_episodes) == (1500, 10_000)  # the paper's 500 are its first
    if primary == "dqn":
        assert (cfg.model.eps_init, cfg.model.eps_end) == (0.9, 0.01)
    assert cfg.num_threads == 1


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["model.lr=-0.001"], "model.lr"),
        (["model.gamma=1.5"], "model.gamma"),
        (["model.hidden=[]"], "model.hidden"),
        (["model.algorithm=a2c"], "model.algorithm"),  # no such algorithm (ppo is one since PPO joined)
        (["budget.train_episodes=-5"], "budget.train_episodes"),
        (["env.speed_ratio=0"], "speed_ratio"),
        (["env.radius=-1"], "radius"),
        (["env.backend=gym"], "env.backend"),
        (["env.num_envs=2"], "env.num_envs"),  # the pettingzoo backend runs one game
        (["env=batched", "env.num_envs=3"], "collector.frames_per_batch"),
        (["env.dog=cat"], "env.dog"),
        (["env.timeout_reward=false"], "env.timeout_reward"),  # contradicts model=dqn
        (["env.sheep_action=continuous"], "env.sheep_action"),  # DQN cannot act in it
        (["logger.backend=paper"], "logger.backend"),
        (["seed=-1"], "seed"),
        (["resume=true", "overwrite=true"], "overwrite"),
        (["model.n_step=0"], "model.n_step"),
        (["budget.select_max_truncation=1.5"], "budget.select_max_truncation"),
        (["model.n_step=3", "trainer=collector", "env.backend=batched", "env.num_envs=2",
          "collector.frames_per_batch=10"], "model.n_step"),  # the collector's frames of two games interleave
    ],
)
def test_a_bad_config_value_is_refused_naming_its_key(overrides, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        resolve_config(config("dqn", overrides))


@pytest.mark.parametrize("key", ["model.preactivation_penalty", "model.preactivation_threshold"])
def test_a_negative_preactivation_penalty_or_threshold_is_refused_naming_its_key(key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        resolve_config(config("ddpg", [f"{key}=-1"]))


def test_both_trainers_take_n_step_returns_and_td3_but_the_collector_over_one_game_only():
    for trainer in ("population", "collector"):
        cfg, _ = resolve_config(config("ddpg", ["model=td3", "model.n_step=3", f"trainer={trainer}"]))
        assert cfg.model.n_step == 3 and cfg.model.twin_critics
    with pytest.raises(ValueError, match=r"model\.n_step.*env\.num_envs=1 with trainer=collector"):
        resolve_config(config("ddpg", ["model.n_step=3", "trainer=collector", "env.backend=batched", "env.num_envs=2",
                                       "collector.frames_per_batch=10"]))


def test_unknown_and_missing_keys_are_named():
    cfg = dict(config("dqn"))
    with pytest.raises(ValueError, match=r"unknown config key.*'learning_rate'"):
        resolve_config({**cfg, "learning_rate": 1})
    model = dict(cfg["model"])
    del model["tau"]
    with pytest.raises(ValueError, match=r"missing config key.*model\.tau"):
        resolve_config({**cfg, "model": model})


# -- the dog's module -------------------------------------------------------------------------
def test_dog_module_writes_the_scripted_dogs_actions():
    params = GameParams()
    env = make_env(params, seed=3)
    td = dog_module("scripted", params, env)(env.reset())
    obs = td["dog", "observation"].numpy()
    np.testing.assert_array_equal(td["dog", "action"].numpy(), ScriptedDog(params)(obs))
    action = td["dog", "action"]
    assert action.shape == env.full_action_spec["dog", "action"].shape
    assert action.stride() == torch.empty(action.shape).stride()  # no stride-0 views of NumPy arrays


# -- learning ---------------------------------------------------------------------------------
def test_a_tiny_dqn_run_learns_to_beat_the_random_sheep_and_its_untrained_self(tmp_path):
    """DQN-A (fixed pi/4 turns) at speed ratio 2: its untrained network acts like
    a constant turn (about 0.6), the random sheep escapes about half the time,
    turning away from the dog about 0.83. 100 episodes must beat both clearly."""
    overrides = ["model=dqn_a", "budget.train_episodes=100", "budget.eval_episodes=500", "budget.eval_every=0", "budget.select_best=false",
                 "budget.checkpoint_every=0", "model.eps_annealing_episodes=60", "model.updates_per_frame=1",
                 "model.lr=3e-3", "model.learning_starts=100", "model.hidden=[32,32]", "model.batch_size=32"]
    run = TrainingRun(tiny(tmp_path, "dqn", *overrides))
    params, dog = run.params, run.dog_policy
    untrained = LearnedSheep(run.learner.export(0), run.learner.architecture, params)
    before = evaluation.evaluate(untrained, dog, params, 500, 0)["escape_rate"]
    results = run.run()
    continuous = params.replace(sheep_action="continuous")
    random_rate = evaluation.evaluate(RandomSheep(continuous), ScriptedDog(continuous), continuous, 500, 0)["escape_rate"]
    trained = results["grade"]["escape_rate"]
    assert results["grade"]["baselines"]["random"] == random_rate
    assert trained > random_rate + 0.1
    assert trained > before + 0.05


def test_the_collector_trainer_trains_a_dueling_q_network(tmp_path):
    """``model.dueling`` through TorchRL's ``DQNLoss``: the Q-network is the dueling one
    (one more output than actions, then the aggregation), and its checkpoint plays the grade."""
    results = train(tiny(tmp_path, "dqn", "model.dueling=true"))
    policy = load_policy(str(tmp_path / "checkpoint.pt"))
    assert policy.architecture["dueling"] is True and policy.network[0][-1].out_features == 3
    again = evaluation.evaluate(policy, ScriptedDog(policy.params), policy.params, 100, 0)
    assert again["escape_rate"] == results["grade"]["escape_rate"]


def test_select_best_keeps_the_best_validation_policy_in_the_collector_trainer_too(tmp_path):
    results = train(tiny(tmp_path, "dqn", "budget.select_best=true", "budget.eval_every=5"))
    curve = results["learning_curve"]["eval"]
    eligible = [e for e in curve if e["truncation_rate"] <= 0.01] or curve  # budget.select_max_truncation
    best = max(e["escape_rate"] for e in eligible)
    chosen = next(e for e in eligible if e["escape_rate"] == best)
    assert results["selected"] == {"episodes": chosen["episodes"], "validation_escape_rate": best,
                                   "validation_truncation_rate": chosen["truncation_rate"], "validation_episodes": 50}
    policy = load_policy(str(tmp_path / "checkpoint.pt"))
    again = evaluation.evaluate(policy, ScriptedDog(policy.params), policy.params, 50, validation_seed(0))
    assert again["escape_rate"] == best
    assert evaluation.evaluate(policy, ScriptedDog(policy.params), policy.params, 100, 0)["escape_rate"] == \
        results["grade"]["escape_rate"]


def test_select_best_passes_over_a_policy_that_waits_while_one_that_does_not_is_at_hand():
    """``budget.select_max_truncation``: a validated policy that times out on more of the
    validation starts than the limit is kept only while no policy within it has been seen;
    among those alike the higher escape rate wins, the first of equal ones stays."""
    from omegaconf import OmegaConf
    net = torch.nn.Linear(2, 1)

    def select(rows, limit):
        budget, best = OmegaConf.create({"select_best": True, "select_max_truncation": limit}), None
        for i, (escape, truncation) in enumerate(rows):
            best = keep_if_best(best, budget, 100 * (i + 1), {"escape_rate": escape, "truncation_rate": truncation}, net)
        return best["episodes"]

    rows = [(0.50, 0.0), (0.60, 0.05), (0.55, 0.0), (0.55, 0.0)]
    assert select(rows, 0.01) == 300   # 0.60 waits on 5% of its starts; 0.55's first stays
    assert select(rows, 1.0) == 200    # without a limit, the escape rate alone
    assert select([(0.60, 0.05), (0.40, 0.02), (0.30, 0.01)], 0.01) == 300  # the first within the limit displaces both
    assert select([(0.60, 0.05), (0.62, 0.03)], 0.01) == 200  # none within it: the best escape rate


def test_results_json_holds_the_graded_result_and_its_provenance(tmp_path):
    results = train(tiny(tmp_path, "ddpg"))
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(results))
    for key in ("model", "speed_ratio", "seed", "train_episodes", "train_frames", "wall_seconds",
                "grade", "provenance", "config", "params"):
        assert key in saved
    assert saved["train_episodes"] == 30
    grade = saved["grade"]
    assert set(grade) >= {"episodes", "escape_rate", "escape_ci_low", "escape_ci_high", "mean_return",
                          "oracle_escape_rate", "regret_points", "fraction_of_oracle", "beats_oracle", "paper"}
    assert set(grade["baselines"]) == {"straight", "random", "away"}
    assert saved["params"] == GameParams(sheep_action="continuous").as_dict()
    assert saved["provenance"]["packages"]["torchrl"].startswith("0.14")
    assert set(saved["provenance"]["code_hash"]) == {"training", "grade", "imitation", "selfplay"}
    # The same starts: the fraction is of the oracle's escapes on them, the regret their difference.
    assert grade["fraction_of_oracle"] == pytest.approx(grade["escape_rate"] / grade["oracle_escape_rate"])
    assert grade["regret_points"] == pytest.approx(100 * (grade["oracle_escape_rate"] - grade["escape_rate"]))
    assert saved["checkpoint"] == "checkpoint.pt" and "run_dir" not in saved
    assert [r["episodes"] for r in saved["learning_curve"]["eval"]] == [10, 20, 30]
    assert (tmp_path / "learning_curve.png").stat().st_size > 0
    policy = load_policy(str(tmp_path / "checkpoint.pt"))
    actions = policy(np.zeros((5, 7), np.float32))
    assert actions.shape == (5, 1) and actions.dtype == np.float32 and np.all(np.abs(actions) <= 1)


# -- determinism and resuming -----------------------------------------------------------------
SAME = ("train_episodes", "train_frames", "updates", "grade", "learning_curve")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A finished tiny DQN run with CSV logs: its directory and results."""
    run_dir = tmp_path_factory.mktemp("reference")
    return run_dir, train(tiny(run_dir, "dqn", "logger=csv", "logger.progress_bar=false"))


def _killed_after_first_checkpoint(monkeypatch, cfg, log_extra_row=False):
    """Run ``cfg`` until its first checkpoint is written, then die (as a kill would)."""

    class Killed(Exception):
        pass

    original = TrainingRun._checkpoint

    def checkpoint_then_die(self):
        original(self)
        if log_extra_row:  # logged after the checkpoint: the resumed run must not keep it
            self.logger.log_scalar("train/escape_rate", -1.0, step=999)
        raise Killed

    monkeypatch.setattr(TrainingRun, "_checkpoint", checkpoint_then_die)
    with pytest.raises(Killed):
        train(cfg)
    monkeypatch.setattr(TrainingRun, "_checkpoint", original)


def test_the_same_seed_and_config_give_the_same_results(tmp_path, reference):
    ref_dir, ref = reference
    again = train(tiny(tmp_path, "dqn", "logger=csv", "logger.progress_bar=false"))
    assert {k: again[k] for k in SAME} == {k: ref[k] for k in SAME}
    other_seed = train(tiny(tmp_path / "seed1", "dqn", "seed=1"))
    assert other_seed["learning_curve"] != ref["learning_curve"]


def test_a_resumed_run_equals_an_uninterrupted_one(tmp_path, monkeypatch, reference):
    ref_dir, ref = reference
    logged = ["logger=csv", "logger.progress_bar=false"]
    _killed_after_first_checkpoint(monkeypatch, tiny(tmp_path, "dqn", *logged), log_extra_row=True)
    assert read_checkpoint(str(tmp_path / "checkpoint.pt"))["progress"]["episodes"] == 10
    resumed = train(tiny(tmp_path, "dqn", *logged, "resume=true"))
    assert {k: resumed[k] for k in SAME} == {k: ref[k] for k in SAME}
    ref_weights = weights(ref_dir / "checkpoint.pt")
    for name, tensor in weights(tmp_path / "checkpoint.pt").items():
        assert torch.equal(tensor, ref_weights[name])
    ref_logs = sorted((ref_dir / "logs").rglob("*.csv"))
    assert ref_logs
    assert sorted(p.relative_to(tmp_path) for p in (tmp_path / "logs").rglob("*.csv")) == [p.relative_to(ref_dir) for p in ref_logs]
    for path in ref_logs:
        assert (tmp_path / path.relative_to(ref_dir)).read_text() == path.read_text(), path


def test_the_batched_backend_resumes_exactly_too(tmp_path, monkeypatch):
    # One step of both games per batch: also the case that once crashed torch's stack (dog.py).
    batched = ["env=batched", "env.num_envs=2", "collector.frames_per_batch=2"]
    whole = train(tiny(tmp_path / "whole", "dqn", *batched))
    assert whole["train_episodes"] == 30  # the budget is exact even when games end together
    _killed_after_first_checkpoint(monkeypatch, tiny(tmp_path / "cut", "dqn", *batched))
    resumed = train(tiny(tmp_path / "cut", "dqn", *batched, "resume=true"))
    assert {k: resumed[k] for k in SAME} == {k: whole[k] for k in SAME}


def test_a_run_directory_with_a_checkpoint_is_never_overwritten_by_accident(tmp_path, reference):
    ref_dir, ref = reference
    run_dir = tmp_path / "copy"
    shutil.copytree(ref_dir, run_dir)
    before = (run_dir / "checkpoint.pt").read_bytes()
    with pytest.raises(ValueError, match="resume=true"):
        TrainingRun(tiny(run_dir, "dqn", "logger=csv"))
    with pytest.raises(ValueError, match=r"model\.lr"):
        TrainingRun(tiny(run_dir, "dqn", "logger=csv", "model.lr=0.01", "resume=true"))
    assert (run_dir / "checkpoint.pt").read_bytes() == before
    # A finished run, resumed, is graded again identically.
    again = TrainingRun(tiny(run_dir, "dqn", "logger=csv", "resume=true")).run()
    assert again["grade"] == ref["grade"]


# -- checkpoints as policies ------------------------------------------------------------------
def test_a_checkpoint_evaluates_like_a_named_policy(reference):
    ref_dir, ref = reference
    path = str(ref_dir / "checkpoint.pt")
    sheep = load_policy(path)
    assert sheep.agent == "sheep" and sheep.params == GameParams()
    direct = evaluation.evaluate(sheep, ScriptedDog(sheep.params), sheep.params, 100, 0)
    assert evaluate_checkpoint(path, 100, 0) == direct
    assert direct["escape_rate"] == ref["grade"]["escape_rate"]  # the run's own final grade
    actions = sheep(np.random.default_rng(0).random((6, 7), dtype=np.float32))
    assert actions.dtype == np.int64 and actions.shape == (6,)


def test_a_corrupt_or_foreign_file_is_refused_clearly(tmp_path, reference):
    path = reference[0] / "checkpoint.pt"
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(path.read_bytes()[:5000])
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    for bad, message in ((garbage, "corrupt"), (truncated, "corrupt"), (foreign, "not a dogsheep-marl"),
                         (tmp_path / "missing.pt", "no checkpoint")):
        with pytest.raises(CheckpointError, match=message):
            load_policy(str(bad))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda c: c["params"].update(sheep_action="continuous"), "needs a ddpg policy"),
        (lambda c: c["params"].update(speed_ratio=-2.0), "invalid game parameters"),
        (lambda c: c["policy"]["architecture"].update(n_obs=9), "observation features"),
        (lambda c: c["policy"]["architecture"].update(hidden=[8, 8]), "do not fit"),
        (lambda c: c.update(version=99), "version"),
        (lambda c: c.update(group="cat"), "group"),
    ],
)
def test_a_mismatched_checkpoint_is_refused_clearly(tmp_path, reference, change, message):
    path = reference[0] / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=True)
    change(ckpt)
    bad = tmp_path / "bad.pt"
    torch.save(ckpt, bad)
    with pytest.raises(CheckpointError, match=message):
        load_policy(str(bad))


def test_a_sheep_checkpoint_is_not_accepted_as_the_dog(tmp_path, reference):
    path = reference[0] / "checkpoint.pt"
    with pytest.raises(CheckpointError, match="not a dog's"):
        TrainingRun(tiny(tmp_path, "dqn", f"env.dog=checkpoint:{path}"))


def test_writes_are_atomic(tmp_path):
    target = tmp_path / "checkpoint.pt"
    save_checkpoint(str(target), {"group": "sheep"})
    before = target.read_bytes()

    def fail_halfway(fh):
        fh.write(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        atomic_write(str(target), fail_halfway)
    assert target.read_bytes() == before
    assert os.listdir(tmp_path) == ["checkpoint.pt"]


def test_a_game_whose_oracle_is_too_large_is_refused_before_training(tmp_path):
    from dogsheep_marl.errors import OracleTooLarge

    with pytest.raises(OracleTooLarge, match="dog_speed"):
        train(tiny(tmp_path, "dqn", "env.dog_speed=1"))
    assert not (tmp_path / "checkpoint.pt").exists()
