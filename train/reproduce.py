"""Reproduce the paper's experiments with one command: train, evaluate, tabulate, plot.

    python train/reproduce.py smoke                 # the pipeline in under a minute (not a result)
    python train/reproduce.py quick                 # every table and figure at a reduced budget (docs/reproduce.md: its time)
    python train/reproduce.py paper                 # the paper's budget (see docs/reproduce.md for its time)
    python train/reproduce.py paper n_jobs=8        # preset overrides: key=value (configs/reproduce/*.yaml)
    python train/reproduce.py paper --no-train      # the report from the runs finished so far
    python train/reproduce.py algorithms            # the algorithm table: every learner at every η (docs/algorithms.md)
    python train/reproduce.py selfplay              # self-play to the game's value at every η (docs/selfplay.md)
    dogsheep reproduce smoke                        # the same, installed (pip install .), from any folder

Training runs go to ``runs/<preset>/<model>/eta<η>/seed<seed>`` (relative to
the current directory, as is ``results/<preset>``) through Hydra
multiruns of ``train/dqn.py`` and ``train/ddpg.py`` (finished runs are skipped,
killed ones resumed, so rerunning the command continues a killed
reproduction); the report goes to ``results/<preset>/report.md``.

While it trains it prints a line per run as the run finishes (model, η, seed,
escape rate, fraction of the oracle, time) and the runs done out of all, the time
elapsed and an estimate of the time left; on a terminal a progress bar runs across
the populations (``dogsheep_marl.report.progress``). A SIGTERM or Ctrl-C ends the
training's worker processes too, and exits with 128 + the signal's number
(``dogsheep_marl.report.launch``).
"""

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import torch

from dogsheep_marl.atomic import write_json
from dogsheep_marl.report import algorithm_preset, algorithms
from dogsheep_marl.report import preset as presets
from dogsheep_marl.report import report, selfplay_preset, selfplay_report, sweep
from dogsheep_marl.report.launch import Stopped

COMMAND = "python train/reproduce.py"


def parse(argv, prog=None):
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("preset", help=f"one of {presets.available()}")
    parser.add_argument("overrides", nargs="*", help="preset overrides key=value, e.g. n_jobs=1 table.seeds=[0]")
    parser.add_argument("--runs", type=Path, help="training runs folder (default runs/<preset>)")
    parser.add_argument("--out", type=Path, help="report folder (default results/<preset>)")
    parser.add_argument("--no-train", action="store_true", help="only the report, from the runs finished so far")
    return parser.parse_args(argv)


def main(argv=None, command: str = COMMAND) -> int:
    """Train, evaluate and report a preset; ``command`` is how the invocation is recorded
    (``dogsheep reproduce`` runs this with its own name)."""
    args = parse(argv, None if command == COMMAND else command)
    torch.set_num_threads(1)
    try:
        chosen = presets.load(args.preset, args.overrides)
    except presets.ConfigError as err:
        raise SystemExit(f"error: {err}") from None
    runs = (args.runs or Path("runs") / chosen["name"]).resolve()  # the current directory's, never the package's
    out = (args.out or Path("results") / chosen["name"]).resolve()
    invocation = {"command": f"{command} " + shlex.join(sys.argv[1:] if argv is None else argv),
                  "started": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "n_jobs": chosen["n_jobs"]}
    start = time.perf_counter()
    if not args.no_train:
        planned = len(sweep.planned_runs(chosen))
        if algorithm_preset.is_algorithms(chosen):
            planned += len(algorithm_preset.planned_imitation(chosen))
        print(f"training {planned} runs in {runs} (n_jobs={chosen['n_jobs']})", flush=True)
        try:
            invocation["sweeps"] = sweep.run_sweeps(chosen, runs)
        except Stopped as stop:
            print(f"{stop}: training ended, its workers too; the same command resumes it", file=sys.stderr, flush=True)
            return 128 + stop.signum
    invocation["train_wall_seconds"] = time.perf_counter() - start
    timings_path = runs / report.TIMINGS
    history = json.loads(timings_path.read_text()) if timings_path.is_file() else []
    write_json(timings_path, history + [invocation])
    builder = (selfplay_report if selfplay_preset.is_selfplay(chosen) else
               algorithms if algorithm_preset.is_algorithms(chosen) else report)
    path = builder.build(chosen, runs, out)
    invocation["report_wall_seconds"] = time.perf_counter() - start - invocation["train_wall_seconds"]
    write_json(timings_path, history + [invocation])
    print(f"wrote {path} in {time.perf_counter() - start:.0f} s "
          f"(training {invocation['train_wall_seconds']:.0f} s, report {invocation['report_wall_seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
