"""Does training in a population change what a run learns? Members against standalone runs.

For each algorithm (DQN, DDPG) at speed ratio 2, the paper's budget (1,500
episodes), seeds 0..N-1, it trains

* ``population``: the N seeds as one N-member population;
* ``standalone``: each seed alone (a one-member population: ``train/dqn.py``);
* ``collector``: each seed with the TorchRL trainer (``trainer=collector``:
  ``Collector``, ``DQNLoss``/``DDPGLoss``), an independent implementation;

and grades every final sheep on the same 10,000 canonical starts. It reports
each group's mean escape rate with the seeds' standard error (sd/√N) and the
difference of means with its standard error. The same mean within the
standard error is what "members are standalone runs" predicts.

Run: ``python benchmarks/population_equivalence.py [--seeds 5] [--algorithms dqn ddpg] [--json out.json]``
(about 10 minutes per algorithm on one core of this project's machine).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl.resources import config_dir
from dogsheep_marl.training.loop import train
from dogsheep_marl.training.population import train_population


def config(primary: str, run_dir: Path, seed: int, *extra: str):
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config_name=primary, overrides=[f"run_dir={run_dir}", f"seed={seed}", "logger=none",
                                                        "logger.progress_bar=false", "budget.resolution_error=false",
                                                        *extra])


def summary(rates: list[float]) -> dict:
    n = len(rates)
    sd = statistics.stdev(rates) if n > 1 else float("nan")
    return {"escape_rates": rates, "mean": statistics.fmean(rates), "sd": sd, "se": sd / math.sqrt(n)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--algorithms", nargs="+", default=["dqn", "ddpg"], choices=["dqn", "ddpg"])
    parser.add_argument("--skip-collector", action="store_true")
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(args.seeds))
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for algorithm in args.algorithms:
            groups, seconds = {}, {}
            start = time.perf_counter()
            members = [config(algorithm, tmp / algorithm / "population" / f"seed{s}", s) for s in seeds]
            groups["population"] = [r["grade"]["escape_rate"] for r in train_population(members, str(tmp / algorithm / "state"))]
            seconds["population"] = time.perf_counter() - start
            start = time.perf_counter()
            groups["standalone"] = [train(config(algorithm, tmp / algorithm / "standalone" / f"seed{s}", s))["grade"]["escape_rate"]
                                    for s in seeds]
            seconds["standalone"] = time.perf_counter() - start
            if not args.skip_collector:
                start = time.perf_counter()
                groups["collector"] = [train(config(algorithm, tmp / algorithm / "collector" / f"seed{s}", s,
                                                    "trainer=collector"))["grade"]["escape_rate"] for s in seeds]
                seconds["collector"] = time.perf_counter() - start
            stats = {name: {**summary(rates), "seconds": seconds[name]} for name, rates in groups.items()}
            base = stats["population"]
            for name, s in stats.items():
                if name != "population":
                    s["difference_from_population"] = s["mean"] - base["mean"]
                    s["difference_se"] = math.hypot(s["se"], base["se"])
            out[algorithm] = stats
            for name, s in stats.items():
                diff = "" if name == "population" else \
                    f"; minus population {s['difference_from_population']:+.4f} ± {s['difference_se']:.4f}"
                print(f"{algorithm} {name}: mean {s['mean']:.4f} ± {s['se']:.4f} (se) over {len(seeds)} seeds "
                      f"{[round(r, 4) for r in s['escape_rates']]}, {s['seconds']:.0f} s{diff}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
