"""Cross-play (dogsheep_marl.training.selfplay_crossplay, ``dogsheep crossplay``): every finished
self-play run's final dog against every run's final sheep on the same starts."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl import cli, evaluation
from dogsheep_marl.errors import ConfigError
from dogsheep_marl.training.checkpoint import load_policy
from dogsheep_marl.training.selfplay import SelfPlayPopulation
from dogsheep_marl.training.selfplay_crossplay import cross_play, write_cross_play

torch.set_num_threads(1)
CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
# The DQN pair in tests/test_selfplay_pairs.py's game, graded once at the end on a few starts.
TINY = ["logger=none", "logger.progress_bar=false", "env.dog_speed=64", "model.hidden=[16,16]",
        "dog_model.hidden=[16,16]", "model.learning_starts=40", "dog_model.learning_starts=40",
        "budget.train_episodes=16", "budget.eval_every=0", "budget.eval_episodes=50", "budget.checkpoint_every=0",
        "budget.resolution_error=false", "selfplay.sheep_selection=last", "selfplay.dog_selection=last", "selfplay.pool_every=4",
        "model.updates_per_frame=0.25", "dog_model.updates_per_frame=0.25"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two finished runs of one game (η = 5, seeds 0 and 1) and one of another (η = 4)."""
    root = tmp_path_factory.mktemp("crossplay")
    members = [("eta5/seed0", 5, 0), ("eta5/seed1", 5, 1), ("eta4/seed0", 4, 0)]
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfgs = [compose(config_name="selfplay", overrides=[f"run_dir={root / name}", f"env.speed_ratio={eta}",
                                                            f"seed={seed}", *TINY]) for name, eta, seed in members]
    SelfPlayPopulation(cfgs).run()
    return root


def test_every_dog_meets_every_sheep_on_the_same_starts(runs, tmp_path):
    dirs = [str(runs / "eta5/seed0"), str(runs / "eta5/seed1")]
    result = cross_play(dirs, n_episodes=200, seed=3)
    assert result["runs"] == ["seed0", "seed1"] and result["episodes"] == 200
    for i, dog_dir in enumerate(dirs):
        dog = load_policy(str(Path(dog_dir) / "dog.pt"))
        for j, sheep_dir in enumerate(dirs):
            sheep = load_policy(str(Path(sheep_dir) / "sheep.pt"))
            ev = evaluation.evaluate(sheep, dog, dog.params, 200, 3)
            assert result["escape_rate"][i][j] == ev["escape_rate"], (i, j)
            assert result["ci_low"][i][j] <= ev["escape_rate"] <= result["ci_high"][i][j]
    paths = write_cross_play(result, str(tmp_path / "out"))
    with open(paths["csv"], newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["dog \\ sheep", "seed0", "seed1"]
    assert [[float(x) for x in row[1:]] for row in rows[1:]] == result["escape_rate"]  # 6 decimals: exact on 200 starts
    assert json.loads(Path(paths["json"]).read_text())["escape_rate"] == result["escape_rate"]
    assert Path(paths["png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_command_line_writes_the_matrix(runs, tmp_path, capsys):
    out = tmp_path / "cli"
    dirs = [str(runs / "eta5/seed0"), str(runs / "eta5/seed1")]
    assert cli.main(["crossplay", *dirs, "--episodes", "100", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "cross-play" in printed and "crossplay.csv" in printed
    saved = json.loads((out / "crossplay.json").read_text())
    assert saved["escape_rate"] == cross_play(dirs, 100, 0)["escape_rate"]
    assert {p.name for p in out.iterdir()} == {"crossplay.csv", "crossplay.json", "crossplay.png"}


def test_runs_of_another_game_or_unfinished_folders_are_refused_naming_them(runs, tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"eta4/seed0'?'s dog plays speed_ratio=4"):
        cross_play([str(runs / "eta5/seed0"), str(runs / "eta4/seed0")], 10)
    with pytest.raises(ConfigError, match="no results.json"):
        cross_play([str(runs / "eta5/seed0"), str(tmp_path)], 10)
    with pytest.raises(ConfigError, match="named twice"):
        cross_play([str(runs / "eta5/seed0"), str(runs / "eta5/seed0")], 10)
    with pytest.raises(SystemExit) as err:
        cli.main(["crossplay", str(tmp_path)])
    assert err.value.code == 2 and "no results.json" in capsys.readouterr().err
