"""A preset's run configs, composed once per family of runs (dogsheep_marl.report.compose).

The spec files a reproduction trains from hold the same configs as composing every run's
overrides through Hydra in one list: for the paper's models, every learner and imitation
row of the algorithm table and every self-play folder, at two speed ratios and two seeds.
"""

from __future__ import annotations

import json

import pytest
from hydra import compose, initialize_config_dir

from dogsheep_marl.report import compose as composing
from dogsheep_marl.report import preset, sweep
from dogsheep_marl.resources import config_dir
from dogsheep_marl.training.config import plain_config


def composed_in_one_list(config_name: str, shared: list[str], own: dict) -> dict:
    """The reference: one Hydra compose of ``shared`` and then each ``key=value`` of ``own``."""
    overrides = [*shared, *(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in own.items())]
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return plain_config(compose(config_name=config_name, overrides=overrides))


REDUCED = {
    "paper": ["improvement.speed_ratios=[2.0,4.5]", "table.seeds=[0,3]", "improvement.seeds=[0,3]", "populations=null"],
    "algorithms": ["speed_ratios=[1.5,4.0]", "seeds=[0,2]", "populations=null"],
    "knife_edge": ["seeds=[0,1,2]"],  # a recipe row's own config (configs/imitation_knife_edge.yaml)
    "selfplay": ["table.speed_ratios=[2.0,3.0]", "table.seeds=[0,1]"],
}


@pytest.mark.parametrize("name", sorted(REDUCED))
def test_every_member_of_the_spec_files_is_the_config_one_compose_gives(tmp_path, monkeypatch, name):
    chosen = preset.load(name, REDUCED[name])
    fast = [json.loads(p.read_text()) for p in sweep.write_specs(chosen, tmp_path / "fast")]
    monkeypatch.setattr(composing, "run_config", composed_in_one_list)
    slow = [json.loads(p.read_text()) for p in sweep.write_specs(chosen, tmp_path / "slow")]
    members = lambda specs: [m for spec in specs for pop in spec["populations"] for m in pop["members"]]  # noqa: E731
    assert len(members(fast)) >= 8
    as_text = lambda specs: json.dumps(specs, sort_keys=False).replace(str(tmp_path / "fast"), "RUNS")  # noqa: E731
    assert as_text(fast) == as_text(slow).replace(str(tmp_path / "slow"), "RUNS")


def test_a_run_s_own_values_do_not_leak_into_the_next_run():
    first = composing.run_config("dqn", ["model=dqn"], {"seed": 7, "env.speed_ratio": 3.5})
    second = composing.run_config("dqn", ["model=dqn"], {"seed": 1, "env.speed_ratio": 2.0})
    assert (first["seed"], first["env"]["speed_ratio"]) == (7, 3.5)
    assert (second["seed"], second["env"]["speed_ratio"]) == (1, 2.0)
    assert second == composed_in_one_list("dqn", ["model=dqn"], {"seed": 1, "env.speed_ratio": 2.0})
