"""The one-command reproduction (train/reproduce.py, dogsheep_marl.report).

The smoke preset runs end to end once per module (tiny runs: it shows the
machinery works, not the paper's results); the other tests read what it left.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl import evaluation
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog, make_policy
from dogsheep_marl.report import algorithm_preset, claims, collect, figures, preset, selfplay_preset, ship, sweep
from dogsheep_marl.report.evaluations import REFERENCES
from dogsheep_marl.resources import config_dir, train_script
from dogsheep_marl.report.report import REFERENCE_LABELS, build, label
from dogsheep_marl.training import evaluate_checkpoint, load_policy, train
from dogsheep_marl.training.loop import finished_results
from dogsheep_marl.training.config import resolve_config

from entry import reproduce_main

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
FIGURES = ("fig2_escape_set.png", "fig6_table2.png", "fig7_trajectories.png", "fig8_improvement.png")


_reproduce_main = reproduce_main


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    root = tmp_path_factory.mktemp("smoke")
    runs, out = root / "runs", root / "results"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert _reproduce_main()(["smoke", "--runs", str(runs), "--out", str(out)]) == 0
    (root / "printed.txt").write_text(printed.getvalue())  # what it printed: tests read it
    return runs, out, preset.load("smoke")


# -- the smoke preset, end to end ---------------------------------------------------------------
def test_the_smoke_preset_trains_every_planned_run_and_writes_the_report(smoke):
    runs, out, chosen = smoke
    for model, eta, seed in sweep.planned_runs(chosen):
        results = json.loads((sweep.run_dir(runs, model, eta, seed) / "results.json").read_text())
        assert (results["model"], results["speed_ratio"], results["seed"]) == (model, eta, seed)
        assert results["train_episodes"] == 10
    text = (out / "report.md").read_text()
    assert "Missing runs" not in text
    for name in FIGURES:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({name})" in text
    for model in chosen["table"]["models"]:
        assert f"| {label(model)} | 0 |" in text
    assert len(json.loads((out / "claims.json").read_text())) == 5
    timings = json.loads((runs / "timings.json").read_text())
    assert len(timings[-1]["sweeps"]) == 1 and timings[-1]["sweeps"][0]["runs"] == len(sweep.planned_runs(chosen))


def test_the_smoke_preset_prints_a_line_per_run_as_it_finishes_and_the_runs_done(smoke):
    runs, out, chosen = smoke
    printed = (runs.parent / "printed.txt").read_text().splitlines()
    planned = sweep.planned_runs(chosen)
    for model, eta, seed in planned:
        results = json.loads((sweep.run_dir(runs, model, eta, seed) / "results.json").read_text())
        line = (f"finished {model} η={eta:g} seed {seed}: escape {results['grade']['escape_rate']:.4f}, "
                f"{results['grade']['fraction_of_oracle']:.1%} of the oracle, ")
        assert sum(p.startswith(line) for p in printed) == 1, line
    overall = [p for p in printed if re.fullmatch(r"\d+/\d+ runs done, .* elapsed(, about .* left \(the sweep's cost model\))?", p)]
    assert overall and overall[-1].startswith(f"{len(planned)}/{len(planned)} runs done")
    assert all(p.endswith("left (the sweep's cost model)") for p in overall[:-1])


def test_a_folder_with_a_run_of_another_model_builds_a_report(smoke, tmp_path):
    """The report reads each run's model and algorithm: a TD3 run (not one of the paper's five)
    beside the smoke runs is tabulated, labelled and shipped like them."""
    runs, _, _ = smoke
    mine = tmp_path / "runs"
    shutil.copytree(runs, mine)  # with its cached grades
    chosen = preset.load("smoke", ["table.models=[dqn,td3]", "ship_checkpoints=true"])
    train(sweep.member_config(chosen, mine, "td3", 2.0, 0))
    path = build(chosen, mine, tmp_path / "out")
    rows = {r["model"]: r for r in collect.read_csv(tmp_path / "out" / "runs.csv")}
    assert set(rows) == {"dqn", "dqn_a", "td3"} and rows["td3"]["algorithm"] == "ddpg"
    text = path.read_text()
    assert "| TD3 | 0 |" in text and "Missing runs" not in text and re.search(r"TD3 \d+ s \(1 runs\)", text)
    td3 = next(r for r in collect.read_csv(tmp_path / "out" / "table2.csv") if r["label"] == "TD3")
    continuous = next(r for r in collect.read_csv(tmp_path / "out" / "table2.csv")
                      if r["label"] == REFERENCE_LABELS["oracle_continuous"])
    assert float(td3["oracle"]) == float(continuous["escape_mean"])  # its ceiling: the continuous oracle's
    assert (tmp_path / "out" / "checkpoints" / "td3_eta2_seed0.pt").is_file()


def _processes() -> dict[int, tuple[int, str, str]]:
    """pid -> (parent pid, start time, state) of every process, read from /proc."""
    table = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2:].split()  # from field 3, the state, on
            table[int(entry)] = (int(fields[1]), fields[19], fields[0])
    return table


def _descendants(root: int) -> dict[int, str]:
    """pid -> start time of every process below ``root``."""
    table, found, todo = _processes(), {}, [root]
    while todo:
        parent = todo.pop()
        for pid, (ppid, start, _) in table.items():
            if ppid == parent and pid not in found:
                found[pid] = start
                todo.append(pid)
    return found


def _alive(processes: dict[int, str]) -> list[int]:
    table = _processes()
    return [pid for pid, start in processes.items() if pid in table and table[pid][1] == start and table[pid][2] != "Z"]


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads the process table from /proc (Linux)")
def test_a_terminated_reproduction_ends_its_training_workers(tmp_path):
    """SIGTERM to train/reproduce.py ends the multirun and its joblib workers (two jobs: n_jobs=2)."""
    cmd = [sys.executable, str(train_script("reproduce")), "smoke", "n_jobs=2",
           "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    seen: dict[int, str] = {}
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            below = _descendants(proc.pid)
            seen.update(below)
            workers = [pid for pid in below if _processes().get(pid, (0,))[0] != proc.pid]  # the multirun's children
            if workers:
                break
            time.sleep(0.2)
        assert proc.poll() is None and workers, "the multirun's workers never started"
        time.sleep(1.0)
        seen.update(_descendants(proc.pid))
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 128 + signal.SIGTERM
        assert "stopped by SIGTERM" in proc.stderr.read()
        deadline = time.monotonic() + 5  # a process sent SIGKILL is gone within moments
        while _alive(seen) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(seen), f"processes of the reproduction left running: {_alive(seen)}"
    finally:
        for pid in _alive(seen) + ([proc.pid] if proc.poll() is None else []):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_runs_csv_holds_every_run_with_its_grade(smoke):
    runs, out, chosen = smoke
    rows = collect.read_csv(out / "runs.csv")
    assert sorted((r["model"], float(r["speed_ratio"]), int(r["seed"])) for r in rows) == sorted(sweep.planned_runs(chosen))
    large = chosen["evaluation"]["large_episodes"]
    for row in rows:
        assert not Path(row["run_dir"]).is_absolute()
        ckpt = runs / row["run_dir"] / "checkpoint.pt"
        saved = json.loads((runs / row["run_dir"] / "results.json").read_text())
        assert int(row["episodes"]) == large
        assert float(row["escape_rate"]) == evaluate_checkpoint(str(ckpt), large, 0)["escape_rate"]
        # The paper's figure is the prefix of the same protocol starts, and so is the run's own grade.
        assert float(row["paper_escape_rate"]) == evaluate_checkpoint(str(ckpt), int(row["paper_episodes"]), 0)["escape_rate"]
        assert saved["grade"]["escape_rate"] == evaluate_checkpoint(str(ckpt), saved["grade"]["episodes"], 0)["escape_rate"]
        # One grade everywhere: the regret and fraction of the CSV are those of the same starts' pairs.
        assert float(row["fraction_of_oracle"]) == pytest.approx(float(row["escape_rate"]) / float(row["oracle_escape_rate"]))
        assert float(row["regret_points_low"]) <= float(row["regret_points"]) <= float(row["regret_points_high"])
        assert row["git_commit"] and row["grade_code"] and row["training_code"]


def test_table2_lists_every_model_and_reference_sheep(smoke):
    runs, out, chosen = smoke
    table = collect.read_csv(out / "table2.csv")
    labels = [r["label"] for r in table]
    assert labels == [label(m) for m in chosen["table"]["models"]] + [REFERENCE_LABELS[n] for n in REFERENCES]
    straight = next(r for r in table if r["label"] == REFERENCE_LABELS["straight"])
    params = GameParams(sheep_action="continuous")
    direct = evaluation.evaluate(make_policy("straight", params), ScriptedDog(params), params,
                                 chosen["evaluation"]["large_episodes"], 0)
    assert float(straight["escape_mean"]) == direct["escape_rate"]
    assert float(straight["reward_mean"]) == pytest.approx(direct["mean_return"])
    oracle = next(r for r in table if r["label"] == REFERENCE_LABELS["oracle_continuous"])
    assert float(oracle["regret_points_mean"]) == 0 and float(oracle["fraction_of_oracle_mean"]) == 1


def _one_run_config(runs, chosen, model, eta, seed):
    algorithm = "ddpg" if model in ("ddpg", "ddpg_t", "td3") else "dqn"  # the training script's config
    overrides = [*sweep.run_overrides(chosen, algorithm, runs), f"model={model}", f"seed={seed}", f"env.speed_ratio={eta}"]
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config_name=algorithm, overrides=overrides)


def test_a_rerun_skips_finished_runs_and_a_changed_config_is_not_skipped(smoke, capsys):
    runs, out, chosen = smoke
    model, eta, seed = sweep.planned_runs(chosen)[0]
    path = sweep.run_dir(runs, model, eta, seed) / "results.json"
    before = path.read_bytes()
    cfg = _one_run_config(runs, chosen, model, eta, seed)
    results = train(cfg)
    assert "already finished with this config" in capsys.readouterr().out
    assert results == json.loads(before) and path.read_bytes() == before
    same, _ = resolve_config(cfg)
    assert finished_results(same) == results
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        other = compose(config_name="dqn", overrides=[*sweep.run_overrides(chosen, "dqn", runs), f"model={model}",
                                                      f"seed={seed}", f"env.speed_ratio={eta}", "budget.train_episodes=11"])
    assert finished_results(resolve_config(other)[0]) is None


def test_fig7_trajectories_end_as_the_canonical_evaluation_says(smoke):
    params = GameParams(sheep_action="continuous")
    from dogsheep_marl.analysis.oracle import solve

    starts = figures.figure7_starts(params, solve(params), 2)
    sheep = make_policy("straight", params)
    outcomes = evaluation.play(sheep, ScriptedDog(params), params, starts)["outcome"]
    for i, start in enumerate(zip(*starts)):
        path = figures.trajectory(sheep, ScriptedDog(params), params, start)
        assert (path["rs"][0], path["theta_s"][0], path["theta_d"][0]) == tuple(float(v) for v in start)
        assert path["outcome"] == outcomes[i] == 1  # chosen where the straight sheep is caught
        assert len(path["rs"]) - 1 == evaluation.play(sheep, ScriptedDog(params), params,
                                                      tuple(np.array([v]) for v in start))["length"][0]


# -- checkpoints --------------------------------------------------------------------------------
def _strip_first_run(smoke, tmp_path):
    """The smoke sweep's first run, stripped into ``tmp_path``: (its run folder, the shipped file)."""
    runs, out, chosen = smoke
    model, eta, seed = sweep.planned_runs(chosen)[0]
    folder = sweep.run_dir(runs, model, eta, seed)
    target = tmp_path / ship.shipped_name(model, eta, seed)
    ship.strip_checkpoint(folder / "checkpoint.pt", target, json.loads((folder / "results.json").read_text()),
                          "dqn/eta2.0/seed0")
    return folder, target


def test_a_stripped_checkpoint_is_small_and_acts_like_the_original(smoke, tmp_path):
    folder, target = _strip_first_run(smoke, tmp_path)
    assert target.name == "dqn_eta2_seed0.pt"
    assert target.stat().st_size < 100_000 and target.stat().st_size <= (folder / "checkpoint.pt").stat().st_size * 1.5
    obs = np.random.default_rng(0).random((64, 7), dtype=np.float32)
    assert np.array_equal(load_policy(str(target))(obs), load_policy(str(folder / "checkpoint.pt"))(obs))
    assert torch.load(target, weights_only=True)["config"]["run_dir"] == "dqn/eta2.0/seed0"  # no machine path


def test_a_regraded_shipped_checkpoint_records_its_new_grade_and_keeps_its_weights(smoke, tmp_path):
    folder, target = _strip_first_run(smoke, tmp_path)
    before = torch.load(target, weights_only=True)
    g = ship.regrade_checkpoint(target, 700)
    after = torch.load(target, weights_only=True)
    assert after["trained"] == dict(before["trained"], eval_episodes=700, eval_escape_rate=g["escape_rate"])
    assert all(torch.equal(after["policy"]["state_dict"][k], v) for k, v in before["policy"]["state_dict"].items())
    assert evaluate_checkpoint(str(target), 700, before["trained"]["eval_seed"])["escape_rate"] == g["escape_rate"]
    with pytest.raises(ValueError, match="not a shipped one"):
        ship.regrade_checkpoint(folder / "checkpoint.pt", 700)


def test_the_report_writes_only_under_out(smoke):
    runs, out, chosen = smoke
    assert not chosen["ship_checkpoints"] or (out / "checkpoints").is_dir()
    written = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert {"report.md", "runs.csv", "table2.csv", "fig8.csv", "fixed_angles.csv", "claims.json"} <= written


SHIPPED = sorted((REPO / "results" / "paper" / "checkpoints").glob("*.pt")) + \
    sorted((REPO / "results" / "eta4.5" / "checkpoints").glob("*.pt")) + \
    sorted((REPO / "results" / "fine_dqn" / "checkpoints").glob("*.pt"))  # docs/training.md: DDPG at 4.5, DQN on 181
IN_CI = re.compile(r"_eta(2|4\.5)_seed0\.pt$")  # CI re-evaluates these; DOGSHEEP_ALL_SHIPPED=1 every one


@pytest.mark.skipif(not SHIPPED, reason="no shipped checkpoints in results/paper/checkpoints/ (train/reproduce.py paper writes them)")
@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_the_shipped_checkpoints_load_and_evaluate_as_reported(path):
    if not IN_CI.search(path.name) and os.environ.get("DOGSHEEP_ALL_SHIPPED") != "1":
        pytest.skip("DOGSHEEP_ALL_SHIPPED=1 checks every shipped checkpoint; CI checks each model's at eta 2, seed 0")
    policy = load_policy(str(path))
    trained = torch.load(path, weights_only=True)["trained"]
    weights = sum(v.numel() for v in policy.network.state_dict().values())
    assert policy.agent == "sheep" and path.stat().st_size < 50_000 + 4 * weights  # the weights, no replay
    result = evaluate_checkpoint(str(path), trained["eval_episodes"], trained["eval_seed"])
    assert result["escape_rate"] == trained["eval_escape_rate"]


# -- presets, sweeps and statistics -------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "overrides", "message"),
    [
        ("nope", [], r"unknown preset 'nope'; available: \['algorithms', 'knife_edge', 'paper', 'quick', 'selfplay', 'selfplay_smoke', 'smoke'\]"),
        ("smoke", ["n_jobs=0"], r"n_jobs=0"),
        ("smoke", ["table.models=[dqn,cat]"], r"table\.models"),
        ("smoke", ["improvement.speed_ratios=[0.5]"], r"improvement\.speed_ratios"),
        ("smoke", ["launcher=moon"], r"launcher='moon'.*\['local', 'slurm'\]"),
        ("smoke", ["colour=blue"], r"unknown \['colour'\]"),
        ("smoke", ["n_jobs"], r"key=value"),
    ],
)
def test_bad_presets_and_overrides_are_refused_clearly(name, overrides, message):
    with pytest.raises(ValueError, match=message):
        preset.load(name, overrides)


def test_the_command_turns_a_bad_preset_into_a_one_line_error():
    with pytest.raises(SystemExit, match="error: unknown preset 'papr'"):
        _reproduce_main()(["papr"])


def test_every_planned_run_is_in_exactly_one_population_and_one_process():
    planned = {}  # preset -> its populations (planning composes a run config per model: once)
    for name in preset.available():
        chosen = preset.load(name)
        if algorithm_preset.is_algorithms(chosen) or selfplay_preset.is_selfplay(chosen):
            continue  # their plans: tests/test_algorithms.py, tests/test_selfplay_reproduce.py
        runs = sweep.planned_runs(chosen)
        table, fig8 = chosen["table"], chosen["improvement"]
        wanted = {(m, table["speed_ratio"], s) for m in table["models"] for s in table["seeds"]}
        wanted |= {(m, eta, s) for m in fig8["models"] for eta in fig8["speed_ratios"] for s in fig8["seeds"]}
        assert len(runs) == len(set(runs)) and set(runs) == wanted
        kinds = {}  # model -> (algorithm, action set), as its run config composes them
        for m in {m for m, _, _ in runs}:
            cfg = _one_run_config(Path("/r"), chosen, m, 2.0, 0)
            kinds[m] = (cfg.model.algorithm, cfg.env.sheep_action)
        planned[name] = sweep.planned_populations(chosen)
        for n_jobs in (1, 2, 3, 8):
            jobs = sweep.packs(planned[name], n_jobs)
            packed = [run for job in jobs for pop in job for run in pop.runs]
            assert sorted(packed) == sorted(runs) and 1 <= len(jobs) <= n_jobs
            for pop in (p for job in jobs for p in job):  # one algorithm and action set per population
                assert len({kinds[m] for m, _, _ in pop.runs}) == 1
    paper = preset.load("paper")
    pops = planned["paper"]
    # DDPG-T's learner config differs from DDPG's (its pre-activation penalty), so it trains apart.
    assert [p.name for p in pops] == ["dqn-attenuated", "dqn-fixed", "ddpg-continuous", "ddpg-continuous-ddpg_t"]
    assert [len(p.runs) for p in pops] == [35, 5, 30, 5]  # 5 seeds: 75 runs
    for pop in pops:  # one learner config per population: the trainer refuses members that differ
        learners = [sweep.member_config(paper, Path("/r"), m, 2.0, 0)["model"] for m in {m for m, _, _ in pop.runs}]
        assert all({k: v for k, v in x.items() if k != "name"} == {k: v for k, v in learners[0].items() if k != "name"}
                   for x in learners)
    assert len(sweep.packs(pops, 8)) == 8  # split to fill the processes
    cmd = sweep.command([Path("/r/populations/job0.json"), Path("/r/populations/job1.json")], paper, Path("/r"))
    assert cmd[2:5] == ["--multirun", "hydra/launcher=local", "hydra.launcher.n_jobs=2"]
    assert cmd[-1] == "spec=/r/populations/job0.json,/r/populations/job1.json"
    with pytest.raises(ValueError, match="runs folder"):
        sweep.command([Path("runs/with space/job0.json")], paper, Path("runs/with space"))
    member = sweep.member_config(paper, Path("/r"), "dqn_t", 2.0, 1)
    assert member["run_dir"] == "/r/dqn_t/eta2.0/seed1" and member["resume"] and member["trainer"] == "population"


def test_seed_summary_is_every_seed_and_their_range():
    s = collect.seed_summary([0.1, 0.3, 0.2])
    assert s["n"] == 3 and s["mean"] == pytest.approx(0.2) and s["values"] == [0.1, 0.3, 0.2]
    assert (s["low"], s["high"]) == (0.1, 0.3)  # the range: never outside the values' own range
    assert collect.seed_summary([0.5]) == {"values": [0.5], "mean": 0.5, "low": 0.5, "high": 0.5, "n": 1}


def _seeds(*values):
    return collect.seed_summary(values)


def test_verdicts_need_every_seed_to_agree_and_five_seeds():
    five_low, five_high = _seeds(0.80, 0.81, 0.80, 0.82, 0.81), _seeds(0.86, 0.88, 0.87, 0.88, 0.89)
    assert claims.compare(five_high, five_low) == "above" and claims.compare(five_low, five_high) == "below"
    overlapping = _seeds(0.80, 0.87, 0.80, 0.82, 0.81)
    assert claims.compare(overlapping, five_high) == "not resolved"
    three = _seeds(0.80, 0.81, 0.80)
    assert claims.compare(three, five_high) == "not resolved"  # fewer than 5 seeds: no verdict
    assert claims.dqn_versus_ddpg(five_low, five_high, 0.81, 0.90)["verdict"] == "does not hold"
    assert claims.dqn_versus_ddpg(five_high, five_low, 0.81, 0.90)["verdict"] == "holds"
    assert claims.dqn_versus_ddpg(three, _seeds(0.86, 0.88, 0.87), 0.90, 0.90)["verdict"] == "not resolved"


def test_claims_give_the_verdict_the_numbers_do():
    lo, mid, hi = (_seeds(*(v + d for d in (0, 0.001, 0.002, 0.003, 0.004))) for v in (0.1, 0.2, 0.3))
    grows = claims.improvement_grows([1.5, 2.0, 2.5], {"DQN": [lo, mid, hi]}, {"DQN": [0.2, 0.3, 0.4]})
    assert grows["verdict"] == "holds" and grows["metric"] == "escape rate"
    falls = claims.improvement_grows([1.5, 2.0, 2.5], {"DQN": [lo, hi, mid]}, {"DQN": [0.2, 0.3, 0.4]})
    assert falls["verdict"] == "does not hold"
    assert "time-out" not in falls["why"]
    waits = claims.improvement_grows([1.5, 2.0, 2.5], {"DDPG": [lo, mid, lo]}, {"DDPG": [0.2, 0.3, 0.4]},
                                     {"DDPG": [0.0, 0.01, 0.42]}, {"DDPG": [0.97]})
    assert "DDPG at η=2.5: 42%" in waits["why"] and "η=2:" not in waits["why"]
    assert "γ = 0.97" in waits["why"] and "0.95" not in waits["why"]  # the discount is read from the runs' config
    dqn = _seeds(0.80, 0.80, 0.81, 0.80, 0.79)
    margin = claims.improvement_over_baselines({"DQN": dqn}, {"straight": 0.64, "random": 0.50}, 0.90)
    assert margin["verdict"] == "does not hold"  # over the straight sheep, in both units
    assert "over the straight sheep: does not hold (in points: does not hold" in margin["evidence"][-1]
    assert "No sheep can gain 40 points over the straight sheep" in margin["why"]
    both = claims.improvement_over_baselines({"DQN": dqn}, {"straight": 0.30, "random": 0.20}, 0.90)
    assert both["verdict"] == "holds"
    few = claims.improvement_over_baselines({"DQN": _seeds(0.8, 0.8)}, {"straight": 0.30, "random": 0.20}, 0.90)
    assert few["verdict"] == "not resolved"
    assert claims.refined_beat_ablations({"DQN": dqn}, {"DQN-T": _seeds(0.70, 0.71, 0.69, 0.70, 0.72)}, {})["verdict"] == "holds"
    fixed = {"attenuated": 0.81, "fixed π/6": 0.82, "fixed π/4": 0.80, "fixed π/3": 0.78}
    att = claims.attenuation_versus_timeout(dqn, _seeds(0.80, 0.80, 0.81, 0.80, 0.79), _seeds(0.7, 0.7, 0.7, 0.7, 0.7), fixed)
    assert att["verdict"] == "holds" and "best fixed angle (fixed π/6)" in att["why"]
