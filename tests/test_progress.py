"""The reproduction's progress (dogsheep_marl.report.progress): a line per finished run, the
runs done, and the time left from the sweep's cost model.

The watch reads what the training leaves (each run's results.json) with a clock the test
sets; tests/test_reproduce.py checks the lines of a real smoke reproduction.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dogsheep_marl.provenance import code_hash
from dogsheep_marl.report import progress
from dogsheep_marl.report.sweep import PopulationPlan


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _member(tmp_path, model, algorithm, eta, seed, episodes=1500):
    return {"model": {"name": model, "algorithm": algorithm}, "env": {"speed_ratio": eta}, "seed": seed,
            "run_dir": str(tmp_path / "runs" / model / f"eta{eta}" / f"seed{seed}"),
            "budget": {"train_episodes": episodes}}


def _finish(member: dict, escape=0.8, fraction=0.99, wall=12.0, training=None):
    """Write a member's results.json as its training would (the keys the watch reads)."""
    folder = Path(member["run_dir"])
    folder.mkdir(parents=True, exist_ok=True)
    results = {"grade": {"escape_rate": escape, "fraction_of_oracle": fraction}, "wall_seconds": wall,
               "provenance": {"code_hash": {"training": training or code_hash("training")}}}
    (folder / "results.json").write_text(json.dumps(results))


def _spec(tmp_path, name, populations):
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps({"populations": [{"name": n, "state_dir": str(tmp_path / n), "members": ms}
                                                for n, ms in populations]}))
    return path


def _cost(members):
    plan = PopulationPlan("", members[0]["model"]["algorithm"],
                          [(m["model"]["name"], m["env"]["speed_ratio"], m["seed"]) for m in members],
                          members[0]["budget"]["train_episodes"])
    return plan.cost


def test_a_finished_run_is_one_line_with_its_model_eta_seed_grade_and_time(tmp_path):
    member = progress.Member("ddpg_t", 3.5, 2, tmp_path)
    line = progress.run_line(member, {"grade": {"escape_rate": 0.81234, "fraction_of_oracle": 0.9876}, "wall_seconds": 185})
    assert line == "finished ddpg_t η=3.5 seed 2: escape 0.8123, 98.8% of the oracle, 3 min 05 s"
    assert progress.run_line(member, {"grade": {"escape_rate": 0.5, "fraction_of_oracle": None}, "wall_seconds": 4}) == \
        "finished ddpg_t η=3.5 seed 2: escape 0.5000, — of the oracle, 4 s"
    assert [progress.duration(s) for s in (0, 59.4, 60, 3599, 3600 * 2 + 7 * 60)] == \
        ["0 s", "59 s", "1 min 00 s", "59 min 59 s", "2 h 07 min"]


def test_the_watch_reports_runs_as_their_results_appear_and_estimates_what_is_left(tmp_path, capsys):
    a = [_member(tmp_path, "dqn", "dqn", 2.0, s) for s in (0, 1)]
    b = [_member(tmp_path, "dqn", "dqn", 3.0, 0)]
    c = [_member(tmp_path, "ddpg", "ddpg", 2.0, 0)]
    _finish(c[0])  # finished by this training code before the sweep: done, and its population with it
    _finish(a[1], training="other code")  # stale: trained again, so not done until rewritten
    jobs = progress.read_jobs([_spec(tmp_path, "job0", [("A", a), ("B", b)]), _spec(tmp_path, "job1", [("C", c)])])
    assert [[cost for _, cost, _ in job.populations] for job in jobs] == [[_cost(a), _cost(b)], [_cost(c)]]
    clock = Clock()
    watch = progress.Watch(jobs, clock)
    assert (len(watch.done), watch.total, watch.populations) == (1, 4, (1, 3))
    assert watch.poll() == []

    clock.now = 10.0
    _finish(a[0], escape=0.75, wall=9)
    assert watch.poll() == ["finished dqn η=2 seed 0: escape 0.7500, 99.0% of the oracle, 9 s",
                            f"2/4 runs done, 10 s elapsed, about {progress.duration(_cost(a) - 10 + _cost(b))} left "
                            "(the sweep's cost model)"]
    # Before any population has finished the model's seconds are taken as they are.
    assert _cost(a) > 10 and watch.left(10.0) == pytest.approx(_cost(a) - 10 + _cost(b))

    clock.now = 30.0
    _finish(a[1])  # the stale run rewritten: population A is done, in 30 s
    lines = watch.poll()
    assert lines[0].startswith("finished dqn η=2 seed 1: ") and lines[2].startswith("3/4 runs done, 30 s elapsed")
    assert lines[1] == "population A finished: 2 run(s) in 30 s"  # a line per population trained to its end
    assert watch.populations == (2, 3)
    # Calibrated: B is estimated at what A took against what the model said of A.
    assert watch.left(30.0) == pytest.approx(30.0 / _cost(a) * _cost(b))
    assert watch.left(31.0) == pytest.approx(max(30.0 / _cost(a) * _cost(b) - 1.0, 0.0))

    clock.now = 45.0
    _finish(b[0])
    progress.Printer(watch, bar=False).update()
    out = capsys.readouterr().out.splitlines()
    assert out == ["finished dqn η=3 seed 0: escape 0.8000, 99.0% of the oracle, 12 s",
                   "population B finished: 1 run(s) in 15 s", "4/4 runs done, 45 s elapsed"]
    assert watch.populations == (3, 3) and watch.left(45.0) == 0.0
    assert watch.poll() == []  # each run is reported once


def test_a_results_file_that_cannot_be_read_yet_is_not_a_finished_run(tmp_path):
    a = [_member(tmp_path, "dqn", "dqn", 2.0, 0)]
    watch = progress.Watch(progress.read_jobs([_spec(tmp_path, "job0", [("A", a)])]), Clock())
    folder = tmp_path / "runs" / "dqn" / "eta2.0" / "seed0"
    folder.mkdir(parents=True)
    (folder / "results.json").write_text('{"grade": ')
    assert watch.poll() == [] and not watch.done
    _finish(a[0])
    assert len(watch.poll()) == 3 and watch.populations == (1, 1)  # the run, its population, the overall line
