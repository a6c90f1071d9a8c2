"""The algorithm table's cost constants: CPU seconds per population step, by learner and population size.

For each row of the ``algorithms`` preset (``configs/reproduce/algorithms.yaml``: its model
config and overrides) and each population size M, it trains an M-member population (seeds
0..M-1, speed ratios cycling over 1.5 … 4.5) for ``--episodes`` episodes per member, no
evaluations, and prints the frames stepped, the process's CPU seconds and wall seconds,
and CPU milliseconds per step. Two sizes give the model's two constants: the step's fixed
part and its part per member (``dogsheep_marl.report.sweep.COST_MODEL``). CPU time, not
wall, is what the constants take: on a shared machine a process's wall time counts the
others' work too.

Run: ``python benchmarks/algorithm_costs.py --rows dqn ddpg td3 sac ppo ppo_continuous --members 7 21
--episodes 40`` (docs/algorithms.md: the numbers it gave).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import torch

from dogsheep_marl.report import preset, sweep
from dogsheep_marl.training.population import Population

ETAS = (1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5)


def measure(chosen: dict, row: str, members: int, episodes: int, folder: str) -> dict:
    """One population's CPU and wall seconds over ``episodes`` episodes per member."""
    cfgs = []
    for i in range(members):
        cfg = sweep.member_config(chosen, folder, row, ETAS[i % len(ETAS)], i)
        cfg["budget"].update(train_episodes=episodes, eval_every=0, select_best=False, checkpoint_every=0)
        cfg["run_dir"] = f"{folder}/{row}/m{members}/{i}"
        cfgs.append(cfg)
    pop = Population(cfgs, state_dir=f"{folder}/{row}/m{members}/state", progress_bar=False)
    cpu, wall = time.process_time(), time.perf_counter()
    pop.train()
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    return {"row": row, "members": members, "frames": pop.frames, "cpu_s": round(cpu, 2), "wall_s": round(wall, 2),
            "cpu_ms_per_step": round(1000 * cpu / pop.frames, 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", nargs="+", default=["dqn", "ddpg", "td3", "sac", "ppo", "ppo_continuous"])
    parser.add_argument("--members", nargs="+", type=int, default=[7, 21])
    parser.add_argument("--episodes", type=int, default=40)
    args = parser.parse_args()
    torch.set_num_threads(1)
    chosen = preset.load("algorithms")
    with tempfile.TemporaryDirectory() as folder:
        for row in args.rows:
            for m in args.members:
                print(json.dumps(measure(chosen, row, m, args.episodes, folder)), flush=True)


if __name__ == "__main__":
    main()
