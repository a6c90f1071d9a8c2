"""Steps per second of ``dogsheep_v0.parallel_env`` against two PettingZoo peers.

Each env runs with random actions drawn up front from its own action spaces (so
sampling is not timed) and is reset whenever its episode ends (resets are
timed, as in real use). The peers, in the same run on the same machine:

* PettingZoo's ``classic.rps_v2`` (rock–paper–scissors: almost nothing per step);
* mpe2's ``simple_tag_v3`` (a particle pursuit game, the usual MARL workload).
  mpe2 is only needed here: ``pip install mpe2``; without it that row is skipped.

Targets: dogsheep at least 4× rps_v2 and 20× simple_tag_v3.

    python benchmarks/pettingzoo_speed.py [--steps 20000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

from dogsheep_marl import dogsheep_v0

TARGETS = {"rps_v2": 4.0, "simple_tag_v3": 20.0}


def draw_actions(env, n: int, seed: int):
    """``n`` joint actions, one per possible agent, from the env's own spaces."""
    agents = list(env.possible_agents)
    for i, agent in enumerate(agents):
        env.action_space(agent).seed(seed + i)
    columns = {agent: [env.action_space(agent).sample() for _ in range(n)] for agent in agents}
    return [{agent: columns[agent][k] for agent in agents} for k in range(n)]


def steps_per_second(env, actions, seed: int = 0) -> float:
    """Runs ``env`` through the joint ``actions``, resetting when an episode
    ends; returns the steps per second of that loop."""
    env.reset(seed=seed)
    step, reset = env.step, env.reset
    start = time.perf_counter()
    for joint in actions:
        step(joint)
        if not env.agents:
            reset()
    return len(actions) / (time.perf_counter() - start)


def peers():
    """``name -> zero-argument constructor`` of each installed env to time."""
    from pettingzoo.classic import rps_v2

    found = {"dogsheep_v0": dogsheep_v0.parallel_env, "rps_v2": rps_v2.parallel_env}
    try:
        from mpe2 import simple_tag_v3
    except ImportError:
        print("mpe2 is not installed, skipping simple_tag_v3 (install it with: pip install mpe2)")
    else:
        found["simple_tag_v3"] = simple_tag_v3.parallel_env
    return found


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="timed steps per repeat and env")
    parser.add_argument("--repeats", type=int, default=3, help="repeats per env; the best is reported")
    args = parser.parse_args(argv)

    envs = {name: make() for name, make in peers().items()}
    actions = {name: draw_actions(env, args.steps, seed=0) for name, env in envs.items()}
    # The machine may be shared: the repeats take turns across the envs, so a
    # busy spell slows all of them alike, and the best (least disturbed)
    # repeat of each is reported.
    rates = dict.fromkeys(envs, 0.0)
    for repeat in range(args.repeats):
        for name, env in envs.items():
            rates[name] = max(rates[name], steps_per_second(env, actions[name], seed=repeat))
    for env in envs.values():
        env.close()

    ours = rates["dogsheep_v0"]
    print(f"\n{'env':<15}{'steps/s':>12}{'dogsheep ×':>13}{'target':>9}  met")
    for name, rate in rates.items():
        if name == "dogsheep_v0":
            print(f"{name:<15}{rate:>12,.0f}{'':>13}{'':>9}")
            continue
        ratio = ours / rate
        target = TARGETS[name]
        print(f"{name:<15}{rate:>12,.0f}{ratio:>12.1f}×{target:>8.0f}×  {'yes' if ratio >= target else 'NO'}")
    print(f"\n{args.steps:,} steps per repeat, best of {args.repeats}, random actions drawn up front, reset when done.")


if __name__ == "__main__":
    main()
