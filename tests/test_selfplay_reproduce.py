"""The self-play reproduction (train/reproduce.py selfplay; dogsheep_marl.report.selfplay_report).

The smoke preset (``configs/reproduce/selfplay_smoke.yaml``: the DQN pair at η = 2, two seeds,
the schemes and the fixed-deflection sheep, a few episodes) runs end to end once per module;
the tests read what it left: every section of the report written from the runs' own files,
a progress line per run and per population, the shipped dogs and sheep. The others check
the full preset's plan, its refusals, and the report's reading of the curves.
"""

from __future__ import annotations

import contextlib
import io
import json
import re

import pytest
import torch
from test_provenance import MACHINE_PATH

from dogsheep_marl.analysis import oracle_cache
from dogsheep_marl.errors import ConfigError
from dogsheep_marl.report import preset, progress, selfplay_preset, selfplay_report, sweep
from dogsheep_marl.report.selfplay_table import read_runs
from dogsheep_marl.training import load_policy
from entry import reproduce_main

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory, session_cache_dir):
    root = tmp_path_factory.mktemp("selfplay_reproduce")
    runs, out = root / "runs", root / "results"
    printed = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(printed):
        mp.setenv(oracle_cache.ENV_VAR, str(session_cache_dir / "oracle"))
        assert reproduce_main()(["selfplay_smoke", "--runs", str(runs), "--out", str(out)]) == 0
    return runs, out, preset.load("selfplay_smoke"), printed.getvalue()


def test_every_planned_run_trains_and_prints_a_line_per_run_and_per_population(smoke):
    runs, out, chosen, printed = smoke
    planned = selfplay_preset.planned_runs(chosen)
    assert len(planned) == 2 + 2 + 1  # the table's two seeds, two more schemes, the fixed-deflection run
    for folder, eta, seed in planned:
        assert (sweep.run_dir(runs, folder, eta, seed) / "results.json").is_file()
        assert f"finished {folder} η={eta:g} seed {seed}: NashConv" in printed
    for pop in sweep.planned_populations(chosen):
        assert re.search(rf"population {re.escape(pop.name)}(\.\d)? finished: \d+ run\(s\)", printed), pop.name
    assert "5/5 runs done" in printed


def test_the_report_writes_every_section_from_the_runs_own_numbers(smoke):
    runs, out, chosen, _ = smoke
    text = (out / "report.md").read_text()
    assert "Missing runs" not in text
    for heading in ("## Budgets", "## The table per pair and η", "## The schemes at η = 2", "## Cross-play",
                    "## The fixed-deflection dog at η = 2", "## Where a target is missed, and why"):
        assert heading in text
    found, missing = read_runs(runs, selfplay_preset.planned_runs(chosen))
    assert not missing
    table = [r for r in found if r.folder == "dqn-vs-dqn_dog"]
    cells = json.loads((out / "table.json").read_text())
    assert len(cells) == 1 and cells[0]["seeds"] == [0, 1]
    dogs = [r.results["exploitability"]["dog"] for r in table]  # straight from each run's results.json
    assert cells[0]["dog"]["values"] == pytest.approx(dogs)
    assert cells[0]["nash_conv"]["mean"] == pytest.approx(sum(r.results["exploitability"]["nash_conv"] for r in table) / 2)
    mean = cells[0]["dog"]["mean"]
    assert f"{mean:+.2f}" in text
    for scheme in chosen["schemes"]["schemes"]:  # a row per scheme, and the sentence names one
        assert f"| {scheme} |" in text
    assert re.search(r"\*\*(\w+ converged fastest|No scheme converged)\*\*", text)
    for png in ("schemes.png", "curves_dqn-vs-dqn_dog.png", "crossplay/dqn-vs-dqn_dog_eta2/crossplay.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fixed = found[-1]
    best = fixed.results["dog"]["best_response"]["escape_probability"]
    assert f"| 0 | {100 * best:.2f}% |" in text
    if cells[0]["dog_misses"]:  # a miss is said, with its budget and its curve
        assert "`dqn-vs-dqn_dog` at η = 2, the dog" in text and "its budget is 8 episodes" in text


def test_the_cross_play_matrix_is_every_seed_against_every_seed_without_a_machine_path(smoke):
    runs, out, _, _ = smoke
    saved = json.loads((out / "crossplay" / "dqn-vs-dqn_dog_eta2" / "crossplay.json").read_text())
    assert saved["run_dirs"] == ["dqn-vs-dqn_dog/eta2.0/seed0", "dqn-vs-dqn_dog/eta2.0/seed1"]
    assert len(saved["escape_rate"]) == 2 and all(len(row) == 2 for row in saved["escape_rate"])
    assert saved["episodes"] == 200
    for path in out.rglob("*"):
        if path.suffix in (".json", ".csv", ".md"):
            assert not MACHINE_PATH.search(path.read_text()), path


def test_every_run_row_names_the_commit_and_the_self_play_code_that_trained_and_graded_it(smoke):
    from dogsheep_marl.provenance import code_hash
    from dogsheep_marl.report import collect

    _, out, chosen, _ = smoke
    rows = collect.read_csv(out / "runs.csv")
    assert len(rows) == len(selfplay_preset.planned_runs(chosen))
    for row in rows:
        assert row["git_commit"] and row["git_dirty"] in ("True", "False")
        assert row["training_code"] == code_hash("selfplay")[:12] and row["grade_code"] == code_hash("grade")[:12]


def test_the_seed_0_dogs_and_sheep_ship_and_hold_no_path_of_the_machine(smoke):
    runs, out, _, _ = smoke
    for side, agent in (("dogs", "dog"), ("sheep", "sheep")):
        shipped = sorted((out / side).glob("*.pt"))
        assert [p.name for p in shipped] == ["dqn-vs-dqn_dog-alternating_eta2_seed0.pt",
                                             "dqn-vs-dqn_dog-fictitious_eta2_seed0.pt", "dqn-vs-dqn_dog_eta2_seed0.pt",
                                             "dqn_a-vs-dqn_dog-fixed_eta2_seed0.pt"]
        for path in shipped:
            assert load_policy(str(path)).agent == agent
            ckpt = torch.load(path, weights_only=True)
            assert not MACHINE_PATH.search(json.dumps(ckpt["config"])), path
            assert ckpt["config"]["run_dir"].endswith("eta2.0/seed0")


def test_the_full_preset_plans_every_pair_eta_and_seed_and_each_scheme_once():
    chosen = preset.load("selfplay")
    runs = selfplay_preset.planned_runs(chosen)
    assert len(runs) == 2 * 6 * 3 + 2 * 3 + 3 and len(set(runs)) == len(runs)
    assert ("ddpg-vs-ddpg_dog", 3.0, 0) in runs  # the simultaneous scheme's runs are the table's
    pops = sweep.planned_populations(chosen)
    assert [p.name for p in pops] == ["ddpg-vs-ddpg_dog", "dqn-vs-dqn_dog", "ddpg-vs-ddpg_dog-alternating",
                                      "ddpg-vs-ddpg_dog-fictitious", "dqn_a-vs-ddpg_dog-fixed"]
    assert all(p.kind == "selfplay" and p.cost > 0 for p in pops)
    for n_jobs in (1, 2, 3):  # every run in exactly one process
        packed = [run for job in sweep.packs(pops, n_jobs) for pop in job for run in pop.runs]
        assert sorted(packed) == sorted(runs)
    alt = selfplay_preset.member_config(chosen, "runs", "ddpg-vs-ddpg_dog-alternating", 3.0, 1)
    assert alt["selfplay"]["schedule"] == "alternating" and alt["seed"] == 1 and alt["resume"] is True
    fixed = selfplay_preset.member_config(chosen, "runs", "dqn_a-vs-ddpg_dog-fixed", 4.0, 0)
    assert fixed["env"]["sheep_action"] == "fixed" and fixed["env"]["dog_action"] == "continuous"
    for folder, eta, seed in runs:  # graded on 10,000 starts or more, as issue #29 asks
        assert selfplay_preset.member_config(chosen, "runs", folder, eta, seed)["budget"]["eval_episodes"] >= 10_000


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["table.speed_ratios=[0.5]"], r"table\.speed_ratios=0\.5.*speed ratio > 1"),
        (["table.scheme=nope"], r"table\.scheme='nope'.*schemes\.schemes.*simultaneous"),
        (["schemes.pair=cat"], r"schemes\.pair='cat'.*pair of the table"),
        (["table.pairs.x={model: dqn, dog_model: sac, overrides: [], sheep_target: 1}"],
         r"table\.pairs\.x\.dog_model='sac'.*configs/dog_model/.*'ddpg'"),
        (["table.pairs.x={model: cat, dog_model: dqn, overrides: [], sheep_target: 1}"],
         r"table\.pairs\.x\.model='cat'.*configs/model/"),
        (["table.pairs.x={model: dqn, dog_model: dqn, overrides: []}"], r"missing \['table\.pairs\.x\.sheep_target'\]"),
        (["crossplay.speed_ratios=[4.5]"], r"crossplay\.speed_ratios=\[4\.5\].*speed ratios of the table"),
        (["crossplay.episodes=0"], r"crossplay\.episodes=0.*integer >= 1"),
        (["fixed_deflection.target=1.5"], r"fixed_deflection\.target=1\.5.*\(0, 1\)"),
        (["table.dog_target=-1"], r"table\.dog_target=-1.*escape points in \[0, 100\]"),
        (["schemes.schemes.bad=[schedule]"], r"schemes\.schemes\.bad.*Hydra overrides 'key=value'"),
        (["extra=1"], r"unknown \['extra'\]"),
    ],
)
def test_bad_selfplay_presets_are_refused_naming_the_key_and_what_is_allowed(overrides, message):
    with pytest.raises(ConfigError, match=message):
        preset.load("selfplay", overrides)


def test_thescheme_sentence_names_the_scheme_whose_mean_first_reaches_the_target():
    # Two seeds each, points (frames, dog, sheep): fictitious reaches NashConv <= 2.5 first (at 200 frames).
    lines = {"simultaneous": [[(100, 9, 9), (200, 3, 2), (300, 0.4, 1.0)], [(100, 8, 8), (200, 2, 2), (300, 0.2, 0.8)]],
             "fictitious": [[(100, 5, 5), (200, 1, 1), (300, 0.3, 0.5)], [(100, 4, 4), (200, 1, 0.5), (300, 0.1, 0.5)]],
             "alternating": [[(100, 20, 20), (200, 10, 9), (300, 6, 5)], [(100, 19, 20), (200, 9, 9), (300, 5, 5)]]}
    finals = {s: {"nash": c[0][-1][1] + c[0][-1][2], "dog": c[0][-1][1], "sheep": c[0][-1][2]} for s, c in lines.items()}
    text = selfplay_report.scheme_sentence(lines, 2.5, finals)
    assert text.startswith("**fictitious converged fastest**") and "at 200 training frames" in text
    assert "simultaneous at 300" in text and "alternating never did" in text
    never = {"alternating": lines["alternating"]}
    assert selfplay_report.scheme_sentence(never, 2.5, {"alternating": finals["alternating"]}).startswith(
        "**No scheme converged**")


def test_a_selfplay_run_line_gives_both_exploitabilities_and_nashconv(tmp_path):
    member = progress.Member("ddpg-vs-ddpg_dog", 3.0, 1, tmp_path)
    line = progress.run_line(member, {"kind": "selfplay", "wall_seconds": 125,
                                      "exploitability": {"nash_conv": 1.234, "dog": 0.2, "sheep": 1.034}})
    assert line == "finished ddpg-vs-ddpg_dog η=3 seed 1: NashConv +1.23 = dog +0.20 + sheep +1.03 escape points, 2 min 05 s"
