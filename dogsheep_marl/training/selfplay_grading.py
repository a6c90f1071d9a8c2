"""Grading a self-play run: both sides against the rules, beside the reference dog and the game's value.

Both self-play trainers grade and write their runs through here: the periodic gradings
(:func:`grade_row`, :func:`curve_so_far`), the final one (:func:`grade_selfplay`, which
writes ``results.json`` and the curve) and the summary the entry script prints
(:func:`summary`). The file names of a self-play run directory are here too.
"""

from __future__ import annotations

import os
import time

from .. import evaluation, grading
from ..atomic import write_json
from ..policies import ScriptedDog
from ..provenance import provenance
from ..runfiles import DOG_CHECKPOINT, POPULATION_STATE, SELFPLAY_CURVE, SHEEP_CHECKPOINT
from . import loop as training
from .dog import CHECKPOINT_PREFIX, make_dog_policy
from .run_base import RESULTS, crossed, log_scalars
from .selfplay_exploitability import ROW_KEYS, exploitability, format_exploitability, game_value, row_exploitability
from .selfplay_plot import selfplay_curve
from .selfplay_roles import Selection, SheepSelection

CHECKPOINTS = {"dog": DOG_CHECKPOINT, "sheep": SHEEP_CHECKPOINT}
CURVE = SELFPLAY_CURVE
BEST_RESPONSE_DIR = "best_response"
OWNED = (*CHECKPOINTS.values(), RESULTS, CURVE, "logs", BEST_RESPONSE_DIR, POPULATION_STATE)  # what overwrite=true removes


def reference_grade(cfg, params, n_episodes: int, cache: dict) -> dict:
    """The reference dog (``env.dog``) graded like a learned one (kept in ``cache`` by size)."""
    if n_episodes not in cache:
        cache[n_episodes] = grading.grade_dog(make_dog_policy(cfg.env.dog, params), params, n_episodes, cfg.eval_seed)
    return cache[n_episodes]


def scripted_oracle(params) -> float:
    """The oracle's escape probability against the scripted dog (the sheep panel's ceiling line)."""
    from ..analysis.oracle import solve

    return float(solve(params).escape_probability())


# The periodic gradings' logged scalars (the exploitabilities in escape points).
EVAL_SCALARS = ("dog_best_response", "sheep_escape_rate", "sheep_worst_case", *ROW_KEYS)


def grade_row(dog, sheep, params, n_episodes: int, seed: int, progress, selection: SheepSelection) -> dict:
    """A periodic grading at ``progress``'s episodes and frames: what the greedy dog concedes
    to its best response and to the named sheep, the greedy sheep's escape rate against the
    scripted dog, what the sheep keeps against its strongest dog (``sheep_worst_case``, on
    the validation starts) and both sides' exploitability with their sum
    (:func:`.selfplay_exploitability.row_exploitability`, escape points)."""
    graded_dog = grading.grade_dog(dog, params, n_episodes, seed)
    ev = evaluation.evaluate(sheep, ScriptedDog(params), params, n_episodes, seed)
    worst = selection.worst_case(sheep, params)
    row = {"episodes": progress.episodes, "frames": progress.frames, "dog_best_response": grading.conceded(graded_dog),
           "dog_against_named_sheep": graded_dog["against_named_sheep"],
           **{f"sheep_{k}": ev[k] for k in ("escape_rate", "ci_low", "ci_high")},
           "sheep_worst_case": worst["escape_rate"], "sheep_worst_case_dog": worst["dog"]}
    return {**row, **row_exploitability(row, worst, game_value(params))}


def curve_so_far(run_dir: str, cfg, params, progress, reference_cache: dict) -> None:
    """Rewrite the run's curve at a periodic grading (the final one adds the final grades)."""
    n = cfg.budget.periodic_eval_episodes
    selfplay_curve(os.path.join(run_dir, CURVE), progress.history,
                   {"reference_dog": {"dog": cfg.env.dog, **reference_grade(cfg, params, n, reference_cache)},
                    "game_value": game_value(params), "oracle_escape_rate": scripted_oracle(params)},
                   f"self-play at speed ratio {params.speed_ratio:g}, seed {cfg.seed} ({progress.episodes} episodes so far)")


def selfplay_schedule(p, cfg, before: int, run_dir: str, params, greedy, selections: dict[str, Selection],
                      reference_cache: dict, logger, seats: dict, scalars) -> None:
    """The gradings and log rows of a self-play run when its episodes go from ``before`` to
    ``p.episodes``, whichever driver steps it (:mod:`.selfplay`, :mod:`.selfplay_collector`):
    every ``eval_every`` episodes both greedy policies (``greedy(side)``) are graded
    (:func:`grade_row`), each offered to its side's ``selections``, and the curve rewritten; every
    ``log_every`` episodes a log row: the recent escape rate, the seats' roles and past
    opponents (``seats``: ``{"roles": ..., "past_opponents": ...}``) and ``scalars()``."""
    budget = cfg.budget
    if crossed(before, p.episodes, budget.eval_every):
        dog, sheep = greedy("dog"), greedy("sheep")
        row = grade_row(dog, sheep, params, budget.periodic_eval_episodes, cfg.eval_seed, p, selections["sheep"])
        for side, policy in (("dog", dog), ("sheep", sheep)):
            selections[side].offer(row, {"architecture": policy.architecture, "state_dict": policy.network.state_dict()})
        p.history["eval"].append(row)
        curve_so_far(run_dir, cfg, params, p, reference_cache)
        log_scalars(logger, {f"eval/{k}": row[k] for k in EVAL_SCALARS if row[k] is not None}, p.episodes)
    if crossed(before, p.episodes, budget.log_every):
        p.history["train"].append({"episodes": p.episodes, "escape_rate": p.recent_escape_rate, **seats})
        log_scalars(logger, {"train/escape_rate": p.recent_escape_rate, "train/frames": p.frames, **scalars()},
                    p.episodes)


def trained_best_response(run_dir: str, plain_cfg: dict) -> dict:
    """A sheep of the run's sheep model trained afresh against the frozen final
    dog (``dog.pt``) by the scripted-dog training: the best response to a dog
    that reads more than ``(rs, Δθ)``, bounded from below."""
    cfg = plain_cfg
    budget = dict(cfg["budget"], train_episodes=cfg["selfplay"]["best_response_episodes"], eval_every=0,
                  checkpoint_every=0)
    run = {
        **{k: cfg[k] for k in ("seed", "eval_seed", "num_threads", "model", "collector")},
        "run_dir": os.path.join(run_dir, BEST_RESPONSE_DIR), "resume": False, "overwrite": True,
        "env": dict(cfg["env"], dog=CHECKPOINT_PREFIX + os.path.join(run_dir, CHECKPOINTS["dog"])),
        "budget": budget, "logger": {"backend": "none", "progress_bar": cfg["logger"]["progress_bar"]},
    }
    trained = training.TrainingRun(run).run()
    ev = trained["grade"]
    return {"method": f"trained {cfg['model']['algorithm']} sheep ({budget['train_episodes']} episodes)",
            "escape_rate": ev["escape_rate"], "ci_low": ev["escape_ci_low"], "ci_high": ev["escape_ci_high"],
            "run_dir": BEST_RESPONSE_DIR}


DOG_VALUE_TARGET = 0.01  # a learned dog ends within 1 point of the game's value (its exploitability)


def value_targets(targets: dict, graded_dog: dict, value: float | None) -> dict:
    """Self-play's targets plus the dog's *exploitability*: what its best response
    escapes above the game's value (the min-max dog's), against :data:`DOG_VALUE_TARGET`."""
    conceded = grading.conceded(graded_dog)
    above = None if conceded is None or value is None else conceded - value
    return {**targets, "dog_above_game_value": above, "dog_value_target": DOG_VALUE_TARGET,
            "dog_value_target_met": None if above is None else above <= DOG_VALUE_TARGET}


def grade_selfplay(run_dir: str, cfg, plain_cfg: dict, params, greedy: dict, progress, stats: dict,
                   reference_cache: dict, selections: dict[str, Selection], **extra) -> dict:
    """Grade a self-play run's final greedy dog and sheep (``greedy``: side → policy;
    each the one its side's ``selections`` chose) beside the reference dog; write
    ``results.json`` and the curve. ``stats``: side → its ``updates`` and
    ``trained_episodes``; ``extra`` adds trainer-specific entries. The sheep's worst
    case (:func:`grading.worst_case`) is graded on the final grade's starts too, and
    with the dog's best response gives both sides' exploitability and their sum
    (``exploitability``, :mod:`.selfplay_exploitability`)."""
    start = time.perf_counter()
    n, seed = cfg.budget.eval_episodes, cfg.eval_seed
    dog = grading.grade_dog(greedy["dog"], params, n, seed)
    if dog["best_response"] is None:
        dog["best_response"] = trained_best_response(run_dir, plain_cfg)
    sheep = grading.grade(greedy["sheep"], params, None, n, seed, resolution_error=cfg.budget.resolution_error)
    worst = grading.worst_case(greedy["sheep"], params, n, seed)
    reference = reference_grade(cfg, params, n, reference_cache)
    value = game_value(params)
    p = progress
    results = {
        "kind": "selfplay",
        "speed_ratio": params.speed_ratio,
        "seed": cfg.seed,
        "schedule": cfg.selfplay.schedule,
        "train_episodes": p.episodes,
        "train_frames": p.frames,
        "train_escape_rate": p.train_escape_rate,
        "wall_seconds": p.wall_seconds + time.perf_counter() - start,
        "train_wall_seconds": p.wall_seconds,
        "dog": {"model": cfg.dog_model.name, "algorithm": cfg.dog_model.algorithm,
                "observation": cfg.dog_model.observation, **stats["dog"],
                "checkpoint": CHECKPOINTS["dog"], "selection": selections["dog"].rule,
                "selected": selections["dog"].selected(), **dog},
        "sheep": {"model": cfg.model.name, "algorithm": cfg.model.algorithm, **stats["sheep"],
                  "checkpoint": CHECKPOINTS["sheep"], "selection": selections["sheep"].rule,
                  "selected": selections["sheep"].selected(),
                  "worst_case": worst, "grade": sheep},
        "reference_dog": {"dog": cfg.env.dog, **reference},
        "targets": value_targets(grading.selfplay_targets(dog, reference, sheep), dog, value),
        "game_value": value,
        "exploitability": exploitability(grading.conceded(dog), worst, value,
                                         dog_exact=dog["best_response"]["method"] == "oracle"),
        "learning_curve": p.history,
        "params": params.as_dict(),
        "config": plain_cfg,
        **extra,
        "provenance": provenance(),
    }
    selfplay_curve(os.path.join(run_dir, CURVE), p.history, results,
                   f"self-play at speed ratio {params.speed_ratio:g}, seed {cfg.seed}")
    write_json(os.path.join(run_dir, RESULTS), results)
    return results


def summary(results: dict) -> str:
    """The graded self-play run in a few lines, as ``train/selfplay.py`` prints it."""
    dog, sheep, ref, tg = results["dog"], results["sheep"], results["reference_dog"], results["targets"]

    def named(graded):
        return ", ".join(f"{k} {v:.3f}" for k, v in graded["against_named_sheep"].items())

    def best(graded):
        b = graded["best_response"]
        value = grading.conceded(graded)
        return f"{value:.3f} ({b['method']})"

    lines = [
        f"self-play ({results['schedule']}) at speed ratio {results['speed_ratio']:g}, seed {results['seed']}: "
        f"{results['train_episodes']} episodes, {results['train_frames']} frames, {results['wall_seconds']:.0f} s",
        f"  dog {dog['model']} ({dog['algorithm']}, observation={dog['observation']}): best response escapes {best(dog)}",
        f"    named sheep escape: {named(dog)}",
        f"  reference dog {ref['dog']}: best response escapes {best(ref)}",
        "  game value (the min-max dog's, the floor): "
        + ("not solved (too large)" if results.get("game_value") is None else f"{results['game_value']:.3f}"),
        f"    named sheep escape: {named(ref)}",
    ]
    if tg.get("dog_above_game_value") is not None:
        lines.append(f"  dog's exploitability: {100 * tg['dog_above_game_value']:+.1f} points above the game value "
                     f"(target <= {100 * tg['dog_value_target']:.0f}: {'met' if tg['dog_value_target_met'] else 'not met'})")
    if dog.get("selected"):
        lines.append(f"  dog chosen at {dog['selected']['episodes']} episodes (least exploitable: its exact best "
                     f"response escaped {dog['selected']['best_response']:.3f} at that grading)")
    if tg["dog_extra_escapes"] is not None:
        lines.append(f"  dog concedes {100 * tg['dog_extra_escapes']:+.1f} points vs the reference "
                     f"(target <= {100 * tg['dog_target']:.0f}: {'met' if tg['dog_target_met'] else 'not met'})")
    if sheep.get("selected"):
        chosen = sheep["selected"]
        lines.append(f"  sheep chosen at {chosen['episodes']} episodes (least exploitable: kept "
                     f"{chosen['validation_worst_case']:.3f} against its strongest dog on "
                     f"{chosen['validation_episodes']} validation starts)")
    if sheep.get("worst_case"):
        worst = sheep["worst_case"]
        value = results.get("game_value")
        lines.append(f"  sheep's worst case (the stronger of its best dog and the min-max dog): {worst['escape_rate']:.3f} "
                     f"[{worst['ci_low']:.3f}, {worst['ci_high']:.3f}]"
                     + ("" if value is None else f"; the game value, the most any sheep keeps in probability: {value:.3f}"))
    lines.append(f"  sheep {sheep['model']} ({sheep['algorithm']}) against the scripted dog:")
    lines += grading.format_grade(sheep["grade"], indent="    ")
    if results.get("exploitability") is not None:  # the headline, last
        lines.append(f"  {format_exploitability(results['exploitability'])}")
    return "\n".join(lines)
