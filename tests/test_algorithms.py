"""The algorithm table (train/reproduce.py algorithms; dogsheep_marl.report.algorithms).

A tiny variant of the preset (one η, one seed, a few episodes, tiny imitation) runs
end to end once per module: every learner row and every imitation row trains, the
report is written with every row, and the shipped checkpoints grade. The other tests
read what it left, or check the preset's refusals and the report's reading of runs.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import pytest
import torch

from dogsheep_marl import cli, grade
from dogsheep_marl.analysis import oracle_cache
from dogsheep_marl.provenance import code_hash
from dogsheep_marl.report import algorithm_preset, algorithms, collect, preset, sweep
from dogsheep_marl.report.report import label
from dogsheep_marl.training import load_policy
from entry import reproduce_main

torch.set_num_threads(1)
TINY = ["seeds=[0]", "speed_ratios=[2.0]", "n_jobs=1",
        "training.common=[budget=smoke,budget.train_episodes=6,budget.eval_episodes=50,budget.eval_every=3,"
        "budget.periodic_eval_episodes=50,budget.checkpoint_every=0,logger=none,logger.progress_bar=false,"
        "budget.resolution_error=false]",
        "training.imitation=[imitation.episodes=20,imitation.epochs=1,imitation.dagger_iterations=1,"
        "imitation.dagger_episodes=10,imitation.eval_episodes=50,imitation.resolution_error=false]"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, session_cache_dir):
    root = tmp_path_factory.mktemp("algorithms")
    runs, out = root / "runs", root / "results"
    printed = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(printed):
        mp.setenv(oracle_cache.ENV_VAR, str(session_cache_dir / "oracle"))  # before the per-test fixture sets it
        assert reproduce_main()(["algorithms", *TINY, "--runs", str(runs), "--out", str(out)]) == 0
    return runs, out, preset.load("algorithms", TINY), printed.getvalue()


def test_the_tiny_table_trains_every_row_and_reports_each(tiny):
    runs, out, chosen, printed = tiny
    text = (out / "report.md").read_text()
    assert "Missing runs" not in text
    rows = [*chosen["learners"], *chosen["imitation"]]
    assert len(rows) == 11
    for name in rows:
        assert (sweep.run_dir(runs, name, 2.0, 0) / "results.json").is_file()
        assert f"finished {name} η=2 seed 0" in printed  # a progress line per finished run
        assert f"| {label(name)}" in text
    table = collect.read_csv(out / "table.csv")
    assert {r["row"] for r in table} == set(rows)
    assert (out / "learning_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for r in table:  # every fraction of the oracle inside its range
        assert 0.0 <= float(r["fraction_low"]) <= float(r["fraction_high"]) <= 1.0
    every = collect.read_csv(out / "runs.csv")
    rl = {r["row"]: r for r in every if r["kind"] == "rl"}
    assert rl["td3"]["algorithm"] == "ddpg" and rl["dqn_181"]["action_set"] == "discrete"
    for r in every:  # each run names its commit and the code that trained it (an imitation's: its own group)
        assert r["git_commit"] and r["grade_code"] == code_hash("grade")[:12]
        assert r["training_code"] == code_hash("training" if r["kind"] == "rl" else "imitation")[:12]
    verdicts = json.loads((out / "claims.json").read_text())
    assert all(v["verdict"] == "not resolved" for v in verdicts)  # one seed decides nothing


def test_every_row_budget_is_stated_and_a_cut_one_says_so(tiny):
    _, out, _, _ = tiny
    text = (out / "report.md").read_text()
    budgets = text.split("## Budgets")[1].split("##")[0]
    assert budgets.count("**cut** from the paper's 1,500") == 7  # every learner row of the tiny table
    assert "not RL" in budgets


def test_each_kind_of_shipped_checkpoint_grades_through_grade_and_the_cli(tiny, tmp_path):
    """A shipped checkpoint of each policy kind (Q-network, actor, PPO's and SAC's policies,
    imitation networks) loads, and ``grade`` and ``dogsheep evaluate`` give its number."""
    _, out, chosen, _ = tiny
    for name in ("dqn", "dqn_181", "ddpg", "sac", "ppo", "ppo_continuous", "bc_dqn", "dagger_ddpg"):
        path = out / "checkpoints" / f"{name}_eta2_seed0.pt"
        policy = load_policy(str(path))
        g = grade(policy, episodes=50, seed=0, resolution_error=False, **policy.params.as_dict())
        assert 0.0 <= g["fraction_of_oracle"] <= 1.0
        report = tmp_path / f"{name}.json"
        assert cli.main(["evaluate", "--sheep", f"checkpoint:{path}", "--episodes", "50", "--quiet",
                         "--json", str(report)]) == 0
        row = next(iter(json.loads(report.read_text())["results"].values()))
        assert row["escape_rate"] == g["escape_rate"]


def test_the_report_reads_rows_from_the_runs_even_one_the_code_never_lists(tiny, tmp_path):
    """A run of a row the preset does not have (TD3's run, renamed) is reported from its own files."""
    runs, _, chosen, _ = tiny
    mine = tmp_path / "runs"
    shutil.copytree(runs, mine)
    source, target = sweep.run_dir(mine, "td3", 2.0, 0), sweep.run_dir(mine, "twin_delayed", 2.0, 0)
    shutil.copytree(source, target)
    results = json.loads((target / "results.json").read_text())
    results["model"] = "twin_delayed"
    (target / "results.json").write_text(json.dumps(results))
    path = algorithms.build(chosen, mine, tmp_path / "out")
    assert "| TWIN-DELAYED | continuous |" in path.read_text()
    assert "twin_delayed" in {r["row"] for r in collect.read_csv(tmp_path / "out" / "table.csv")}


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["learners.cat={model: cat, overrides: []}"], r"learners\.cat\.model='cat'.*configs/model/.*'dqn'"),
        (["speed_ratios=[2.0,0.5]"], r"speed_ratios=0\.5.*speed ratio > 1"),
        (["seeds=[-1]"], r"seeds=-1.*integer >= 0"),
        (["imitation.bc_dqn.method=copy"], r"imitation\.bc_dqn\.method='copy'.*\['bc', 'dagger'\]"),
        (["imitation.bc_dqn.sheep_action=sideways"], r"imitation\.bc_dqn\.sheep_action='sideways'"),
        (["learners.dqn.colour=blue"], r"unknown \['learners\.dqn\.colour'\]"),
        (["table=1"], r"unknown \['table'\]"),
        (["imitation.bc_dqn.config=ddpg"], r"imitation\.bc_dqn\.config='ddpg'.*imitation config of configs/"),
        (["imitation.bc_dqn.config=imitation_nowhere"], r"imitation\.bc_dqn\.config='imitation_nowhere'"),
    ],
)
def test_bad_algorithm_presets_are_refused_naming_the_key_and_what_is_allowed(overrides, message):
    with pytest.raises(ValueError, match=message):
        preset.load("algorithms", overrides)


def test_the_full_preset_plans_every_row_at_every_eta_and_seed():
    chosen = preset.load("algorithms")
    runs = sweep.planned_runs(chosen) + algorithm_preset.planned_imitation(chosen)
    assert len(runs) == 11 * 7 * 5 and len(set(runs)) == len(runs)
    pops = sweep.planned_populations(chosen)
    jobs = sweep.packs(pops, chosen["n_jobs"])
    packed = sorted(run for job in jobs for pop in job for run in pop.runs)
    assert packed == sorted(runs) and len(jobs) == 2
    assert {pop.kind for pop in pops} == {"population", "imitation"}


def test_a_recipe_row_composes_its_own_config_and_trains_one_run_per_process(tmp_path):
    """``knife_edge``: its ``dagger_fourier`` row composes ``configs/imitation_knife_edge.yaml`` (the
    recipe's keys, then the preset's grade settings) and each of its runs is a population of its
    own, so that the two processes share them; the other rows keep one population per row."""
    chosen = preset.load("knife_edge")
    pops = sweep.planned_populations(chosen)
    recipe = [pop for pop in pops if pop.recipe == "imitation_knife_edge"]
    assert [len(pop.runs) for pop in recipe] == [1] * 5 and {pop.runs[0][2] for pop in recipe} == set(range(5))
    assert [len(pop.runs) for pop in pops if pop.kind == "imitation" and pop.recipe == "imitation"] == [5]
    member = algorithm_preset.imitation_config(chosen, tmp_path, *recipe[0].runs[0])
    im = member["imitation"]
    assert (im["teacher"], im["fourier"], im["features"], im["episodes"]) == ("hold", [256, 8], "relative", 5000)
    assert im["eval_episodes"] == 10000 and member["env"]["speed_ratio"] == 4.5
    plain = algorithm_preset.imitation_config(chosen, tmp_path, "dagger_ddpg", 4.5, 0)["imitation"]
    assert (plain["teacher"], plain["fourier"], plain["episodes"]) == ("oracle", None, 500)
    jobs = sweep.packs(pops, chosen["n_jobs"])
    assert len(jobs) == 2 and all(any(p.recipe != "imitation" for p in job) for job in jobs)


def test_a_row_started_from_an_imitation_row_trains_after_it_from_its_seeds_network(tmp_path):
    """``knife_edge``'s ``ppo_recipe`` (``start_from: dagger_fourier``): each run is a population
    of its own in the second stage, its ``model.init_actor`` the recipe's run of its η and seed
    (break: a shared population, whose members share one ``init_actor``, or a first-stage run
    reading a checkpoint not yet written, fails it)."""
    chosen = preset.load("knife_edge")
    pops = sweep.planned_populations(chosen)
    started = [pop for pop in pops if pop.stage == 1]
    assert sweep.stages(pops) == [0, 1] and [pop.runs for pop in started] == [[("ppo_recipe", 4.5, s)] for s in range(5)]
    assert all(pop.stage == 0 for pop in pops if pop.runs[0][0] != "ppo_recipe")
    for seed in (0, 3):
        model = sweep.member_config(chosen, tmp_path, "ppo_recipe", 4.5, seed)["model"]
        want = sweep.run_dir(tmp_path.resolve(), "dagger_fourier", 4.5, seed) / "checkpoint.pt"
        assert model["init_actor"] == f"checkpoint:{want}" and model["algorithm"] == "ppo_continuous"
    assert sweep.member_config(chosen, tmp_path, "ddpg", 4.5, 0)["model"]["init_actor"] is None
    names = [p.name for p in sweep.write_specs(chosen, tmp_path, 1)]
    assert names == ["stage1-job0.json", "stage1-job1.json"]


@pytest.mark.parametrize("start, message", [
    ("ddpg", r"learners\.ppo_recipe\.start_from.*an imitation row of this preset"),
    ("nope", r"learners\.ppo_recipe\.start_from.*\['dagger_ddpg', 'dagger_fourier'\]"),
])
def test_a_start_from_that_names_no_imitation_row_is_refused(start, message):
    with pytest.raises(ValueError, match=message):
        preset.load("knife_edge", [f"learners.ppo_recipe.start_from={start}"])


def test_a_shipped_config_names_its_start_relative_to_the_runs_folder(tmp_path):
    """``ship.portable_config``: an ``init_actor`` under the runs folder is named relative to it,
    one elsewhere by its file name; the run's own folder replaces its ``run_dir``."""
    from dogsheep_marl.report import ship

    runs = tmp_path / "runs"
    folder = runs / "ppo_recipe" / "eta4.5" / "seed0"
    start = f"checkpoint:{runs / 'dagger_fourier' / 'eta4.5' / 'seed0' / 'checkpoint.pt'}"
    config = {"run_dir": str(folder), "model": {"init_actor": start}}
    out = ship.portable_config(config, "ppo_recipe/eta4.5/seed0", folder)
    assert out == {"run_dir": "ppo_recipe/eta4.5/seed0",
                   "model": {"init_actor": "checkpoint:dagger_fourier/eta4.5/seed0/checkpoint.pt"}}
    elsewhere = ship.portable_config({"model": {"init_actor": "checkpoint:/else/where/sheep.pt"}}, "a/eta2.0/seed0",
                                     folder)
    assert elsewhere["model"]["init_actor"] == "checkpoint:sheep.pt"
    assert ship.portable_config({"model": {"init_actor": None}}, "a", folder)["model"]["init_actor"] is None


REPO_RESULTS = Path(__file__).resolve().parents[1] / "results" / "algorithms"
SHIPPED_ROWS = collect.read_csv(REPO_RESULTS / "runs.csv") if (REPO_RESULTS / "runs.csv").is_file() else []


@pytest.mark.skipif(not SHIPPED_ROWS, reason="no results/algorithms (train/reproduce.py algorithms writes it)")
@pytest.mark.parametrize("row", [r for r in SHIPPED_ROWS if r["speed_ratio"] == "2.0" and r["seed"] == "0"],
                         ids=lambda r: r["row"])
def test_each_shipped_row_at_eta_2_grades_as_its_report_says(row):
    """``results/algorithms``: each row's shipped seed-0 checkpoint at η = 2 loads, and ``grade`` on
    the report's starts gives the escape rate and fraction of the oracle its ``runs.csv`` records."""
    path = REPO_RESULTS / "checkpoints" / f"{row['row']}_eta2_seed0.pt"
    policy = load_policy(str(path))
    assert policy.params.sheep_action == row["action_set"]
    g = grade(policy, episodes=int(row["episodes"]), seed=0, resolution_error=False, **policy.params.as_dict())
    assert g["escape_rate"] == pytest.approx(float(row["escape_rate"]), abs=1e-12)
    assert g["fraction_of_oracle"] == pytest.approx(float(row["fraction_of_oracle"]), abs=1e-12)


def test_the_shipped_checkpoints_hold_no_path_of_the_machine(tiny):
    """Every shipped checkpoint, an imitation run's too, names its run by its folder relative to the
    runs folder, never by the trained machine's path."""
    runs, out, _, _ = tiny
    shipped = sorted((out / "checkpoints").glob("*.pt"))
    assert any(p.name.startswith(("bc_", "dagger_")) for p in shipped)
    for path in shipped:
        config = torch.load(path, weights_only=True)["config"]
        assert not Path(config["run_dir"]).is_absolute(), path.name
        assert str(runs) not in json.dumps(config, default=str), path.name


KNIFE_RESULTS = Path(__file__).resolve().parents[1] / "results" / "knife_edge"
KNIFE_ROWS = collect.read_csv(KNIFE_RESULTS / "runs.csv") if (KNIFE_RESULTS / "runs.csv").is_file() else []


@pytest.mark.skipif(not KNIFE_ROWS, reason="no results/knife_edge (train/reproduce.py knife_edge writes it)")
def test_the_shipped_fourier_imitation_grades_as_its_report_says():
    """``results/knife_edge``: the Fourier recipe's seed-0 checkpoint loads with its Fourier matrix,
    and ``grade`` on the report's 10,000 starts gives the escape rate and fraction of the oracle
    its ``runs.csv`` records (break: a ``B`` lost in shipping, or a network rebuilt without
    ``fourier``, fails it)."""
    row = next(r for r in KNIFE_ROWS if r["row"] == "dagger_fourier" and r["seed"] == "0")
    policy = load_policy(str(KNIFE_RESULTS / "checkpoints" / "dagger_fourier_eta4.5_seed0.pt"))
    assert policy.architecture["fourier"] == [256, 8.0] and policy.architecture["features"] == [0, 1, 2, 3]
    g = grade(policy, episodes=int(row["episodes"]), seed=0, resolution_error=False, **policy.params.as_dict())
    assert g["escape_rate"] == pytest.approx(float(row["escape_rate"]), abs=1e-12)
    assert g["fraction_of_oracle"] == pytest.approx(float(row["fraction_of_oracle"]), abs=1e-12)


def _runs(row: str, fractions, started_from: str = "", kind: str = "rl") -> list:
    from dogsheep_marl.report.algorithm_table import Run

    return [Run(row, kind, "ppo_continuous", "ppo_continuous", "continuous", 4.5, s, 1000, 30000, 60.0,
                {"fraction_of_oracle": f, "truncation_rate": 0.0, "saturation_rate": 0.1}, [], f"{row}/eta4.5/seed{s}",
                (128, 128), {}, "", started_from) for s, f in enumerate(fractions)]


def test_a_learner_started_from_an_imitation_row_is_judged_apart_and_says_so():
    """The knife-edge verdict is given twice, for the learners from their own draws and for those
    started from an imitation network (``start_from``), and the start is named by its row: a
    started learner's fraction is never read as a plain learner's (break: one verdict over both
    fails it)."""
    from dogsheep_marl.report.algorithm_table import rows, start_of

    assert start_of("checkpoint:/x/runs/dagger_fourier/eta4.5/seed3/checkpoint.pt") == "dagger_fourier"
    assert start_of("checkpoint:results/eta4.5/fourier/net.pt") == "net.pt" and start_of(None) == ""
    table = rows(_runs("ddpg", [0.64, 0.65, 0.66, 0.67, 0.65])
                 + _runs("ppo_recipe", [0.95, 0.96, 0.97, 0.96, 0.93], "dagger_fourier")
                 + _runs("dagger_fourier", [0.97] * 5, kind="imitation"))
    claims = {c["claim"]: c["verdict"] for c in algorithms.verdicts(table, [4.5]) if "knife-edge" in c["claim"]}
    assert claims == {
        "at η = 4.5 a continuous learner (DDPG, the best) takes the knife-edge escapes: 90% of the oracle by every seed":
            "does not hold",
        "at η = 4.5 a continuous learner (PPO-RECIPE, the best, its actor started from an imitation network) takes "
        "the knife-edge escapes: 90% of the oracle by every seed": "holds",
        "at η = 4.5 a network told the answer (DAGGER-FOURIER (imitation), the best imitation row) holds the "
        "knife-edge escapes: 90% of the oracle by every seed": "holds"}
    started = next(r for r in table if r.name == "ppo_recipe")
    assert algorithms.started_label(started, table) == "DAGGER-FOURIER (imitation)'s network of its seed"


@pytest.mark.skipif(not any(r["row"] == "ppo_recipe" for r in KNIFE_ROWS), reason="no ppo_recipe in results/knife_edge")
def test_the_shipped_ppo_from_the_recipe_is_a_fine_tune_of_its_seeds_recipe_network():
    """``results/knife_edge``'s ``ppo_recipe`` seed 0: its config names its start relative to the
    runs folder (the recipe's seed-0 run), its network has the recipe's shape and Fourier matrix
    but other weights (PPO moved it: not the start shipped again), and its recorded grade is its
    ``runs.csv`` row's."""
    row = next(r for r in KNIFE_ROWS if r["row"] == "ppo_recipe" and r["seed"] == "0")
    path = KNIFE_RESULTS / "checkpoints" / "ppo_recipe_eta4.5_seed0.pt"
    saved = torch.load(path, weights_only=True)
    assert saved["config"]["model"]["init_actor"] == "checkpoint:dagger_fourier/eta4.5/seed0/checkpoint.pt"
    assert saved["trained"]["eval_escape_rate"] == pytest.approx(float(row["escape_rate"]), abs=1e-12)
    tuned = load_policy(str(path)).network.state_dict()
    start = load_policy(str(KNIFE_RESULTS / "checkpoints" / "dagger_fourier_eta4.5_seed0.pt")).network.state_dict()
    assert tuned.keys() == start.keys()
    buffers = [k for k in start if not k.endswith(("weight", "bias"))]
    assert buffers and all(torch.equal(tuned[k], start[k]) for k in buffers)  # the Fourier matrix
    assert any(not torch.equal(tuned[k], start[k]) for k in start if k not in buffers)
