"""Sub-env steps per second of the native vector env against SyncVectorEnv.

For each N it times, in the same run and in turns (so that a burst of load on
a shared machine hits both alike):

* ``vector``: ``gymnasium.make_vec(ID, N, vectorization_mode="vector_entry_point")``,
  the native vector env of :mod:`dogsheep_marl.envs.vector`;
* ``sync``: ``gymnasium.make_vec(ID, N, vectorization_mode="sync")``, Gymnasium's
  :class:`~gymnasium.vector.SyncVectorEnv` over ``N`` single envs.

Both step with the same random valid actions (a few batches drawn from the
batched action space before the clock starts, used in turn), autoresets
included. A figure is ``N × vector steps / seconds``, the best of ``--repeats``
timed runs; each run steps until ``--budget`` seconds have passed (at least
``--min-steps`` steps), so the slow SyncVectorEnv at large N takes fewer steps
in the same time. Nothing here imports torch; if something did, it would be
held to one thread.

Run: ``python benchmarks/vector_env_speed.py [--sizes 1 64 1024 16384] [--env DogVsSheep-v0]``.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import gymnasium
import numpy as np

import dogsheep_marl  # noqa: F401  (registers the ids)

SIZES = (1, 64, 1024, 16384)
N_BATCHES = 8


def timed(env, batches, budget: float, min_steps: int) -> tuple[float, int]:
    """``(sub-env steps per second, steps)`` of one timed run."""
    steps = 0
    start = time.perf_counter()
    while True:
        env.step(batches[steps % len(batches)])
        steps += 1
        elapsed = time.perf_counter() - start
        if steps >= min_steps and elapsed >= budget:
            return env.num_envs * steps / elapsed, steps


def measure(env_id: str, n: int, repeats: int, budget: float, min_steps: int, params: dict) -> dict:
    envs = {
        "vector": gymnasium.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **params),
        "sync": gymnasium.make_vec(env_id, num_envs=n, vectorization_mode="sync", **params),
    }
    space = envs["vector"].action_space
    space.seed(0)
    batches = [space.sample() for _ in range(N_BATCHES)]
    for env in envs.values():
        env.reset(seed=0)
        for b in batches[:2]:  # warm-up
            env.step(b)
    best = {name: (0.0, 0) for name in envs}
    for _ in range(repeats):
        for name, env in envs.items():
            rate, steps = timed(env, batches, budget, min_steps)
            if rate > best[name][0]:
                best[name] = (rate, steps)
    for env in envs.values():
        env.close()
    return best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--env", default="SheepVsDog-v0", choices=["SheepVsDog-v0", "DogVsSheep-v0"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--budget", type=float, default=1.0, help="seconds per timed run")
    parser.add_argument("--min-steps", type=int, default=3)
    args = parser.parse_args(argv)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    env_id = f"dogsheep_marl:{args.env}"
    print(f"{args.env}, default game parameters and opponent; python {platform.python_version()}, "
          f"numpy {np.__version__}, gymnasium {gymnasium.__version__}, {platform.machine()}; "
          f"best of {args.repeats} runs of >= {args.budget:g} s each")
    print()
    print("| N | vector env (steps/s) | SyncVectorEnv (steps/s) | ratio | steps timed (vector / sync) |")
    print("|---:|---:|---:|---:|---:|")
    for n in args.sizes:
        best = measure(env_id, n, args.repeats, args.budget, args.min_steps, {})
        (v, vs), (s, ss) = best["vector"], best["sync"]
        print(f"| {n} | {v:,.0f} | {s:,.0f} | {v / s:,.1f}× | {vs} / {ss} |", flush=True)


if __name__ == "__main__":
    main()
