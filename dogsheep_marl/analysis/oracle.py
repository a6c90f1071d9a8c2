"""The exact oracle: the best sheep against a given dog, by dynamic programming.

The game is invariant under rotating the whole picture, so a state is the
relative state ``(rs, Δθ)`` (spec, *Observations*); the oracle solves it with the
dog standing at angle 0, the sheep at polar angle ``Δθ``, every step computed by
:mod:`dogsheep_marl.rules` (``move_sheep``, ``move_dog``, ``separation``,
``outcome``, ``relative_angle``) on NumPy arrays.

**Value.** The *margin* of a state is the best, over the sheep's strategies, of
the smallest ``distance to the dog − c`` at the end of a step, over every step
until the sheep reaches the rim:

    m(x) = max over actions a of  min(gap(x, a), m(x'))   (m(x') left out when rs' ≥ R),

where ``gap = separation − c`` after the step and ``x'`` the state after it. The
rules capture when ``separation ≤ c`` (tested before the escape), so the sheep
escapes from ``x`` against this dog exactly when ``m(x) > 0``, and its best
escape probability is the measure of ``{m > 0}`` under the spawn
distribution. No outcome is tested at the start, as in the rules. The
recursion plays on through captures rather than stopping at them: this changes
no positive value, makes ``m + c`` the largest capture distance from which the
sheep still escapes (so the tables for two capture distances differ by a
constant), and gives the value a slope across the boundary of the escapable
set instead of a plateau just below zero, which is what lets linear
interpolation place that boundary accurately on a modest grid.

**Sweep.** ``rs²`` grows by at least ``vs²`` every step (``|δ| ≤ π/2``), so every
play is finite and a step from one radial layer of :class:`LayerGrid` lands on
a later one: the tables are filled from the rim inwards in one sweep, with no
iteration. The DP ignores ``max_cycles`` (the longest play, a tangential
spiral, takes ``(R/vs)²`` steps).

**Not dawdling.** The margin gives no credit for escaping sooner, so the
oracle's choice is lexicographic: among the actions whose margin, clipped at a
safety level ``κ`` (:func:`default_safety`), is within a rounding tolerance of
the best clipped margin, it takes the one with the fewest steps to the rim
(the DP's second table, filled by the same rule), and among those nearly as
quick (within half a step) the one with the largest margin. A sheep whose
margin exceeds ``κ`` thus runs the quickest way out that keeps ``c + κ`` from
the dog; one below it plays for the largest margin.

**Actions.** ``params.sheep_action`` decides: ``"discrete"`` and the two-action
sets (``"attenuated"``, eq. 19, and ``"fixed"``) exactly; ``"continuous"`` by
``Resolution.n_actions`` evenly spaced actions in ``[−1, 1]``, refined
``Resolution.refine`` times around the best one (each rounded to float32, so
the policy's actions mean in the environment exactly what they meant in the
DP); the resolution is shown converged by ``benchmarks/oracle_solve.py``.

**Other dogs.** ``dog`` may be any vectorised function ``dog(rs, Δθ) -> s``
(the arc fraction in ``[−1, 1]``, as :func:`rules.dog_arc_fraction` gives it),
and the result is the sheep's exact best response to it. A dog that also reads
the time features (``t/max_cycles``, ``r_birth/R``) is not such a function:
:func:`dog_from_policy` freezes them at given values and the solution is the
best response to *that* frozen dog. Against the real, time-varying dog it is
neither an upper nor a lower bound in general; play the oracle sheep against
the real dog (:func:`dogsheep_marl.evaluation.play`) to measure what it
actually achieves, which bounds the best response from below.

**The best dog.** :func:`solve_best_dog` solves the min-max margin DP, ``m(x) =
min over dog candidates of max over sheep actions of min(gap, m(x'))``, by the
same sweep: the best stationary deterministic dog reading ``(rs, Δθ)`` against a
sheep that knows its rule (:class:`MinMaxDog` evaluates it between nodes by the
same one-step look-ahead; :class:`BestDog` is its policy). ``docs/game_value.md``
has the game's value beside eq. 11's, and where the DP's min-max value can be
trusted (roll-outs, robust margins).

**The best dog against a given sheep.** :func:`solve_dog_response` swaps the
roles: the sheep's action at every state is a given policy's, and the dog
takes the candidate that leaves it the least margin, ``m(x) = min over c of
min(gap(x, a(x), c), m(x'))``. What the sheep keeps against that dog is its
*exploitability* (self-play's ``selfplay.sheep_selection=least_exploitable``);
:class:`ResponseDog` plays it against the real sheep, whose move it reads off
the observation both agents see.

**Where the parts live.** This module holds the solves (:func:`solve`,
:func:`solve_best_dog`, :func:`solve_dog_response`), their cache key
(:func:`cache_fields`, :data:`SOLVER_VERSION`) and every name below, imported
from: :mod:`.oracle_resolution` (:class:`Resolution`, the actions tried),
:mod:`.oracle_dogs` (dogs as functions of ``(rs, Δθ)``), :mod:`.oracle_solver`
(the DP against a given dog), :mod:`.oracle_minmax` (the min-max dog's DP),
:mod:`.oracle_solutions` (the solved tables and their policies),
:mod:`.oracle_response` (the best dog against a given sheep), :mod:`.oracle_cost`
(the cost guard), :mod:`.oracle_grid` and :mod:`.oracle_cache`.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from pathlib import Path

import numpy as np

from ..errors import OracleTooLarge  # noqa: F401  (importable from here, as it always was)
from ..params import GameParams
from ..policies import decode  # noqa: F401  (importable from here, as it always was)
from . import oracle_cache, oracle_recent
from .oracle_cost import (  # noqa: F401
    ACTION_CAUSES, DEFAULT_GAME, BEST_DOG_OPEN, DEFAULT_MAX_MB, DEFAULT_MAX_SECONDS, MAX_MB_ENV, MAX_SECONDS_ENV,
    MB, TIME_PER_ACTION, TIME_PER_NODE, OracleCost, dog_candidate_count, refuse_if_large, tried_per_node,
    check_cost, cost_limits, estimate_cost)
from .oracle_dogs import dog_on_grid, dog_from_policy, policy_on_states, scripted_dog  # noqa: F401
from .oracle_grid import LayerGrid
from .oracle_minmax import MinMaxDog, MinMaxSolver
from .oracle_resolution import RESOLUTIONS, Resolution, resolution_named, action_values, dog_candidates  # noqa: F401
from .oracle_response import DogResponseSolution, ResponseDog, ResponseSolver  # noqa: F401
from .oracle_solutions import (  # noqa: F401
    BestDog, BestDogSolution, MarginTables, OracleSheep, OracleSolution, check_states, dog_actions)
from .oracle_solver import MARGIN_TOLERANCE, POINTS_PER_CHUNK, STEP_TIE, choose_action, Solver, default_safety  # noqa: F401

SOLVER_VERSION = 1
"""The version of the tables' definition, part of every cache key. Bump it by
hand when a change to :mod:`dogsheep_marl.rules`, this solver (this module and
the ``oracle_*`` modules it imports) or :class:`LayerGrid` changes what a solve
computes (a table's values, its grid, the choice rule); a change that leaves
every table as it was (a comment, a speed-up with identical results) keeps it,
and so keeps the cache."""
CODE_VERSION = SOLVER_VERSION  # the name other modules read (report provenance)


def cache_fields(params: GameParams, resolution: Resolution, dog_digest: str, safety: float,
                 best_dog: bool = False) -> dict:
    """What the tables depend on, and nothing else: the fields of the cache key
    (:func:`oracle_cache.make_key`). ``dog_digest``: the SHA-256 of the dog's
    arc fraction at every node (float64). ``best_dog``: the key of
    :func:`solve_best_dog` (``dog_digest`` then names the dog's rule, not a
    table), with the marker ``best_dog``: the dog's action set and, for the
    continuous one, ``n_dog_actions``; :func:`solve`'s keys are unchanged."""
    fields = {
        "solver": SOLVER_VERSION,
        "game": [params.radius, params.dog_speed, params.speed_ratio, params.capture_distance],
        "sheep_action": params.sheep_action,
        "fixed_deflection": params.fixed_deflection if params.sheep_action == "fixed" else None,
        "n_deflections": params.n_deflections if params.sheep_action == "discrete" else None,
        "dog": dog_digest,
        "resolution": [resolution.n_theta, resolution.n_actions, resolution.refine, resolution.radial],
        "safety": float(safety),
    }
    if best_dog:
        fields["best_dog"] = {
            "dog_action": params.dog_action,
            "n_dog_actions": resolution.n_dog_actions if params.dog_action == "continuous" else None,
        }
    return fields


def solve(params: GameParams, dog=None, resolution=None, cache=True, safety: float | None = None,
          max_bytes: float | None = None, max_seconds: float | None = None,
          allow_large: bool = False) -> OracleSolution:
    """Solve the game of ``params`` for the sheep against ``dog``.

    ``dog``: ``None`` for eq. 11's scripted dog of ``params.dog_action``, or a
    vectorised function ``(rs, Δθ) -> s`` (module docstring). ``resolution``: a
    :class:`Resolution`, a name in :data:`RESOLUTIONS`, or ``None`` for
    ``"default"``. ``cache``: ``True`` for :func:`oracle_cache.cache_dir`, a
    folder, or ``False``. ``safety``: ``κ`` (:func:`default_safety` if ``None``).

    **Cost guard.** Before anything is allocated, :func:`estimate_cost` is
    compared with ``max_bytes`` (bytes of the two tables) and, if the tables
    are not in the cache, ``max_seconds`` (of the sweep); ``None`` takes
    :func:`cost_limits` (``$DOGSHEEP_ORACLE_MAX_MB``, ``$DOGSHEEP_ORACLE_MAX_SECONDS``,
    else 200 MB and 120 s). Over either, :class:`OracleTooLarge` names the
    parameter that makes the solve large, the estimate and how to allow it;
    ``allow_large=True`` turns the guard off.

    The cache key holds every field the tables depend on (:func:`cache_fields`):
    ``R``, ``Vd``, ``η``, ``c``, the action set (with ``fixed_deflection`` or
    ``n_deflections`` where they matter), a digest of the dog's action at every
    node, the resolution, ``κ`` and :data:`SOLVER_VERSION`. A cache that cannot
    be written (a full disk, a read-only folder) gives a warning, not an error.
    """
    resolution, safety, cost, limits = _prepare(params, resolution, safety, max_bytes, max_seconds, allow_large)
    dog = scripted_dog(params) if dog is None else dog
    grid = LayerGrid(params.radius, params.sheep_speed, resolution.n_theta, resolution.radial)
    dog_table = dog_on_grid(dog, grid)
    dog_digest = hashlib.sha256(dog_table.tobytes()).hexdigest()
    key = oracle_cache.make_key(cache_fields(params, resolution, dog_digest, safety))
    solved = lambda: _solved(params, grid, cost, limits, cache, key, {},  # noqa: E731
                             lambda tables: Solver(params, grid, resolution, safety, tables["margin"], tables["steps"]),
                             lambda solver: solver.sweep(dog_table))
    solver = solved() if cache else _recalled(key, solved, params, cost, limits, "solve")  # uncached: solved once per process
    return OracleSolution(solver, resolution, dog, key)


def _prepare(params, resolution, safety, max_bytes, max_seconds, allow_large, best_dog=False):
    """The arguments :func:`solve` and :func:`solve_best_dog` share, checked,
    and the cost guard's test of the tables' size: ``(resolution, safety,
    cost, limits)``, ``limits`` ``None`` when the guard is off."""
    if not isinstance(params, GameParams):
        raise ValueError(f"invalid params={params!r}: must be a GameParams")
    resolution = resolution_named(resolution)
    safety = default_safety(params) if safety is None else safety
    if isinstance(safety, bool) or not isinstance(safety, (int, float)) or not 0 < safety < math.inf:
        raise ValueError(f"invalid safety={safety!r}: must be a finite number > 0")
    if not isinstance(allow_large, bool):
        raise ValueError(f"invalid allow_large={allow_large!r}: must be True or False")
    cost = estimate_cost(params, resolution, best_dog)
    limits = None if allow_large else cost_limits(max_bytes, max_seconds)
    if limits is not None:
        refuse_if_large(params, cost, limits, check_time=False, call="solve_best_dog" if best_dog else "solve")
    return resolution, float(safety), cost, limits


def _recalled(key, solve, params, cost, limits, call):
    """``solve()``'s solver, or the one this process already solved under ``key``
    (:mod:`.oracle_recent`); the cost guard's time limit is applied first, as it is
    to every solve that is not read from the disk cache."""
    if limits is not None:
        refuse_if_large(params, cost, limits, check_bytes=False, call=call)
    return oracle_recent.recall(key, solve)


def _solved(params, grid, cost, limits, cache, key, extra_tables: dict, make_solver, sweep, call="solve"):
    """A solver over tables read from the cache, or else (the cost guard's time
    test passed) built by ``sweep`` and stored. The tables: ``margin`` and
    ``steps`` (float32) and ``extra_tables`` (name: dtype), each ``grid.shape``."""
    directory = None if cache is True else Path(cache) if cache else None
    cache_cap = oracle_cache.size_cap() if cache else None  # a bad $DOGSHEEP_CACHE_MAX_MB fails before the sweep
    dtypes = {"margin": np.float32, "steps": np.float32, **extra_tables}
    shapes = {name: grid.shape for name in dtypes}
    stored = oracle_cache.load(key, directory, shapes) if cache else None
    if stored is not None and any(stored[name].dtype != dtype for name, dtype in dtypes.items()):
        stored = None  # not this table (only a key collision could do it)
    if stored is None and limits is not None:
        refuse_if_large(params, cost, limits, check_bytes=False, call=call)  # a cached table costs no sweep
    tables = stored or {name: np.zeros(grid.shape, dtype) for name, dtype in dtypes.items()}
    solver = make_solver(tables)
    if stored is None:
        sweep(solver)
        if cache:
            try:
                oracle_cache.store(key, tables, directory, cache_cap)
            except OSError as err:  # the solution stands; only its copy on disk is lost
                warnings.warn(f"oracle cache: could not store {oracle_cache.path_for(key, directory)} ({err}); "
                              "the solution is not cached", RuntimeWarning, stacklevel=3)
    return solver


def solve_best_dog(params: GameParams, resolution=None, cache=True, safety: float | None = None,
                   max_bytes: float | None = None, max_seconds: float | None = None,
                   allow_large: bool = False) -> BestDogSolution:
    """The value of the game: the best stationary deterministic dog that reads
    ``(rs, Δθ)``, against the sheep's best response to it, by the min-max
    margin DP

        m(x) = min over dog candidates c of  max over sheep actions a of  min(gap(x, a, c), m(x')),

    swept from the rim inwards in one pass like :func:`solve` (the dog's rule
    is known to the sheep, so the sheep answers the dog's choice). The sheep's
    actions are :func:`solve`'s (``params.sheep_action``, ``resolution``); the
    dog's candidates at a state are :func:`dog_candidates` (``n_dog_actions``
    evenly spaced arc fractions for the ``"continuous"`` dog action set, the
    three actions for ``"discrete"``) and eq. 11's own choice there, so the
    best dog concedes no more than eq. 11 on the grid (ties go to eq. 11). How
    the dog is evaluated between nodes: :class:`MinMaxDog`.

    The arguments, the cost guard (:func:`estimate_cost` with ``best_dog=True``)
    and the cache are :func:`solve`'s; the key is :func:`cache_fields` with the
    ``best_dog`` marker and ``n_dog_actions``. Returns a
    :class:`BestDogSolution`: ``escape_probability(spawn)`` is what the best
    dog concedes, ``policy()`` the oracle sheep against it, ``dog_policy()``
    the best dog as a policy.
    """
    resolution, safety, cost, limits = _prepare(params, resolution, safety, max_bytes, max_seconds, allow_large,
                                                best_dog=True)
    grid = LayerGrid(params.radius, params.sheep_speed, resolution.n_theta, resolution.radial)
    key = oracle_cache.make_key(cache_fields(params, resolution, "min-max", safety, best_dog=True))
    solver = _solved(params, grid, cost, limits, cache, key, {"dog": np.float64},
                     lambda tables: MinMaxSolver(params, grid, resolution, safety, tables["margin"], tables["steps"],
                                                  tables["dog"], dog_candidates(params, resolution)),
                     lambda solver: solver.sweep(solver.dog_table), call="solve_best_dog")
    return BestDogSolution(solver, resolution, MinMaxDog(solver), key)


def oracle_escape_rate(params: GameParams, spawn: str | None = None, n: int = 2048, **solve_kwargs) -> float:
    """The oracle's escape probability under ``spawn`` (default
    ``params.sheep_spawn``); ``solve_kwargs`` go to :func:`solve`."""
    return solve(params, **solve_kwargs).escape_probability(spawn, n)


def solve_dog_response(params: GameParams, sheep, resolution=None, safety: float | None = None,
                       max_bytes: float | None = None, max_seconds: float | None = None,
                       allow_large: bool = False) -> DogResponseSolution:
    """The sheep's exploitability: the best stationary dog reading ``(rs, Δθ)``
    against a given sheep, by the margin DP with the roles of :func:`solve`
    swapped,

        m(x) = min over dog candidates c of  min(gap(x, a(x), c), m(x')),

    where ``a(x)`` is the sheep's own action at ``x`` and the candidates are
    :func:`solve_best_dog`'s (eq. 11's choice among them, so the dog leaves no
    more margin than eq. 11 on the grid). Swept from the rim inwards in one
    pass like :func:`solve`.

    ``sheep``: a sheep policy (observation batch → action batch of the game's
    sheep action set), read on the nodes with its time features frozen
    (:func:`policy_on_states`: step 0, born where it stands); a sheep that
    reads the time features is thus seen as on its first step everywhere.
    :meth:`DogResponseSolution.dog_policy` plays the real sheep: its escape
    rate against it (:func:`dogsheep_marl.evaluation.evaluate`) is what the
    sheep is measured to keep against a dog that knows its rule, an upper
    bound on its worst case over dogs. Used once per sheep, so not cached;
    the cost guard is :func:`solve`'s (the sweep tries ``n_dog_actions + 1``
    dog choices per node instead of the sheep's actions).
    """
    if not callable(sheep) or getattr(sheep, "agent", "sheep") != "sheep":
        raise ValueError(f"invalid sheep={sheep!r}: must be a sheep policy (observation batch -> action batch)")
    resolution, safety, cost, limits = _prepare(params, resolution, safety, max_bytes, max_seconds, allow_large)
    grid = LayerGrid(params.radius, params.sheep_speed, resolution.n_theta, resolution.radial)
    actions = policy_on_states(sheep, params)
    digest = oracle_recent.policy_digest(sheep, lambda: actions(np.asarray(grid.rs)[:, None],
                                                                np.asarray(grid.dtheta)[None, :]))
    key = oracle_cache.make_key(cache_fields(params, resolution, f"dog-response:{digest}", safety))
    solver = _recalled(key, lambda: _solved(  # the same sheep's best dog is solved once per process
        params, grid, cost, limits, False, None, {"dog": np.float64},
        lambda tables: ResponseSolver(params, grid, resolution, safety, tables["margin"], tables["steps"], tables["dog"],
                                       actions, dog_candidates(params, resolution)),
        lambda solver: solver.sweep(solver.dog_table), call="solve_dog_response"), params, cost, limits, "solve_dog_response")
    return DogResponseSolution(solver, resolution, sheep)
