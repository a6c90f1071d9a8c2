"""Validation and speed of the exact oracle (``dogsheep_marl.analysis.oracle``).

Each part prints one JSON object per line, so its output can be kept as a record::

    python benchmarks/oracle_solve.py timing       # one default solve at η = 2 and 4.5 (continuous)
    python benchmarks/oracle_solve.py refinement   # escape probability at every shipped resolution
    python benchmarks/oracle_solve.py rollout      # the oracle sheep and the named sheep, played
    python benchmarks/oracle_solve.py threshold    # the continuous-time check (lady in the lake)

``rollout`` plays the oracle sheep in the environment's rules
(:func:`dogsheep_marl.evaluation.play`) from ``--episodes`` random spawns and
reports its escape rate beside the DP's prediction, its truncations, and every
named sheep that the action set can express. ``threshold`` bisects on ``η``
for the largest ratio at which the DP says a sheep at the centre, facing away
from the dog (``Δθ = π``), escapes, in a game with small steps and a small
capture distance (default ``R = 200``, ``Vd = c = 8``; the DP's cost grows as
the longest play, ``(ηR/Vd)²`` steps, so ``Vd = c = 0.5`` would need 3.4
million radial layers), beside the tangent sheep's threshold in the same
rules and the continuous-time threshold corrected to first order for ``c``.
Solves run with the cache off, so the times are real; the machine's load
varies, so rerun ``timing`` on a quiet machine before quoting it.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from dogsheep_marl import evaluation, rules
from dogsheep_marl.analysis import oracle
from dogsheep_marl.ops import NUMPY
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import SHEEP_POLICIES, ScriptedDog, make_policy
from dogsheep_marl.rules import Outcome

ETAS = (1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5)
ACTION_SETS = ("continuous", "attenuated", "fixed")
SPAWNS = ("uniform_radius", "uniform_area")
LADY_IN_THE_LAKE = 4.603338848751700  # the root of sqrt(η² − 1) = π + arccos(1/η)


def emit(**record):
    print(json.dumps(record), flush=True)


def timed_solve(params, resolution="default", **kw):
    start = time.perf_counter()
    solution = oracle.solve(params, resolution=resolution, cache=False, **kw)
    return solution, time.perf_counter() - start


def run_timing(args):
    for eta in (2.0, 4.5):
        params = GameParams(speed_ratio=eta, sheep_action="continuous")
        times = [timed_solve(params)[1] for _ in range(args.repeats)]
        emit(part="timing", eta=eta, resolution=oracle.RESOLUTIONS["default"].__dict__,
             seconds=[round(t, 2) for t in times], best=round(min(times), 2))


def run_refinement(args):
    for action_set in args.action_sets:
        for eta in args.etas:
            params = GameParams(speed_ratio=eta, sheep_action=action_set)
            row = {}
            for name in args.resolutions:
                solution, seconds = timed_solve(params, name)
                row[name] = {"seconds": round(seconds, 1),
                             **{s: round(100 * solution.escape_probability(s), 3) for s in SPAWNS}}
            finest = args.resolutions[-2:]
            moves = {s: round(abs(row[finest[1]][s] - row[finest[0]][s]), 3) for s in SPAWNS}
            emit(part="refinement", sheep_action=action_set, eta=eta, points=row, finest_two_move=moves)


def named_sheep(params):
    """Every named sheep the action set can express."""
    out = {}
    for name in SHEEP_POLICIES:
        try:
            out[name] = make_policy(name, params)
        except ValueError:
            continue
    return out


def run_rollout(args):
    for action_set in args.action_sets:
        for eta in args.etas:
            solution, seconds = timed_solve(GameParams(speed_ratio=eta, sheep_action=action_set), args.resolution)
            for spawn in args.spawns:
                params = solution.params.replace(sheep_spawn=spawn)
                predicted = solution.escape_probability(spawn)
                starts = evaluation.start_states(args.episodes, params, args.seed)
                dog = ScriptedDog(params)
                start = time.perf_counter()
                played = evaluation.play(solution.policy(), dog, params, starts)
                play_seconds = time.perf_counter() - start
                escaped = played["outcome"] == Outcome.ESCAPED
                rs, theta_s, theta_d = starts
                dp_says = solution.escapable(rs, rules.relative_angle(theta_s, theta_d, NUMPY))
                others = {}
                for name, policy in named_sheep(params).items():
                    if hasattr(policy, "seed"):
                        policy.seed(args.seed + 1)
                    outcome = evaluation.play(policy, dog, params, starts)["outcome"]
                    others[name] = int(np.sum(outcome == Outcome.ESCAPED))
                rate = 100 * float(np.mean(escaped))
                emit(
                    part="rollout", sheep_action=action_set, spawn=spawn, eta=eta, episodes=args.episodes,
                    dp_percent=round(100 * predicted, 3), rollout_percent=round(rate, 3),
                    difference=round(rate - 100 * predicted, 3),
                    per_start_disagreement_percent=round(100 * float(np.mean(dp_says != escaped)), 3),
                    truncations=int(np.sum(played["outcome"] == Outcome.TRUNCATED)),
                    max_length=int(played["length"].max()),
                    named_percent={name: round(100 * k / args.episodes, 3) for name, k in others.items()},
                    oracle_beats_all=all(int(np.sum(escaped)) >= k for k in others.values()),
                    solve_seconds=round(seconds, 1), play_seconds=round(play_seconds, 1),
                )


def centre_escapes(params, resolution) -> bool:
    return bool(timed_solve(params, resolution)[0].escapable(0.0, math.pi))


def tangent_escapes(params) -> bool:
    """The tangent sheep from the centre, ``Δθ = π``, played in the rules."""
    starts = (np.zeros(1), np.full(1, math.pi), np.zeros(1))
    played = evaluation.play(make_policy("tangent", params), ScriptedDog(params), params, starts)
    return bool(played["outcome"][0] == Outcome.ESCAPED)


def bisect(escapes, low, high, tolerance):
    """The largest η at which ``escapes(η)`` holds, given that it holds at
    ``low`` and not at ``high``; ``None`` if the bracket is wrong."""
    if not escapes(low) or escapes(high):
        return None
    while high - low > tolerance:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if escapes(mid) else (low, mid)
    return low, high


def capture_corrected_threshold(capture: float, radius: float) -> float:
    """The continuous-time threshold to first order in ``c/R``: the dog need
    only come within the chord ``c`` of the exit point,
    ``sqrt(η² − 1) = π + arccos(1/η) − 2·arcsin(c/2R)``."""
    from scipy.optimize import brentq

    lead = 2 * math.asin(capture / (2 * radius))
    return brentq(lambda eta: math.sqrt(eta * eta - 1) - math.pi - math.acos(1 / eta) + lead, 1.5, 10.0)


def run_threshold(args):
    resolution = oracle.Resolution(*args.threshold_resolution)
    base = dict(radius=args.radius, dog_speed=args.dog_speed, dog_size=args.capture / 2, sheep_size=args.capture / 2,
                sheep_action="continuous", max_cycles=10**7)
    start = time.perf_counter()
    found = bisect(lambda eta: centre_escapes(GameParams(speed_ratio=eta, **base), resolution),
                   *args.bracket, args.tolerance)
    seconds = time.perf_counter() - start
    tangent = bisect(lambda eta: tangent_escapes(GameParams(speed_ratio=eta, **base)), *args.bracket, args.tolerance)
    if found is None:
        emit(part="threshold", error="the bracket does not hold the oracle's threshold", bracket=args.bracket)
        return
    threshold = 0.5 * sum(found)
    emit(part="threshold", radius=args.radius, dog_speed=args.dog_speed, capture_distance=args.capture,
         resolution=resolution.__dict__, bracket=[round(x, 5) for x in found], threshold=round(threshold, 4),
         lady_in_the_lake=LADY_IN_THE_LAKE, error=round(threshold - LADY_IN_THE_LAKE, 4),
         capture_corrected=round(capture_corrected_threshold(args.capture, args.radius), 4),
         tangent_sheep_bracket=None if tangent is None else [round(x, 5) for x in tangent],
         seconds=round(seconds, 1))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", choices=("timing", "refinement", "rollout", "threshold"))
    parser.add_argument("--etas", type=float, nargs="+", default=list(ETAS))
    parser.add_argument("--action-sets", nargs="+", default=list(ACTION_SETS))
    parser.add_argument("--spawns", nargs="+", default=list(SPAWNS))
    parser.add_argument("--resolutions", nargs="+", default=list(oracle.RESOLUTIONS))
    parser.add_argument("--resolution", default="default", help="rollout: the resolution solved and played")
    parser.add_argument("--episodes", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--radius", type=float, default=200.0)
    parser.add_argument("--dog-speed", type=float, default=8.0)
    parser.add_argument("--capture", type=float, default=8.0, help="dog_size + sheep_size")
    parser.add_argument("--bracket", type=float, nargs=2, default=(4.4, 4.8))
    parser.add_argument("--tolerance", type=float, default=0.01)
    parser.add_argument("--threshold-resolution", type=int, nargs=4, default=(720, 17, 3, 1),
                        metavar=("N_THETA", "N_ACTIONS", "REFINE", "RADIAL"))
    args = parser.parse_args()
    parts = {"timing": run_timing, "refinement": run_refinement, "rollout": run_rollout, "threshold": run_threshold}
    parts[args.part](args)


if __name__ == "__main__":
    main()
