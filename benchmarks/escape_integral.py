"""Seconds per DP integral (the oracle's escape probability over the spawn), one run.

Every solve's escape probability integrates its margin table over the spawn by the midpoint
rule on 2048 × 2048 uniforms (``MarginTables.escape_probability``). A self-play grading pays it
once per new solve (the dog's best response, the sheep's best dog), so in small games it costs
more than the solve itself. Both sides below compute the same margins, to the bit (checked here
and in ``tests/test_oracle.py``):

* ``every point``: the margins interpolated at every integration point, chunk by chunk (the
  integral before ``LayerGrid.product_stencil``);
* ``product``: ``escape_probability`` itself, the grid's product stencil on each chunk of rows.

Run: ``python benchmarks/escape_integral.py [--repeats 5]`` (one thread). It solves the
oracle at the default resolution for η = 2 in the attenuated and the continuous sets, both
spawns (cached after the first run).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from dogsheep_marl import rules
from dogsheep_marl.analysis.oracle import solve
from dogsheep_marl.analysis.oracle_solver import POINTS_PER_CHUNK
from dogsheep_marl.ops import NUMPY
from dogsheep_marl.params import GameParams

N = 2048


def every_point(solution, spawn: str) -> np.ndarray:
    p = solution.params.replace(sheep_spawn=spawn)
    u = (np.arange(N) + 0.5) / N
    rows = max(1, POINTS_PER_CHUNK // N)
    parts = []
    for start in range(0, N, rows):
        rs, theta_s, theta_d = rules.start_from_uniforms(u[start:start + rows, None], u[None, :], 0.5, p, NUMPY)
        parts.append(solution.value(rs, rules.relative_angle(theta_s, theta_d, NUMPY)).ravel())
    return np.concatenate(parts)


def product(solution, spawn: str) -> np.ndarray:
    solution.__dict__.pop("_integration_margins", None)  # a fresh solve's first integral
    solution.escape_probability(spawn, n=N)
    return solution.__dict__["_integration_margins"][(spawn, N)]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print("| action set | spawn | every point (s) | product (s) | ratio | the same margins |")
    print("|---|---|---|---|---|---|")
    for action in ("attenuated", "continuous"):
        solution = solve(GameParams(speed_ratio=2.0, sheep_action=action))
        for spawn in ("uniform_radius", "uniform_area"):
            times = {"every": [], "product": []}
            for _ in range(args.repeats):  # interleaved, so a slow spell of the machine hits both
                for name, f in (("every", every_point), ("product", product)):
                    start = time.perf_counter()
                    margins = f(solution, spawn)
                    times[name].append(time.perf_counter() - start)
                    if name == "every":
                        reference = margins
            same = np.array_equal(reference, margins)
            a, b = np.median(times["every"]), np.median(times["product"])
            print(f"| {action} | {spawn} | {a:.3f} | {b:.3f} | {a / b:.2f} | {same} |")


if __name__ == "__main__":
    main()
