"""Validation and speed of the min-max dog (``dogsheep_marl.analysis.oracle.solve_best_dog``),
and the game-value table of ``docs/game_value.md``.

Each part prints one JSON object per line, so its output can be kept as a record::

    python benchmarks/best_dog.py table        # what the best dog and eq. 11 concede, every action set and eta
    python benchmarks/best_dog.py refinement   # the same at the coarse, default and fine resolutions
    python benchmarks/best_dog.py rollout      # the oracle's best response to the best dog, played
    python benchmarks/best_dog.py timing       # solve times, best dog vs oracle, cache off
    python benchmarks/best_dog.py figure       # docs/best_dog_difference.png
    python benchmarks/best_dog.py exploitability [--sheep checkpoint:PATH ...]  # sheep against their best dogs

``table`` and ``refinement`` solve with the cache on (a cached table costs no
sweep; the times they print are then load times, marked ``cached``); ``timing``
solves with it off, interleaving the oracle and the best dog so that both meet
the same machine load. ``rollout`` solves the sheep's best response to the best
dog as any other dog's (``solve(params, dog=best.dog)``), checks that it rebuilds
the min-max tables, and plays it against the best dog's policy in the rules
(:func:`dogsheep_marl.evaluation.play`), beside the oracle sheep against eq. 11
on the same starts. ``exploitability`` solves each sheep's best dog
(``oracle.solve_dog_response``) and plays it against the real sheep, beside eq. 11
on the same starts and the game's value (named sheep and the oracle at every
``--etas`` of the continuous set, and each ``--sheep checkpoint:PATH`` in its own game).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time

import numpy as np

from dogsheep_marl import evaluation, rules
from dogsheep_marl.analysis import oracle, oracle_cache
from dogsheep_marl.ops import NUMPY
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog
from dogsheep_marl.rules import Outcome

ETAS = (1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5)
ACTION_SETS = ("continuous", "attenuated", "fixed", "discrete")
SPAWNS = ("uniform_radius", "uniform_area")
ROBUST = (0.5, 2.0)  # distance units, as grading.MARGINS: [eq. 11, best dog] escape percent with margin above each
GAIN = 0.01  # distance units: a node where the best dog concedes this much less margin counts as a real gain


def emit(**record):
    print(json.dumps(record), flush=True)


def cached(params, resolution, best_dog: bool) -> bool:
    """Whether the solve's tables are already in the cache (its file exists)."""
    resolution = oracle.resolution_named(resolution)
    grid = oracle.LayerGrid(params.radius, params.sheep_speed, resolution.n_theta, resolution.radial)
    if best_dog:
        fields = oracle.cache_fields(params, resolution, "min-max", oracle.default_safety(params), best_dog=True)
    else:
        table = oracle.dog_on_grid(oracle.scripted_dog(params), grid)
        fields = oracle.cache_fields(params, resolution, hashlib.sha256(table.tobytes()).hexdigest(),
                                     oracle.default_safety(params))
    return oracle_cache.path_for(oracle_cache.make_key(fields)).exists()


def both(params, resolution, allow_large=False, cache=True):
    """Eq. 11's oracle and the min-max solution, with their solve times."""
    was = (cached(params, resolution, False), cached(params, resolution, True)) if cache else (False, False)
    start = time.perf_counter()
    scripted = oracle.solve(params, resolution=resolution, cache=cache, allow_large=allow_large)
    middle = time.perf_counter()
    best = oracle.solve_best_dog(params, resolution=resolution, cache=cache, allow_large=allow_large)
    end = time.perf_counter()
    return scripted, best, {"oracle_seconds": round(middle - start, 2), "oracle_cached": was[0],
                            "best_seconds": round(end - middle, 2), "best_cached": was[1]}


def compare(scripted, best, n=2048):
    """What the two dogs concede, and where they differ on the grid."""
    p = best.params
    s11 = oracle.dog_on_grid(oracle.scripted_dog(p), best.grid)
    differs = best.dog_table != s11
    gain = scripted.margin.astype(np.float64) - best.margin
    out = {}
    for spawn in SPAWNS:
        e11, eb = scripted.escape_probability(spawn, n), best.escape_probability(spawn, n)
        out[spawn] = {"eq11_percent": round(100 * e11, 3), "best_percent": round(100 * eb, 3),
                      "difference_points": round(100 * (eb - e11), 3)}
        for k in ROBUST:  # the escapes whose margin exceeds k: those that survive a DP error that large
            out[spawn][f"robust_{k:g}"] = [round(100 * scripted.escape_probability(spawn, n, margin_above=k), 3),
                                           round(100 * best.escape_probability(spawn, n, margin_above=k), 3)]
    esc11, escb = scripted.margin > 0, best.margin > 0
    out["nodes"] = int(differs.size)
    out["dog_differs_nodes"] = int(differs.sum())
    out["gain_nodes"] = int(np.sum(differs & (gain > GAIN)))
    out["max_gain"] = round(float(gain.max()), 4)
    out["min_gain"] = round(float(gain.min()), 6)  # < 0 only from the continuous set's refinement search
    out["escapable_only_against_eq11"] = int(np.sum(esc11 & ~escb))
    out["escapable_only_against_best"] = int(np.sum(escb & ~esc11))
    gains = differs & (gain > GAIN)
    if gains.any():  # where the real gains are: rs/R, and eq. 11's margin there (min, median, max)
        layer, _ = np.nonzero(gains)
        out["gain_rs_over_R"] = [round(float(best.grid.rs[layer].min() / p.radius), 4),
                                 round(float(best.grid.rs[layer].max() / p.radius), 4)]
        out["eq11_margin_where_gains"] = [round(float(x), 2) for x in np.percentile(scripted.margin[gains], [0, 50, 100])]
    return out


def run_table(args):
    for action_set in args.action_sets:
        for eta in args.etas:
            params = GameParams(speed_ratio=eta, sheep_action=action_set, dog_action=args.dog_action)
            try:
                scripted, best, times = both(params, args.resolution, allow_large=args.allow_large)
            except oracle.OracleTooLarge as err:
                emit(part="table", sheep_action=action_set, eta=eta, refused=str(err))
                continue
            emit(part="table", sheep_action=action_set, eta=eta, dog_action=args.dog_action,
                 resolution=args.resolution, **compare(scripted, best), **times)


def run_refinement(args):
    for action_set in args.action_sets:
        for eta in args.etas:
            params = GameParams(speed_ratio=eta, sheep_action=action_set, dog_action=args.dog_action)
            row = {}
            for name in args.resolutions:
                scripted, best, times = both(params, name, allow_large=args.allow_large)
                c = compare(scripted, best)
                row[name] = {**{s: c[s] for s in SPAWNS}, "escapable_only_against_eq11": c["escapable_only_against_eq11"],
                             "gain_nodes": c["gain_nodes"], **times}
            finest = args.resolutions[-2:]
            moves = {s: round(abs(row[finest[1]][s]["best_percent"] - row[finest[0]][s]["best_percent"]), 3)
                     for s in SPAWNS}
            emit(part="refinement", sheep_action=action_set, eta=eta, points=row, best_finest_two_move=moves)


def run_rollout(args):
    for action_set in args.action_sets:
        for eta in args.etas:
            params = GameParams(speed_ratio=eta, sheep_action=action_set, dog_action=args.dog_action)
            scripted, best, times = both(params, args.resolution, allow_large=args.allow_large)
            start = time.perf_counter()
            response = oracle.solve(params, dog=best.dog, resolution=args.resolution, cache=False,
                                    allow_large=args.allow_large)
            response_seconds = time.perf_counter() - start
            rebuilt = bool(np.array_equal(response.margin, best.margin)
                           and np.array_equal(response.solver.steps, best.solver.steps))
            for spawn in args.spawns:
                p = params.replace(sheep_spawn=spawn)
                starts = evaluation.start_states(args.episodes, p, args.seed)
                start = time.perf_counter()
                played = evaluation.play(response.policy(), best.dog_policy(), p, starts)
                play_seconds = time.perf_counter() - start
                escaped = played["outcome"] == Outcome.ESCAPED
                against_eq11 = evaluation.play(scripted.policy(), ScriptedDog(p), p, starts)["outcome"] == Outcome.ESCAPED
                rs, theta_s, theta_d = starts
                dp_says = best.escapable(rs, rules.relative_angle(theta_s, theta_d, NUMPY))
                predicted = best.escape_probability(spawn)
                rate = 100 * float(np.mean(escaped))
                half_width = 100 * 1.96 * math.sqrt(predicted * (1 - predicted) / args.episodes)
                emit(part="rollout", sheep_action=action_set, eta=eta, spawn=spawn, episodes=args.episodes,
                     dp_percent=round(100 * predicted, 3), rollout_percent=round(rate, 3),
                     difference=round(rate - 100 * predicted, 3), binomial_95_half_width=round(half_width, 3),
                     per_start_disagreement_percent=round(100 * float(np.mean(dp_says != escaped)), 3),
                     truncations=int(np.sum(played["outcome"] == Outcome.TRUNCATED)),
                     eq11_rollout_percent=round(100 * float(np.mean(against_eq11)), 3),
                     eq11_dp_percent=round(100 * scripted.escape_probability(spawn), 3),
                     escapes_only_against_best=int(np.sum(escaped & ~against_eq11)),
                     escapes_only_against_eq11=int(np.sum(against_eq11 & ~escaped)),
                     response_rebuilds_tables=rebuilt, response_solve_seconds=round(response_seconds, 1),
                     play_seconds=round(play_seconds, 1), **times)


def run_timing(args):
    for action_set in args.action_sets:
        for eta in args.etas:
            params = GameParams(speed_ratio=eta, sheep_action=action_set, dog_action=args.dog_action)
            plain, best = [], []
            for _ in range(args.repeats):
                _, _, times = both(params, args.resolution, allow_large=True, cache=False)
                plain.append(times["oracle_seconds"])
                best.append(times["best_seconds"])
            emit(part="timing", sheep_action=action_set, eta=eta, resolution=args.resolution,
                 oracle_seconds=plain, best_seconds=best, ratio_of_bests=round(min(best) / min(plain), 2),
                 oracle_estimate=round(oracle.estimate_cost(params, args.resolution).seconds, 2),
                 best_estimate=round(oracle.estimate_cost(params, args.resolution, best_dog=True).seconds, 2))


def run_figure(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    cases = [(name, float(eta)) for name, eta in (case.split(":") for case in args.cases)]
    fig, axes = plt.subplots(len(cases), 2, figsize=(13, 4.3 * len(cases)), squeeze=False, constrained_layout=True)
    for row, (action_set, eta) in zip(axes, cases):
        params = GameParams(speed_ratio=eta, sheep_action=action_set, dog_action=args.dog_action)
        scripted, best, _ = both(params, args.resolution, allow_large=args.allow_large)
        grid = best.grid
        order = np.argsort(grid.dtheta)
        dtheta = grid.dtheta[order]
        r = grid.rs / params.radius
        s11 = oracle.dog_on_grid(oracle.scripted_dog(params), grid)[:, order]
        sb = best.dog_table[:, order]
        gain = (scripted.margin.astype(np.float64) - best.margin)[:, order]
        layer, angle = np.nonzero((sb != s11) & (gain > GAIN))
        ax = row[0]
        points = ax.scatter(dtheta[angle], r[layer], c=(sb - s11)[layer, angle], cmap="coolwarm", vmin=-2, vmax=2,
                            s=6, marker="s", linewidths=0)
        fig.colorbar(points, ax=ax, label="best dog's s − eq. 11's s")
        ax.set_title(f"{action_set} sheep, η = {eta:g}: nodes where the dogs' actions differ\n"
                     f"(and the best dog gains > {GAIN} units): {layer.size} of {sb.size}", fontsize=10)
        ax = row[1]
        shown = np.where(gain > GAIN, gain, np.nan)
        if np.isfinite(shown).any():
            image = ax.pcolormesh(dtheta, r, shown, cmap="viridis", shading="nearest",
                                  norm=LogNorm(GAIN, max(float(np.nanmax(shown)), 2 * GAIN)))
            fig.colorbar(image, ax=ax, label="m(eq. 11) − m(best dog), distance units")
        ax.set_title(f"margin the best dog takes off (where > {GAIN}); P(escape), uniform_radius:\n"
                     f"eq. 11 {100 * scripted.escape_probability('uniform_radius'):.2f}%, "
                     f"best dog {100 * best.escape_probability('uniform_radius'):.2f}% (DP)", fontsize=10)
        for ax in row:
            ax.contour(dtheta, r, scripted.margin[:, order], levels=[0.0], colors="black", linewidths=1.2)
            ax.contour(dtheta, r, best.margin[:, order], levels=[0.0], colors="orange", linewidths=1.0,
                       linestyles="dashed")
            ax.set_xlabel("Δθ (rad; the dog at 0)")
            ax.set_ylabel("rs / R")
            ax.set_xlim(-math.pi, math.pi)
            ax.set_ylim(0, 1)
    fig.suptitle("The min-max dog against eq. 11 over (Δθ, rs); contours m = 0: eq. 11's escapable set (black), "
                 "the best dog's (orange, dashed)", fontsize=11)
    fig.savefig(args.out, dpi=80)
    emit(part="figure", out=args.out, cases=args.cases)


def run_exploitability(args):
    from dogsheep_marl.policies import make_policy
    from dogsheep_marl.training.checkpoint import load_policy

    cases = []
    for eta in args.etas:
        params = GameParams(speed_ratio=eta, sheep_action="continuous", dog_action=args.dog_action)
        cases += [(name, params, make_policy(name, params)) for name in ("straight", "tangent")]
        cases.append(("oracle", params, oracle.solve(params).policy()))
    for name in args.sheep:
        sheep = load_policy(name.split(":", 1)[1])
        cases.append((name, sheep.params, sheep))
    starts = {}
    for name, params, sheep in cases:
        start = time.perf_counter()
        solution = oracle.solve_dog_response(params, sheep, resolution=args.resolution)
        seconds = time.perf_counter() - start
        key = (params.speed_ratio, params.sheep_action, params.dog_action)
        starts.setdefault(key, evaluation.start_states(args.episodes, params, args.seed))
        best = evaluation.summarize(evaluation.play(sheep, solution.dog_policy(), params, starts[key]))
        eq11 = evaluation.summarize(evaluation.play(sheep, ScriptedDog(params), params, starts[key]))
        emit(part="exploitability", sheep=name, speed_ratio=params.speed_ratio, sheep_action=params.sheep_action,
             episodes=args.episodes, seed=args.seed, dp=round(solution.escape_probability(), 5),
             against_best_dog=best["escape_rate"], against_eq11=eq11["escape_rate"],
             game_value=round(oracle.solve_best_dog(params).escape_probability(), 5), solve_seconds=round(seconds, 1))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", choices=("table", "refinement", "rollout", "timing", "figure", "exploitability"))
    parser.add_argument("--etas", type=float, nargs="+", default=list(ETAS))
    parser.add_argument("--action-sets", nargs="+", default=list(ACTION_SETS))
    parser.add_argument("--spawns", nargs="+", default=list(SPAWNS))
    parser.add_argument("--dog-action", default="continuous")
    parser.add_argument("--resolution", default="default", help="table, rollout, timing, figure: the resolution")
    parser.add_argument("--resolutions", nargs="+", default=list(oracle.RESOLUTIONS))
    parser.add_argument("--allow-large", action="store_true", help="turn the cost guard off")
    parser.add_argument("--episodes", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--cases", nargs="+", default=["continuous:2", "continuous:4", "continuous:4.5", "fixed:4"],
                        help="figure: SHEEP_ACTION:ETA, one row each")
    parser.add_argument("--out", default="docs/best_dog_difference.png")
    parser.add_argument("--sheep", nargs="*", default=[], help="exploitability: checkpoint:PATH sheep besides the named ones")
    args = parser.parse_args()
    parts = {"table": run_table, "refinement": run_refinement, "rollout": run_rollout, "timing": run_timing,
             "figure": run_figure, "exploitability": run_exploitability}
    parts[args.part](args)


if __name__ == "__main__":
    main()
