"""The grade: one honest number for any sheep, paired against the oracle on the same starts.

Every graded result in the project (``train/dqn.py``, ``train/ddpg.py``,
self-play, the reproduction report, ``dogsheep evaluate`` and
:func:`dogsheep_marl.grade`) comes from :func:`grade`:

1. The sheep and the **oracle of the sheep's own action set**
   (:func:`dogsheep_marl.analysis.oracle.solve`) are played against the same
   dog from the same canonical start states (:func:`evaluation.start_states`).
   Each start is a pair: (oracle escapes?, sheep escapes?).
2. From the pairs:

   * ``escape_rate`` with its 95% Wilson interval (``escape_ci_low/high``);
   * ``oracle_escape_rate``, the oracle's on the *same* starts, with its interval;
   * ``regret_points = 100 · (oracle − sheep)``, with a paired 95% interval
     (Newcombe's score interval for a difference of paired proportions, which
     stays inside [−100, 100]);
   * ``fraction_of_oracle = sheep escapes ÷ oracle escapes`` on those starts;
   * ``beats_oracle``: the number of starts the sheep escapes and the oracle
     does not. The oracle is the best sheep only up to the DP's resolution, so
     this should be about zero; a non-zero count is a flag on the oracle's
     resolution (``oracle_flag``), shown beside the fraction, never folded into it.

3. Beside it, so that a reader sees what the ceiling means:

   * ``robust``: for margins ``k`` in :data:`MARGINS` (0.5, 2 and 5 distance
     units), the oracle's escape probability restricted to starts whose margin
     (the DP's value: how far the best escape stays beyond the capture
     distance) exceeds ``k``, as the DP's integral over the spawn
     (``ceiling``), the share of the graded starts that have it (``starts``)
     and the sheep's escape rate on those starts (``escape_rate``). Where most
     of a ceiling is knife-edge, ``ceiling`` at 0.5 is far below the whole one;
   * ``dp``: the DP's integral of the escapable set over the spawn
     distribution (``escape_probability``), an *estimate* whose
     ``resolution_error`` is its difference from the ``"fine"`` resolution's
     (``None`` when not measured), and ``above_dp``: whether the sheep's
     escape rate is above it by more than that error and its own Wilson
     interval (a flag, never a result above 100%);
   * ``paper``: the first :data:`PAPER_EPISODES` of the same starts, the
     paper's 500-episode figure, as its own labelled column;
   * ``baselines``: the straight and random sheep (exact deflections, as the
     two-action sets cannot run straight) and the ``away`` sheep of the sheep's
     own action set, on the same starts;
   * ``saturation_rate`` (continuous action sets: the share of starts where the
     sheep's first action is clipped, ``|a| > 0.999``) and ``truncation_rate``
     (the share of episodes ended by the time-out), so a sheep that waits or
     saturates shows in the grade itself.

Targets: one constant per metric, :data:`TARGETS`.

The oracle is solved for the scripted dog of eq. 11 (``dog=None``, the
default) or for any dog given as ``oracle_dog``, a vectorised function
``(rs, Δθ) -> s`` (:func:`~dogsheep_marl.analysis.oracle.dog_from_policy`).
A dog that reads only ``(rs, Δθ)`` (:func:`reads_relative_state_only`: a
learned relative dog, the min-max dog) gets its ``oracle_dog`` derived and
solved uncached. For a dog it cannot be solved for (one reading the time
features), the oracle fields are ``None``.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from . import evaluation, rules
from .analysis import oracle as oracle_module
from .errors import OracleTooLarge
from .ops import NUMPY
from .params import GameParams
from .policies import AwaySheep, RandomSheep, ScriptedDog, StraightSheep, make_policy
from .rules import Outcome

GRADE_VERSION = "2"
FINAL_EPISODES = 10_000  # the final grade's episodes
PAPER_EPISODES = 500  # §6: "that of simulation episodes is 500"
MARGINS = (0.5, 2.0, 5.0)  # distance units: the robust part of the ceiling
SATURATED = 0.999  # |a| above this counts as a clipped (saturated) continuous action
# One target per metric, everywhere (results.json, runs.csv, summaries, docs, CLI).
TARGETS = {"fraction_of_oracle": 0.95}
Z95 = evaluation.Z95


def paired_difference_interval(both: int, only_first: int, only_second: int, neither: int, z: float = Z95):
    """The 95% interval of ``p1 − p2`` for paired binary outcomes (Newcombe
    1998, method 10: Wilson score intervals of each margin combined with the
    pairs' correlation). ``both``: pairs where both succeed; ``only_first``:
    the first succeeds, the second fails; and so on. Always inside [−1, 1]."""
    n = both + only_first + only_second + neither
    if n <= 0:
        return (math.nan, math.nan)
    p1, p2 = (both + only_first) / n, (both + only_second) / n
    l1, u1 = evaluation.wilson_interval(both + only_first, n, z)
    l2, u2 = evaluation.wilson_interval(both + only_second, n, z)
    rows = (both + only_first) * (only_second + neither) * (both + only_second) * (only_first + neither)
    phi = (both * neither - only_first * only_second) / math.sqrt(rows) if rows > 0 else 0.0
    diff = p1 - p2
    low = diff - math.sqrt(max(0.0, (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2))
    high = diff + math.sqrt(max(0.0, (u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2))
    return (max(-1.0, low), min(1.0, high))


def _is_scripted(dog) -> bool:
    return dog is None or isinstance(dog, ScriptedDog)


# The scripted dog's plays that every learned sheep of one game meets alike (the
# oracle's escapes on a set of starts, the baselines' escape rates) are kept, per
# process in memory and on disk in the oracle's cache folder (keyed by the game,
# the starts, the oracle's table and the grading code), so a sweep plays each once.
_PLAYS: dict = {}
_KEEP_PLAYS = 16


def _remembered(fields: dict, compute) -> dict:
    """``compute()`` (a dict of arrays), or what it gave before for the same ``fields``."""
    from .analysis import oracle_cache
    from .provenance import code_hash

    key = oracle_cache.make_key({**fields, "protocol": evaluation.PROTOCOL_VERSION, "grade_code": code_hash("grade")})
    if key in _PLAYS:
        return _PLAYS[key]
    arrays = oracle_cache.load(key)
    if arrays is None:
        arrays = compute()
        try:
            oracle_cache.store(key, arrays)
        except OSError as err:  # a cache that cannot be written costs time, not the answer
            warnings.warn(f"could not store a play in the oracle cache ({err})", RuntimeWarning, stacklevel=2)
    if len(_PLAYS) >= _KEEP_PLAYS:
        _PLAYS.pop(next(iter(_PLAYS)))
    _PLAYS[key] = arrays
    return arrays


def _oracle_episodes(solution, dog, params: GameParams, starts, n: int, seed: int) -> dict:
    """The oracle's episodes from the starts against the scripted dog (remembered)."""
    def compute():
        return dict(evaluation.play(solution.policy(), dog, params, starts))

    fields = {"play": "oracle", "params": params.as_dict(), "solution": solution.key, "n": n, "seed": seed}
    return _remembered(fields, compute)


def _oracle_escapes(solution, dog, params: GameParams, starts, n: int, seed: int, cacheable: bool) -> np.ndarray:
    """Which of the starts the oracle escapes from against ``dog`` (remembered for the
    scripted dog, under the game's motion alone: the rewards change no move)."""
    if not cacheable:
        return _escapes(evaluation.play(solution.policy(), dog, params, starts))
    fields = {"play": "oracle escapes", "params": _motion(params), "n": n, "seed": seed, "solution": solution.key}
    return _remembered(fields, lambda: {"escaped": _escapes(_oracle_episodes(solution, dog, params, starts, n, seed))})["escaped"]


def _motion(params: GameParams) -> dict:
    """The game's fields that decide its moves and outcomes (not its rewards)."""
    return {k: v for k, v in params.as_dict().items() if k not in ("timeout_reward", "timeout_scale")}


def _is_oracle_of(sheep, params: GameParams, resolution) -> bool:
    """Whether ``sheep`` is the oracle the grade compares it with (its episodes are then the oracle's)."""
    solution = getattr(sheep, "solution", None)
    if not isinstance(sheep, oracle_module.OracleSheep) or solution is None:
        return False
    return solution.key == oracle_module.solve(params, resolution=resolution).key


def _resolution_error(params: GameParams, dp: float, oracle_dog, cache) -> float | None:
    """The DP integral's change from the default to the ``"fine"`` resolution
    (``None``, with a warning, where the oracle's cost guard refuses the fine solve)."""
    try:
        fine = oracle_module.solve(params, dog=oracle_dog, resolution="fine", cache=cache)
    except OracleTooLarge as err:
        warnings.warn(f"the DP's resolution error is not measured: {err}", RuntimeWarning, stacklevel=3)
        return None
    return abs(fine.escape_probability() - dp)


def _escapes(episodes) -> np.ndarray:
    return episodes["outcome"] == Outcome.ESCAPED


def _saturation_rate(sheep, params: GameParams, starts):
    """The share of starts where a continuous sheep's first action is clipped."""
    if params.sheep_action != "continuous":
        return None
    obs = evaluation.first_observations(starts, params)
    actions = sheep(obs)
    if hasattr(actions, "detach"):
        actions = actions.detach().cpu().numpy()
    return float(np.mean(np.abs(np.asarray(actions, np.float64).reshape(-1)) > SATURATED))


def _baselines(dog, params: GameParams, starts, seed: int, scripted: bool) -> dict:
    """The baselines' escape rates on the starts (remembered for the scripted dog)."""
    def compute():
        continuous = params.replace(sheep_action="continuous")
        out = {}
        for name, sheep, game in (("straight", StraightSheep(continuous), continuous),
                                  ("random", RandomSheep(continuous), continuous),
                                  ("away", AwaySheep(params), params)):
            if hasattr(sheep, "seed"):
                sheep.seed(seed + 1)
            out[name] = np.array(np.mean(_escapes(evaluation.play(sheep, _same_dog(dog, game), game, starts))))
        return out

    n = int(starts[0].shape[0])
    rates = compute() if not scripted else _remembered(
        {"play": "baselines", "params": _motion(params), "n": n, "seed": seed}, compute)
    return {name: float(rates[name]) for name in ("straight", "random", "away")}


def _same_dog(dog, game: GameParams):
    """The dog for a baseline's game: the scripted dog is remade for it (its
    action set does not depend on the sheep's), any other dog is kept."""
    return ScriptedDog(game) if isinstance(dog, ScriptedDog) else dog


def grade(sheep, params: GameParams, dog=None, n_episodes: int = FINAL_EPISODES, seed: int = 0, *,
          oracle_dog=None, oracle: bool = True, resolution=None, resolution_error: bool = True, cache=True,
          paper_episodes: int = PAPER_EPISODES, baselines: bool = True, backend: str = "numpy") -> dict:
    """Grade ``sheep`` in the game ``params`` against ``dog`` (module docstring).

    ``dog``: a dog policy, ``None`` for eq. 11's scripted dog. ``oracle_dog``:
    for another dog, the same dog as a function ``(rs, Δθ) -> s`` for the
    oracle (``None``: derived from a dog that reads only ``(rs, Δθ)``, see
    :func:`reads_relative_state_only`, and solved uncached; for any other dog,
    no oracle fields).
    ``oracle=False`` leaves the oracle out (its fields ``None``).
    ``resolution``: the DP's (default ``"default"``). ``resolution_error``:
    measure the DP integral's error against the fine resolution (a second,
    slower solve, cached like the first). ``cache``: as for
    :func:`~dogsheep_marl.analysis.oracle.solve`; ``False`` for a one-off dog.
    ``backend``: :func:`evaluation.play`'s, for the sheep's episodes.
    Returns a flat dict of the fields the module docstring names.
    """
    if not isinstance(params, GameParams):
        raise ValueError(f"invalid params={params!r}: must be a GameParams")
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
        raise ValueError(f"invalid n_episodes={n_episodes!r}: must be an integer >= 1")
    scripted = _is_scripted(dog)
    dog = ScriptedDog(params) if dog is None else dog
    if not scripted and oracle_dog is None and oracle and reads_relative_state_only(dog):
        # A dog reading only (rs, Δθ) (a learned relative dog, the min-max dog): its best response is
        # solved as the DP's dog function, once, and not cached (docs/grading.md).
        oracle_dog, cache = oracle_module.dog_from_policy(dog, params), False
    starts = evaluation.start_states(int(n_episodes), params, seed)
    if hasattr(sheep, "seed"):
        sheep.seed(seed + 1)
    if scripted and oracle and oracle_dog is None and _is_oracle_of(sheep, params, resolution):
        episodes = _oracle_episodes(sheep.solution, dog, params, starts, int(n_episodes), seed)  # played once
    else:
        episodes = evaluation.play(sheep, dog, params, starts, backend)
    summary = evaluation.summarize(episodes)
    escaped = _escapes(episodes)
    n = int(escaped.size)
    result = {
        "grade_version": GRADE_VERSION, "protocol_version": evaluation.PROTOCOL_VERSION, "seed": seed,
        "episodes": n, "dog": "scripted" if scripted else repr(dog),
        "escape_rate": summary["escape_rate"], "escape_ci_low": summary["ci_low"], "escape_ci_high": summary["ci_high"],
        "mean_return": summary["mean_return"], "capture_rate": summary["capture_rate"],
        "truncation_rate": summary["truncation_rate"], "mean_length": summary["mean_length"],
        "by_birth_region": summary["by_birth_region"],
        "saturation_rate": _saturation_rate(sheep, params, starts),
    }
    k = min(int(paper_episodes), n)
    paper_low, paper_high = evaluation.wilson_interval(int(escaped[:k].sum()), k)
    result["paper"] = {"episodes": k, "escape_rate": float(escaped[:k].mean()), "ci_low": paper_low,
                       "ci_high": paper_high, "mean_return": float(np.mean(episodes["sheep_return"][:k]))}
    if oracle:
        result.update(_oracle_fields(escaped, params, dog, starts, seed, scripted, oracle_dog, resolution,
                                     resolution_error, cache))
    else:
        result.update(dict.fromkeys(ORACLE_FIELDS))
    result["baselines"] = _baselines(dog, params, starts, seed, scripted) if baselines else None
    return result


ORACLE_FIELDS = ("oracle_escape_rate", "oracle_ci_low", "oracle_ci_high", "regret_points", "regret_points_low",
                 "regret_points_high", "fraction_of_oracle", "beats_oracle", "oracle_flag", "robust", "dp")


def _oracle_fields(escaped, params, dog, starts, seed, scripted, oracle_dog, resolution, resolution_error, cache):
    if not scripted and oracle_dog is None:
        return dict.fromkeys(ORACLE_FIELDS)
    solution = oracle_module.solve(params, dog=oracle_dog, resolution=resolution, cache=cache)
    oracle_escaped = _oracle_escapes(solution, dog, params, starts, escaped.size, seed, cacheable=scripted)
    n = int(escaped.size)
    both = int(np.sum(escaped & oracle_escaped))
    only_oracle = int(np.sum(oracle_escaped & ~escaped))
    only_sheep = int(np.sum(escaped & ~oracle_escaped))
    oracle_escapes = both + only_oracle
    low, high = paired_difference_interval(both, only_oracle, only_sheep, n - both - only_oracle - only_sheep)
    o_low, o_high = evaluation.wilson_interval(oracle_escapes, n)
    rs, theta_s, theta_d = starts
    margin = solution.value(rs, rules.relative_angle(theta_s, theta_d, NUMPY))
    robust = {}
    for k in MARGINS:
        mask = margin > k
        robust[f"{k:g}"] = {
            "ceiling": solution.escape_probability(margin_above=k),
            "starts": float(mask.mean()),
            "escape_rate": float(escaped[mask].mean()) if mask.any() else None,
        }
    dp = solution.escape_probability()
    error = _resolution_error(params, dp, oracle_dog, cache) if resolution_error else None
    rate = (both + only_sheep) / n
    sheep_low, _ = evaluation.wilson_interval(both + only_sheep, n)
    return {
        "oracle_escape_rate": oracle_escapes / n, "oracle_ci_low": o_low, "oracle_ci_high": o_high,
        "regret_points": 100 * (oracle_escapes / n - rate),
        "regret_points_low": 100 * low, "regret_points_high": 100 * high,
        "fraction_of_oracle": rate * n / oracle_escapes if oracle_escapes else None,
        "beats_oracle": only_sheep, "oracle_flag": only_sheep > 0,
        "robust": robust,
        "dp": {"escape_probability": dp, "resolution_error": error,
               "resolution": dataclasses.asdict(solution.resolution),
               "above_dp": bool(sheep_low > dp + (error or 0.0))},
    }


def target_met(metric: str, value) -> bool | None:
    """Whether ``value`` meets the one target of ``metric`` (:data:`TARGETS`)."""
    return None if value is None else value >= TARGETS[metric]


def format_grade(g: dict, indent: str = "  ") -> list[str]:
    """The grade in a few lines, as every summary prints it."""
    lines = [f"{indent}escape rate {g['escape_rate']:.4f} [{g['escape_ci_low']:.4f}, {g['escape_ci_high']:.4f}] over "
             f"{g['episodes']:,} episodes (paper's {g['paper']['episodes']}: {g['paper']['escape_rate']:.3f}); "
             f"mean return {g['mean_return']:.2f}; timed out {100 * g['truncation_rate']:.1f}%"
             + ("" if g["saturation_rate"] is None else f"; saturated at start {100 * g['saturation_rate']:.1f}%")]
    if g["oracle_escape_rate"] is None:
        lines.append(f"{indent}oracle: not solved for this dog")
    else:
        met = target_met("fraction_of_oracle", g["fraction_of_oracle"])
        flag = f"; FLAG: {g['beats_oracle']} starts escaped that the oracle does not (DP resolution)" \
            if g["oracle_flag"] else ""
        lines.append(f"{indent}oracle on the same starts {g['oracle_escape_rate']:.4f}: regret {g['regret_points']:.2f} "
                     f"points [{g['regret_points_low']:.2f}, {g['regret_points_high']:.2f}], "
                     f"{100 * g['fraction_of_oracle']:.1f}% of the oracle "
                     f"(target {100 * TARGETS['fraction_of_oracle']:.0f}%: {'met' if met else 'not met'}){flag}")
        robust = ", ".join(f"margin > {k}: {r['ceiling']:.3f}"
                           + ("" if r["escape_rate"] is None else f" (sheep {r['escape_rate']:.3f} there)")
                           for k, r in g["robust"].items())
        dp = g["dp"]
        err = "resolution error not measured" if dp["resolution_error"] is None else \
            f"± {100 * dp['resolution_error']:.3f} points (its change at the fine resolution)"
        lines.append(f"{indent}DP escape probability {dp['escape_probability']:.4f} {err}"
                     + ("; FLAG: the sheep is above it" if dp["above_dp"] else "") + f"; robust ceiling {robust}")
    if g["baselines"] is not None:
        lines.append(f"{indent}baselines on the same starts: " + ", ".join(f"{k} {v:.3f}" for k, v in g["baselines"].items()))
    return lines


# -- grading a dog ---------------------------------------------------------------------------
NAMED_SHEEP = ("straight", "random", "kinematic", "tangent", "away")
# The dog's target in self-play: it concedes to its best response at most this
# much more (escape probability) than the reference dog concedes to the oracle.
DOG_TARGET_EXTRA_ESCAPES = 0.03


def reads_relative_state_only(dog) -> bool:
    """Whether a dog policy is a function of ``(rs, Δθ)`` alone: the scripted
    dog, or a policy that says so (``reads_relative_state_only``, as learned
    dogs reading only the relative features do)."""
    return isinstance(dog, ScriptedDog) or bool(getattr(dog, "reads_relative_state_only", False))


def best_response(dog, params: GameParams, n_episodes: int, seed: int) -> dict:
    """The oracle's best response (the DP's) to a dog that reads only ``(rs, Δθ)``:
    its escape probability (``escape_probability``, the number graded) and its
    escape rate on the protocol's starts (``same_starts``). The scripted dog's
    solution is cached; any other dog's is solved once and not cached."""
    if not reads_relative_state_only(dog):
        raise ValueError(f"invalid dog={dog!r}: the oracle solves a best response only to a dog reading (rs, Δθ)")
    scripted = isinstance(dog, ScriptedDog)
    solution = oracle_module.solve(params, dog=None if scripted else oracle_module.dog_from_policy(dog, params),
                                   cache=scripted)
    same = evaluation.evaluate(solution.policy(), dog, params, n_episodes, seed)
    return {"method": "oracle", "escape_probability": float(solution.escape_probability()),
            "same_starts": same["escape_rate"], "ci_low": same["ci_low"], "ci_high": same["ci_high"]}


def grade_dog(dog, params: GameParams, n_episodes: int, seed: int) -> dict:
    """A dog against every named sheep (:data:`NAMED_SHEEP`: exact deflections,
    the ``away`` sheep in the game's own action set) and, where the DP can solve it,
    its oracle best response (``best_response`` is ``None`` otherwise)."""
    continuous = params.replace(sheep_action="continuous")
    named = {}
    for name in NAMED_SHEEP:
        game = params if name == "away" else continuous
        named[name] = evaluation.evaluate(make_policy(name, game), _same_dog(dog, game), game, n_episodes,
                                          seed)["escape_rate"]
    best = best_response(dog, params, n_episodes, seed) if reads_relative_state_only(dog) else None
    return {"against_named_sheep": named, "best_response": best}


def worst_case(sheep, params: GameParams, n_episodes: int, seed: int) -> dict:
    """A sheep's exploitability: its escape rate on the protocol's starts against
    the strongest of two dogs found from the rules alone, each played against
    the real sheep: its own best dog (:func:`~dogsheep_marl.analysis.oracle.solve_dog_response`,
    the dog's DP best response to this sheep) and the game's min-max dog
    (:func:`~dogsheep_marl.analysis.oracle.solve_best_dog`, cached). The DP sees
    the sheep with its time features frozen, so against a sheep that reads them
    its best dog can be the weaker of the two; the minimum bounds the sheep's
    worst case over all dogs from above either way. Returns ``escape_rate`` (the
    minimum) with its 95% interval, ``dog`` (which one), ``against`` (both
    escape rates) and ``dp`` (what the DP predicts against the sheep's own best
    dog). The sheep's own best dog is solved once and not cached."""
    dogs = {"best_response": oracle_module.solve_dog_response(params, sheep),
            "min_max_dog": oracle_module.solve_best_dog(params)}
    played = {name: evaluation.evaluate(sheep, solution.dog_policy(), params, n_episodes, seed)
              for name, solution in dogs.items()}
    against = {name: ev["escape_rate"] for name, ev in played.items()}
    strongest = min(against, key=against.get)
    ev = played[strongest]
    return {"method": "the stronger of its DP best-response dog and the min-max dog", "escape_rate": ev["escape_rate"],
            "ci_low": ev["ci_low"], "ci_high": ev["ci_high"], "dog": strongest, "against": against,
            "dp": float(dogs["best_response"].escape_probability()), "episodes": n_episodes}


def conceded(graded_dog: dict) -> float | None:
    """What a graded dog concedes to its best response: the oracle's escape
    probability, or a trained sheep's escape rate."""
    best = graded_dog["best_response"]
    if best is None:
        return None
    return best["escape_probability"] if best["method"] == "oracle" else best["escape_rate"]


def selfplay_targets(dog: dict, reference_dog: dict, sheep: dict) -> dict:
    """Self-play's targets, measured: the learned dog's extra escapes conceded
    over the reference dog's, and the learned sheep's ``fraction_of_oracle``
    (its grade against the scripted dog) against :data:`TARGETS`."""
    learned, reference = conceded(dog), conceded(reference_dog)
    extra = None if learned is None or reference is None else learned - reference
    fraction = sheep["fraction_of_oracle"]
    return {
        "dog_extra_escapes": extra,
        "dog_target": DOG_TARGET_EXTRA_ESCAPES,
        "dog_target_met": None if extra is None else extra <= DOG_TARGET_EXTRA_ESCAPES,
        "sheep_fraction_of_oracle": fraction,
        "sheep_target": TARGETS["fraction_of_oracle"],
        "sheep_target_met": target_met("fraction_of_oracle", fraction),
    }
