"""Grading a self-play run: the learned dog, the learned sheep, and a reference dog beside them.

* **A dog** is played against every named sheep (:data:`NAMED_SHEEP`, with
  ``sheep_action="continuous"``, see :mod:`.results`) and against its *best
  response* in the run's game. Where the dog's policy reads only the relative
  state ``(rs, Δθ)`` (:func:`reads_relative_state_only`), the best response is
  the oracle's (:func:`dogsheep_marl.analysis.oracle.solve` with the dog as a
  function ``dog(rs, Δθ) -> s``): exact. Its ``escape_probability`` is the
  measure of the escapable set (the number graded), ``same_starts`` the oracle
  sheep's escape rate against the dog on the evaluation's start states. For any
  other dog, the self-play run trains a fresh sheep against it instead
  (:mod:`.selfplay`), which bounds the best response from below.
* **A sheep** is graded against the scripted dog of eq. 11 by
  :func:`.results.grade`: its escape rate as a fraction of the oracle's.
"""

from __future__ import annotations

from .. import evaluation
from ..analysis.oracle import dog_from_policy, solve
from ..params import GameParams
from ..policies import ScriptedDog, make_policy
from . import results
from .models import OBSERVATION_FEATURES

NAMED_SHEEP = ("straight", "random", "kinematic", "tangent")
# The targets at the defaults: the learned dog concedes to its best
# response at most this many more escapes (as a fraction) than the scripted dog
# concedes to the oracle; the learned sheep escapes the scripted dog at least
# this fraction as often as the oracle.
DOG_TARGET_EXTRA_ESCAPES = 0.03
SHEEP_TARGET_FRACTION = 0.90


def reads_relative_state_only(dog) -> bool:
    """Whether a dog policy is a function of ``(rs, Δθ)`` alone: the scripted
    dog, or a learned dog whose network reads only the relative features."""
    if isinstance(dog, ScriptedDog):
        return True
    features = getattr(dog, "architecture", {}).get("features")
    return features is not None and set(features) <= set(OBSERVATION_FEATURES["relative"])


def against_named_sheep(dog, params: GameParams, n_episodes: int, seed: int) -> dict:
    """The escape rate of every named sheep against ``dog`` (continuous deflections)."""
    continuous = params.replace(sheep_action="continuous")
    return {name: evaluation.evaluate(make_policy(name, continuous), dog, continuous, n_episodes, seed)["escape_rate"]
            for name in NAMED_SHEEP}


def oracle_best_response(dog, params: GameParams, n_episodes: int, seed: int) -> dict:
    """The oracle's best response to a dog that reads only ``(rs, Δθ)`` (the
    scripted dog's is the cached solution of :func:`solve` with ``dog=None``)."""
    if not reads_relative_state_only(dog):
        raise ValueError(f"invalid dog={dog!r}: the oracle's best response is exact only for a dog reading (rs, Δθ)")
    solution = solve(params, dog=None if isinstance(dog, ScriptedDog) else dog_from_policy(dog, params))
    same = evaluation.evaluate(solution.policy(), dog, params, n_episodes, seed)
    return {"method": "oracle", "escape_probability": float(solution.escape_probability()),
            "same_starts": same["escape_rate"], "ci_low": same["ci_low"], "ci_high": same["ci_high"]}


def grade_dog(dog, params: GameParams, n_episodes: int, seed: int) -> dict:
    """A dog against the named sheep and, where it is exact, the oracle's best
    response (``best_response`` is ``None`` otherwise)."""
    best = oracle_best_response(dog, params, n_episodes, seed) if reads_relative_state_only(dog) else None
    return {"against_named_sheep": against_named_sheep(dog, params, n_episodes, seed), "best_response": best}


def grade_sheep(sheep, params: GameParams, n_episodes: int, seed: int) -> dict:
    """A sheep against the scripted dog, as a fraction of the oracle (:func:`.results.grade`)."""
    return results.grade(sheep, ScriptedDog(params), params, n_episodes, seed)


def conceded(graded_dog: dict) -> float | None:
    """What a graded dog concedes to its best response: the oracle's escape
    probability, or a trained sheep's escape rate."""
    best = graded_dog["best_response"]
    if best is None:
        return None
    return best["escape_probability"] if best["method"] == "oracle" else best["escape_rate"]


def targets(dog: dict, reference_dog: dict, sheep: dict) -> dict:
    """The issue's targets, measured: the learned dog's extra escapes conceded
    over the reference dog's, and the learned sheep's fraction of the oracle."""
    learned, reference = conceded(dog), conceded(reference_dog)
    extra = None if learned is None or reference is None else learned - reference
    fraction = sheep["fraction_of_oracle"]
    return {
        "dog_extra_escapes": extra,
        "dog_target": DOG_TARGET_EXTRA_ESCAPES,
        "dog_target_met": None if extra is None else extra <= DOG_TARGET_EXTRA_ESCAPES,
        "sheep_fraction_of_oracle": fraction,
        "sheep_target": SHEEP_TARGET_FRACTION,
        "sheep_target_met": None if fraction is None else fraction >= SHEEP_TARGET_FRACTION,
    }
