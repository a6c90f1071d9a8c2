"""DDPG at high speed ratios, with and without a fix: the measured effect, seed by seed.

Trains the paper's DDPG sheep (``configs/model/ddpg.yaml``, 1,500 episodes) at each
``--etas`` × ``--seeds`` as one population per value of the fix, the populations in
parallel processes (one thread each), and grades every run on ``--eval-episodes``
same starts as its oracle. Prints one row per run: escape rate, fraction of the
oracle, the share of starts where the greedy actor saturates (``|a| > 0.999``),
the share of episodes that time out, and the training frames (a run that learned
to wait takes several times the others'). The fix here is
``model.preactivation_penalty`` (λ of ``λ·z²`` on the actor's pre-tanh output ``z``,
``docs/training.md``); ``--key`` names another model key to compare instead.

Run: ``python benchmarks/ddpg_fixes.py [--etas 3.5 4] [--seeds 0 1 2 3 4] [--values 0 0.01]
[--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import tempfile
import time
from pathlib import Path

import torch


def train(args) -> list[dict]:
    key, value, etas, seeds, eval_episodes, root = args
    from hydra import compose, initialize_config_dir

    from dogsheep_marl.resources import config_dir
    from dogsheep_marl.training.population import train_population

    torch.set_num_threads(1)
    cfgs = []
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        for eta in etas:
            for seed in seeds:
                cfgs.append(compose(config_name="ddpg", overrides=[
                    f"run_dir={root}/{key}_{value}/eta{eta}/seed{seed}", f"env.speed_ratio={eta}", f"seed={seed}",
                    f"model.{key}={value}", f"budget.eval_episodes={eval_episodes}", "budget.resolution_error=false",
                    "logger=none", "logger.progress_bar=false"]))
    start = time.perf_counter()
    results = train_population(cfgs, f"{root}/{key}_{value}/state")
    seconds = time.perf_counter() - start
    rows = []
    for r in results:
        g = r["grade"]
        rows.append({key: value, "speed_ratio": r["speed_ratio"], "seed": r["seed"], "escape_rate": g["escape_rate"],
                     "fraction_of_oracle": g["fraction_of_oracle"], "saturation_rate": g["saturation_rate"],
                     "truncation_rate": g["truncation_rate"], "train_frames": r["train_frames"],
                     "population_seconds": seconds})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--etas", type=float, nargs="+", default=[3.5, 4.0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--key", default="preactivation_penalty")
    parser.add_argument("--values", nargs="+", default=["0.0", "0.01"])
    parser.add_argument("--eval-episodes", type=int, default=10_000)
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        jobs = [(args.key, v, args.etas, args.seeds, args.eval_episodes, root) for v in args.values]
        with multiprocessing.get_context("spawn").Pool(len(jobs)) as pool:
            rows = [row for part in pool.map(train, jobs) for row in part]
    print(f"| {args.key} | η | seed | escape | of the oracle | saturated | timed out | frames |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[args.key]} | {r['speed_ratio']:g} | {r['seed']} | {r['escape_rate']:.4f} | "
              f"{r['fraction_of_oracle']:.1%} | {r['saturation_rate']:.1%} | {r['truncation_rate']:.1%} | "
              f"{r['train_frames']:,} |")
    for v in args.values:
        mine = [r for r in rows if r[args.key] == v]
        worst = min(r["fraction_of_oracle"] for r in mine)
        print(f"{args.key}={v}: mean {sum(r['fraction_of_oracle'] for r in mine) / len(mine):.1%} of the oracle, "
              f"worst {worst:.1%}, {sum(r['fraction_of_oracle'] >= 0.95 for r in mine)}/{len(mine)} at >= 95%; "
              f"population {mine[0]['population_seconds']:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
