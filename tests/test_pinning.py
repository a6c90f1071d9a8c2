"""A preset's pinned populations (dogsheep_marl.report.pinning): which runs train together.

A run's exact trajectory depends on its population's members, so the paper preset and the
algorithm table pin the populations results/paper and results/algorithms were trained in; the cost model then only places whole
populations on processes. Bad lists are refused naming the entry.
"""

from __future__ import annotations

import json

import pytest

from dogsheep_marl.errors import ConfigError
from dogsheep_marl.report import pinning, preset, sweep


def games(plan) -> set:
    return {(model, eta) for model, eta, _ in plan.runs}


@pytest.mark.parametrize("name", ["paper", "algorithms"])
def test_a_shipped_preset_trains_in_the_populations_it_pins(tmp_path, name):
    """Every pinned list is one population, with every seed of its games, in the plan's
    launch order; whole populations go to the processes (none is split). The algorithm
    table's imitation rows, whose runs train alone, are not pinned."""
    chosen = preset.load(name)
    specs = sweep.write_specs(chosen, tmp_path)
    written = [pop for path in specs for pop in json.loads(path.read_text())["populations"]
               if pop.get("kind") != "imitation"]
    members = sorted(sorted({tuple(m["run_dir"].split("/")[-3:-1]) for m in pop["members"]}) for pop in written)
    pinned = sorted(sorted((model, f"eta{float(eta)!r}") for model, eta in group) for group in pinning.check(chosen["populations"]))
    assert members == pinned
    plans = sweep.planned_populations(chosen)
    order = [run for plan in plans for run in plan.runs]
    for pop in pinning.pinned_populations(chosen, plans):
        assert len(pop.runs) == 5 * len(games(pop))  # every seed (both presets train seeds 0-4)
        assert pop.runs == sorted(pop.runs, key=order.index)  # each run's slot: its launch order
    assert len(specs) == 2


def test_games_the_list_leaves_out_train_as_the_plan_groups_them():
    chosen = preset.load("paper", ["improvement.speed_ratios=[1.5,2.0,2.5,3.0,3.5,4.0,4.5]"])
    pops = pinning.pinned_populations(chosen, sweep.planned_populations(chosen))
    left = [pop for pop in pops if ("dqn", 4.5) in games(pop) or ("ddpg", 4.5) in games(pop)]
    assert [games(pop) for pop in left] == [{("dqn", 4.5)}, {("ddpg", 4.5)}]
    assert len({pop.name for pop in pops}) == len(pops)


def test_a_reduced_preset_keeps_the_pinned_groups_of_its_games():
    chosen = preset.load("paper", ["improvement.speed_ratios=[2.0,4.0]", "table.seeds=[0]", "improvement.seeds=[0]"])
    pops = pinning.pinned_populations(chosen, sweep.planned_populations(chosen))
    assert sorted(sorted(games(pop)) for pop in pops) == [
        [("ddpg", 2.0)], [("ddpg", 4.0)], [("ddpg_t", 2.0)], [("dqn", 2.0), ("dqn", 4.0), ("dqn_t", 2.0)], [("dqn_a", 2.0)]]


@pytest.mark.parametrize(("value", "message"), [
    ("dqn@2.0", r"invalid preset populations='dqn@2\.0': must be a non-empty list of populations"),
    ("[[]]", r"populations\[0\]=\[\]: must be a non-empty list of games"),
    ("[[dqn@two]]", r"populations\[0\]='dqn@two': must be a game 'model@speed_ratio'"),
    ("[[dqn@2.0],[dqn@2.0]]", r"populations\[1\]='dqn@2\.0': is in populations\[0\] too"),
    ("[[dqn@2.0,ddpg@2.0]]", r"populations\[0\]=.*mixes games of the populations \['ddpg-continuous', 'dqn-attenuated'\]"),
])
def test_a_bad_list_is_refused_naming_the_entry(value, message):
    with pytest.raises(ConfigError, match=message):
        preset.load("paper", [f"populations={value}"])


def test_the_algorithm_table_refuses_a_bad_list_too():
    with pytest.raises(ConfigError, match=r"populations\[0\]=.*mixes games of the populations \['ddpg-continuous-td3', "
                                          r"'sac-continuous'\]"):
        preset.load("algorithms", ["populations=[[td3@2.0,sac@2.0]]"])


def test_a_split_row_pays_the_cold_solves_of_each_half():
    """In the cost model each pinned population of a row split in two pays the oracle's cold
    solves of its own speed ratios; one whose games an earlier population solved pays none."""
    chosen = preset.load("algorithms")
    plans = {p.name: p for p in pinning.pinned_populations(chosen, sweep.planned_populations(chosen))}
    assert plans["dqn-discrete.0"].solves and plans["dqn-discrete.1"].solves
    assert plans["ddpg-continuous"].solves and not plans["ddpg-continuous-td3.0"].solves


def test_a_preset_without_the_list_is_packed_by_the_cost_model(tmp_path):
    chosen = preset.load("paper", ["populations=null"])
    assert "populations" not in chosen or chosen["populations"] is None
    specs = sweep.write_specs(chosen, tmp_path)
    names = [pop["name"] for path in specs for pop in json.loads(path.read_text())["populations"]]
    want = [pop.name for job in sweep.packs(sweep.planned_populations(chosen), 2) for pop in job]
    assert names == want


def written_members(specs) -> list:
    """Each written population's games ``(folder, "eta<η>")``, sorted: who trains with whom."""
    pops = [pop for path in specs for pop in json.loads(path.read_text())["populations"]]
    return sorted(sorted({tuple(m["run_dir"].split("/")[-3:-1]) for m in pop["members"]}) for pop in pops)


def test_the_selfplay_preset_pins_its_populations_and_a_cost_change_regroups_none(tmp_path, monkeypatch):
    """The self-play preset pins its games as ``folder@speed_ratio``, every seed of each in one
    population. With the cost model's constants skewed, the pinned preset writes the same
    populations, while the same preset without the list is regrouped."""
    from dogsheep_marl.report import selfplay_preset

    chosen = preset.load("selfplay")
    pinned = sorted(sorted((folder, f"eta{float(eta)!r}") for folder, eta in group)
                    for group in pinning.check(chosen["populations"]))
    assert written_members(sweep.write_specs(chosen, tmp_path / "before")) == pinned
    for pop in pinning.pinned_populations(chosen, sweep.planned_populations(chosen)):
        assert len(pop.runs) == 3 * len(games(pop))  # seeds 0-2

    monkeypatch.setattr(selfplay_preset, "FRAMES_PER_EPISODE", {"ddpg": 0.5, "dqn": 90.0})
    assert written_members(sweep.write_specs(chosen, tmp_path / "skewed")) == pinned
    unpinned = {k: v for k, v in chosen.items() if k != "populations"}
    assert written_members(sweep.write_specs(unpinned, tmp_path / "unpinned")) != pinned


def test_the_selfplay_preset_refuses_a_pin_that_mixes_pairs():
    with pytest.raises(ConfigError, match=r"populations\[0\]=.*mixes games of the populations \['ddpg-vs-ddpg_dog', "
                                          r"'dqn-vs-dqn_dog'\]"):
        preset.load("selfplay", ["populations=[[ddpg-vs-ddpg_dog@2.0,dqn-vs-dqn_dog@2.0]]"])


def test_the_selfplay_pins_are_the_populations_results_selfplay_trained_in():
    """The pinned populations carry the names and sizes of those the shipped self-play run
    printed (``results/selfplay/progress.txt``: ``population <name>: <n> member(s)``)."""
    import re
    from pathlib import Path

    shipped = Path(__file__).resolve().parents[1] / "results" / "selfplay" / "progress.txt"
    printed = dict(re.findall(r"^population (\S+): (\d+) member\(s\)$", shipped.read_text(), re.M))
    chosen = preset.load("selfplay")
    pops = pinning.pinned_populations(chosen, sweep.planned_populations(chosen))
    assert {pop.name: str(len(pop.runs)) for pop in pops} == printed


def test_a_bad_selfplay_game_is_refused_saying_what_a_selfplay_game_is():
    with pytest.raises(ConfigError, match=r"populations\[0\]='dqn-vs-dqn_dog@two': must be a game .*in a self-play "
                                          r"preset 'folder@speed_ratio', e\.g\. dqn-vs-dqn_dog@2\.0"):
        preset.load("selfplay", ["populations=[[dqn-vs-dqn_dog@two]]"])
