"""Imitation of the oracle (dogsheep_marl.training.imitation): the labels are the oracle's
decisions, a tiny behaviour-cloning run beats the straight sheep, DAgger aggregates the
states its network visits, the checkpoint loads and grades as the in-process policy, and a
bad config value is refused by its key."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl import cli, grade
from dogsheep_marl.errors import ConfigError
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import decode
from dogsheep_marl.training import imitation, load_policy, models
from dogsheep_marl.training.learned import LearnedSheep

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
GAME = GameParams(sheep_action="attenuated", speed_ratio=2.0, timeout_reward=True)
TINY = ["imitation.episodes=300", "imitation.epochs=20", "imitation.eval_episodes=600",
        "imitation.resolution_error=false", "imitation.dagger_episodes=100", "imitation.dagger_iterations=2"]


def cfg(run_dir, *overrides):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(config_name="imitation", overrides=[f"run_dir={run_dir}", *TINY, *overrides])


def untrained(params):
    arch = imitation.network_architecture(params)
    torch.manual_seed(0)
    return LearnedSheep(models.policy_network(arch).eval(), arch, params)


@pytest.mark.parametrize("sheep_action", ["attenuated", "continuous"])
def test_labels_are_the_oracles_decisions(sheep_action):
    """Every label is the oracle's own choice at that state: ``solve(...).decide`` on the
    state ``(rs, Δθ)`` the observation holds, as an action of the set (break: labelling
    with the previous state's action, or flipping an index, fails it); and under BC the
    oracle's actions are the ones played (break: playing another policy fails it)."""
    params = GAME.replace(sheep_action=sheep_action)
    solution = imitation.oracle_module.solve(params)
    obs, labels, by_oracle = imitation.collect(params, imitation.oracle_module.solve(params).policy(), untrained(params), 60,
                                               torch.Generator().manual_seed(1))
    assert by_oracle.all() and obs.shape[0] > 60
    rs, dtheta, _ = decode(obs.numpy(), params)
    delta = solution.decide(rs, dtheta)[0]
    if sheep_action == "continuous":
        np.testing.assert_array_equal(labels.numpy().reshape(-1), np.clip(delta / (np.pi / 2), -1, 1).astype(np.float32))
    else:
        np.testing.assert_array_equal(labels.numpy(), (delta > 0).astype(np.int64))
    # Every one of the 60 games gives its start (t/max_cycles = 0) and is played to its end.
    assert int((obs[:, 4] == 0).sum()) == 60


def test_tiny_bc_beats_the_straight_sheep(tmp_path):
    """A tiny behaviour-cloning run (300 oracle games, 20 epochs) escapes more than the
    straight sheep on the same graded starts, within 60 s (break: a zero learning rate's
    untrained network, or labels shuffled against their states, fails it)."""
    start = time.perf_counter()
    results = imitation.imitate(cfg(tmp_path / "bc", "env.speed_ratio=2.0"))
    assert time.perf_counter() - start < 60
    assert results["escape_rate"] > results["baselines"]["straight"] + 0.05
    assert results["fraction_of_oracle"] > 0.9
    saved = json.loads((tmp_path / "bc" / "results.json").read_text())
    assert saved["escape_rate"] == results["escape_rate"] and saved["fits"][0]["kind"] == "bc"


def test_dagger_aggregates_learner_visited_states(tmp_path):
    """DAgger's dataset grows every iteration by the states its network visited (beta = 0:
    none by the oracle), each labelled by the oracle (break: replacing instead of
    aggregating, or letting the oracle play the iterations, fails it)."""
    results = imitation.imitate(cfg(tmp_path / "dagger", "imitation.method=dagger"))
    fits = results["fits"]
    assert [f["kind"] for f in fits] == ["bc", "dagger1", "dagger2"]
    for before, after in zip(fits, fits[1:]):
        assert after["added"] > 0 and after["dataset"] == before["dataset"] + after["added"]
        assert after["added_by_network"] == after["added"]
    # The plays of a DAgger iteration are the network's: its states differ from the oracle's play.
    params = GAME
    net = load_policy(str(tmp_path / "dagger" / "checkpoint.pt"))
    gen = torch.Generator().manual_seed(5)
    obs, labels, by_oracle = imitation.collect(params, imitation.oracle_module.solve(params).policy(), net, 50, gen, beta=0.0)
    assert not by_oracle.any()
    np.testing.assert_array_equal(labels.numpy(), imitation.oracle_module.solve(params).policy()(obs.numpy()))


def test_checkpoint_loads_and_grades_as_the_in_process_policy(tmp_path):
    """The checkpoint is the project's (``load_policy``, ``dogsheep_marl.grade``) and its grade
    is the run's own, field for field (break: saving the weights before the last fit, or
    another architecture, fails it)."""
    results = imitation.imitate(cfg(tmp_path / "ck", "env.sheep_action=continuous", "imitation.hidden=[32,32]",
                                    "imitation.episodes=100", "imitation.epochs=5"))
    policy = load_policy(str(tmp_path / "ck" / "checkpoint.pt"))
    assert policy.architecture == results["architecture"] and policy.architecture["algorithm"] == "ddpg"
    again = grade(policy, episodes=600, seed=0, **policy.params.as_dict())
    for key in ("escape_rate", "oracle_escape_rate", "fraction_of_oracle", "regret_points", "saturation_rate"):
        assert again[key] == results[key], key
    report = tmp_path / "report.json"
    cli.main(["evaluate", "--sheep", f"checkpoint:{tmp_path / 'ck' / 'checkpoint.pt'}", "--episodes", "600",
              "--json", str(report), "--quiet"])
    row = next(iter(json.loads(report.read_text())["results"].values()))
    assert row["escape_rate"] == results["escape_rate"]
    assert row["fraction_of_oracle"] == results["fraction_of_oracle"]
    assert results["saturation_rate"] is not None


@pytest.mark.parametrize("override, key", [
    ("imitation.method=ppo", "imitation.method"),
    ("imitation.beta=1.5", "imitation.beta"),
    ("imitation.epochs=0", "imitation.epochs"),
    ("imitation.hidden=[0]", "imitation.hidden"),
    ("imitation.lr=-1", "imitation.lr"),
    ("env.dog=checkpoint:x.pt", "env.dog"),
    ("env.speed_ratio=-2", "env"),
    ("num_threads=0", "num_threads"),
    ("+imitation.epoch=3", "imitation.epoch"),
    ("imitation.teacher=hold", "imitation.teacher"),      # the attenuated set: the hold needs any deflection
    ("imitation.teacher=sage", "imitation.teacher"),
    ("imitation.schedule=cosine", "imitation.schedule"),
    ("imitation.features=polar", "imitation.features"),
    ("imitation.fourier=[0,8]", "imitation.fourier"),
    ("imitation.fourier=[16,-1]", "imitation.fourier"),
    ("imitation.fourier=[16]", "imitation.fourier"),
    ("imitation.knife_weight=-1", "imitation.knife_weight"),
    ("imitation.hold_shift=.inf", "imitation.hold_shift"),
])
def test_bad_config_refused_by_key(tmp_path, override, key):
    """A bad value is refused before anything runs, naming its key (break: dropping a
    check lets the run start and fail elsewhere, or not at all)."""
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        imitation.imitate(cfg(tmp_path / "bad", override))
    assert not (tmp_path / "bad" / "checkpoint.pt").exists()


def test_existing_run_needs_overwrite(tmp_path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "results.json").write_text("{}")
    with pytest.raises(ConfigError, match="overwrite"):
        imitation.imitate(cfg(tmp_path / "r"))
