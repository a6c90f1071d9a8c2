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
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import rules
from ..errors import ConfigError, OracleTooLarge
from ..ops import NUMPY, ops_for
from ..params import GameParams
from ..policies import Policy, decode, deflection_to_action, scripted_dog_discrete, scripted_dog_fraction
from ..rules import Outcome
from . import oracle_cache
from .oracle_grid import LayerGrid

STEP_TIE = 0.5  # actions within half a step of the quickest count as equally quick
MARGIN_TOLERANCE = 1e-9  # times R: clipped margins this close count as equal
POINTS_PER_CHUNK = 1 << 18  # (state, action) pairs evaluated at once, bounding memory

SOLVER_VERSION = 1
"""The version of the tables' definition, part of every cache key. Bump it by
hand when a change to :mod:`dogsheep_marl.rules`, this solver or
:class:`LayerGrid` changes what a solve computes (a table's values, its grid,
the choice rule); a change that leaves every table as it was (a comment, a
speed-up with identical results) keeps it, and so keeps the cache."""
CODE_VERSION = SOLVER_VERSION  # the name other modules read (report provenance)


@dataclass(frozen=True)
class Resolution:
    """The DP's resolution: ``n_theta`` angles and ``radial`` layers per ``vs²``
    of ``rs²``; for the ``"continuous"`` action set, ``n_actions`` evenly spaced
    actions refined ``refine`` times around the best (each time trying the two
    actions half the last spacing either side of it), so the deflection is
    resolved to ``π / ((n_actions − 1)·2^refine)``. ``n_dog_actions``: only for
    :func:`solve_best_dog` with the ``"continuous"`` dog action set, the evenly
    spaced arc fractions in ``[−1, 1]`` the min-max dog chooses from (besides
    eq. 11's own choice); :func:`solve` ignores it, and it is not in its cache key."""

    n_theta: int = 720
    n_actions: int = 33
    refine: int = 4
    radial: int = 1
    n_dog_actions: int = 33

    def __post_init__(self):
        for name, lowest in (("n_theta", 8), ("n_actions", 3), ("refine", 0), ("radial", 1), ("n_dog_actions", 3)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lowest:
                raise ValueError(f"invalid Resolution.{name}={v!r}: must be an integer >= {lowest}")
        if self.n_theta % 2:
            raise ValueError(f"invalid Resolution.n_theta={self.n_theta}: must be even (nodes at Δθ = 0 and π)")
        if self.n_actions % 2 == 0:
            raise ValueError(
                f"invalid Resolution.n_actions={self.n_actions}: must be odd (the straight run δ = 0 included)"
            )
        if (self.n_actions - 1) * 2**self.refine > 2**20:
            raise ValueError(
                f"invalid Resolution(n_actions={self.n_actions}, refine={self.refine}): "
                "(n_actions - 1) * 2**refine must be <= 2**20, finer than float32 actions can tell apart"
            )
        if self.n_dog_actions % 2 == 0:
            raise ValueError(
                f"invalid Resolution.n_dog_actions={self.n_dog_actions}: must be odd (standing still, s = 0, included)"
            )


RESOLUTIONS = {
    "coarse": Resolution(n_theta=180, n_actions=17, refine=2, radial=1, n_dog_actions=17),
    "default": Resolution(n_theta=720, n_actions=33, refine=4, radial=1, n_dog_actions=33),
    "fine": Resolution(n_theta=1440, n_actions=65, refine=5, radial=2, n_dog_actions=65),
}


def _resolution(resolution) -> Resolution:
    if resolution is None:
        return RESOLUTIONS["default"]
    if isinstance(resolution, Resolution):
        return resolution
    if isinstance(resolution, str) and resolution in RESOLUTIONS:
        return RESOLUTIONS[resolution]
    raise ValueError(f"invalid resolution={resolution!r}: must be None, a Resolution or one of {sorted(RESOLUTIONS)}")


def action_values(params: GameParams, resolution: Resolution) -> np.ndarray:
    """The sheep actions the DP tries first, as float64 numbers of the env's
    action space: ``n_actions`` evenly spaced values in ``[−1, 1]`` for
    ``"continuous"``, every action otherwise."""
    kind = params.sheep_action
    if kind == "continuous":
        return np.linspace(-1.0, 1.0, resolution.n_actions)
    return np.arange(params.n_deflections if kind == "discrete" else 2, dtype=np.float64)


def scripted_dog(params: GameParams):
    """Eq. 11's dog for ``params.dog_action`` as a function ``(rs, Δθ) -> s``."""
    if params.dog_action == "continuous":
        return lambda rs, dtheta: scripted_dog_fraction(dtheta, params, NUMPY)
    return lambda rs, dtheta: rules.dog_arc_fraction(scripted_dog_discrete(dtheta, params, NUMPY), params, NUMPY)


def policy_on_states(policy, params: GameParams, t: float = 0.0, r_birth: float | None = None):
    """A policy (observation batch → action batch) as a function ``(rs, Δθ) ->
    action`` (float64 numbers of its action space, the states' shape), its time
    features frozen: step ``t`` and birth radius ``r_birth`` (``None``: the
    sheep's current radius, as on an episode's first step). The observations
    are float32, as the environment gives them."""
    def act(rs, dtheta):
        rs, dtheta = np.broadcast_arrays(np.asarray(rs, np.float64), np.asarray(dtheta, np.float64))
        born = rs if r_birth is None else np.full(rs.shape, float(r_birth))
        clock = np.full(rs.size, float(t))
        obs = np.stack(rules.observation(rs.ravel(), dtheta.ravel(), clock, born.ravel(), params, NUMPY), axis=-1)
        action = policy(obs.astype(np.float32))
        if hasattr(action, "detach"):
            action = action.detach().cpu().numpy()
        return np.asarray(action, np.float64).reshape(rs.shape)

    return act


def dog_from_policy(policy, params: GameParams, t: float = 0.0, r_birth: float | None = None):
    """A dog policy (observation batch → action batch) as a function
    ``(rs, Δθ) -> s``, its time features frozen (:func:`policy_on_states`)."""
    act = policy_on_states(policy, params, t, r_birth)
    return lambda rs, dtheta: rules.dog_arc_fraction(act(rs, dtheta), params, NUMPY)


def _dog_on_grid(dog, grid: LayerGrid) -> np.ndarray:
    """The dog's arc fraction at every node, checked."""
    rs, dtheta = np.meshgrid(grid.rs, grid.dtheta, indexing="ij")
    s = np.asarray(dog(rs, dtheta), np.float64)
    try:
        s = np.broadcast_to(s, rs.shape)
    except ValueError:
        raise ValueError(f"invalid dog: returned shape {s.shape} for states of shape {rs.shape}") from None
    if not np.all(np.abs(s) <= 1.0):  # also refuses NaN
        raise ValueError("invalid dog: its arc fraction s must be finite and in [-1, 1]")
    return np.ascontiguousarray(s)


def _choose(q, steps, safety: float, tolerance: float):
    """The lexicographic choice (module docstring): the index of the chosen
    action per row, and the best margin."""
    best = q.max(axis=1)
    admissible = np.minimum(q, safety) >= (np.minimum(best, safety) - tolerance)[:, None]
    quickest = np.where(admissible, steps, np.inf).min(axis=1)
    candidates = admissible & (steps <= (quickest + STEP_TIE)[:, None])
    return np.argmax(np.where(candidates, q, -np.inf), axis=1), best


class _Solver:
    """The tables and the one-step look-ahead that fills and reads them."""

    def __init__(self, params: GameParams, grid: LayerGrid, resolution: Resolution, safety: float, margin, steps):
        self.params, self.grid, self.safety = params, grid, safety
        self.margin, self.steps = margin, steps
        self.actions = action_values(params, resolution)
        self.refine = resolution.refine if params.sheep_action == "continuous" else 0
        self.tolerance = MARGIN_TOLERANCE * params.radius
        # Plays go on through captures, which the margin records (module docstring).
        self.uncatchable = params.replace(dog_size=0.0, sheep_size=0.0)

    def _try(self, actions, rs, dtheta, s, lowest_layer):
        """Actions ``(n, k)`` (or ``(k,)``) from states ``(n, 1)``: their
        deflections, margins ``q`` and steps to go, each ``(n, k)``."""
        delta, rs1, theta_s1 = self._move(actions, rs, dtheta)
        return (delta, *self._score(rs1, theta_s1, s, lowest_layer))

    def _move(self, actions, rs, dtheta):
        """The sheep's half of a step: the actions' deflections and where
        they take the sheep, ``(δ, rs', θs')``, broadcast over actions and states."""
        p = self.params
        if p.sheep_action == "continuous":
            # The policy hands the env float32 actions: try exactly those.
            actions = np.asarray(actions, np.float32).astype(np.float64)
        shape = np.broadcast_shapes(np.shape(actions), rs.shape)
        delta = np.broadcast_to(rules.sheep_deflection(actions, rs, dtheta, p, NUMPY), shape)
        # The dog stands at angle 0, so the sheep's polar angle is Δθ.
        rs1, theta_s1 = rules.move_sheep(rs, dtheta, delta, p, NUMPY)
        return delta, rs1, theta_s1

    def _score(self, rs1, theta_s1, s, lowest_layer, with_steps: bool = True):
        """The dog's half, with the dog's ``s`` broadcast against the sheep's
        new positions: margins ``q`` and steps to go (``None`` unless
        ``with_steps``), each of the broadcast shape."""
        p = self.params
        shape = np.broadcast_shapes(rs1.shape, np.shape(s))
        theta_d1 = rules.move_dog(0.0, s, p, NUMPY)
        gap = rules.separation(rs1, theta_s1, theta_d1, p, NUMPY) - p.capture_distance
        running = rules.outcome(rs1, theta_s1, theta_d1, 0, self.uncatchable, NUMPY) == int(Outcome.RUNNING)
        stencil = self.grid.stencil(np.broadcast_to(rs1, shape), rules.relative_angle(theta_s1, theta_d1, NUMPY),
                                    lowest_layer)
        later_margin = self.grid.apply(self.margin, stencil).reshape(shape)
        q = np.where(running, np.minimum(gap, later_margin), gap)
        if not with_steps:
            return q, None
        later_steps = self.grid.apply(self.steps, stencil).reshape(shape)
        return q, 1.0 + np.where(running, later_steps, 0.0)

    def look_ahead(self, rs, dtheta, s, lowest_layer: int = 0):
        """Every action tried from states ``(rs, Δθ)`` (1-d) with the dog's
        ``s``: the first set, then the refinements around the best margin.
        Returns deflections, margins ``q`` and steps to go, each ``(n, tried)``."""
        rs, dtheta, s = rs[:, None], dtheta[:, None], s[:, None]
        tried = [self._try(self.actions, rs, dtheta, s, lowest_layer)]
        rows = np.arange(rs.shape[0])
        best = np.argmax(tried[0][1], axis=1)
        centre, centre_q = self.actions[best], tried[0][1][rows, best]
        spacing = 2.0 / (self.actions.size - 1)
        for _ in range(self.refine):
            spacing /= 2
            candidates = np.clip(centre[:, None] + np.array([-spacing, spacing]), -1.0, 1.0)
            delta, q, steps = self._try(candidates, rs, dtheta, s, lowest_layer)
            tried.append((delta, q, steps))
            side = np.argmax(q, axis=1)
            better = q[rows, side] > centre_q
            centre = np.where(better, candidates[rows, side], centre)
            centre_q = np.where(better, q[rows, side], centre_q)
        return tuple(np.concatenate(parts, axis=1) for parts in zip(*tried))

    @property
    def n_tried(self) -> int:
        """The most actions :meth:`look_ahead` tries per state."""
        return self.actions.size + 2 * self.refine

    def respond(self, rs, dtheta, s, lowest_layer: int = 0):
        """The sheep's lexicographic choice (module docstring) against the
        dog's ``s`` at states ``(rs, Δθ)`` (1-d): per state, the chosen
        deflection, the best margin (the state's value), the chosen action's
        margin and its steps to go."""
        delta, q, steps = self.look_ahead(rs, dtheta, s, lowest_layer)
        pick, best = _choose(q, steps, self.safety, self.tolerance)
        rows = np.arange(rs.shape[0])
        return delta[rows, pick], best, q[rows, pick], steps[rows, pick]

    def node_values(self, layer: int, rs, dtheta, dog_table):
        """A layer's margins and steps to go, against the dog's ``s`` at its nodes."""
        _, best, _, steps = self.respond(rs, dtheta, dog_table[layer], layer + 1)
        return best, steps

    def sweep(self, dog_table):
        """Fill the tables, from the rim inwards (module docstring)."""
        grid = self.grid
        for layer in range(grid.n_layers, -1, -1):
            rs = np.full(grid.n_theta, grid.rs[layer])
            self.margin[layer], self.steps[layer] = self.node_values(layer, rs, grid.dtheta, dog_table)

    def decide(self, rs, dtheta, s):
        """The oracle's deflection, its margin and steps to go at any states."""
        delta, _, q, steps = self.respond(rs, dtheta, s)
        return delta, q, steps


def dog_candidates(params: GameParams, resolution: Resolution) -> np.ndarray:
    """The arc fractions the min-max dog of :func:`solve_best_dog` chooses
    from at every state, besides eq. 11's own choice there: for the
    ``"continuous"`` dog action set ``n_dog_actions`` evenly spaced values in
    ``[−1, 1]`` (rounded to float32, as the dog's policy hands them to the
    environment), for ``"discrete"`` its three actions' ``0, +1, −1``."""
    if params.dog_action == "continuous":
        return np.linspace(-1.0, 1.0, resolution.n_dog_actions).astype(np.float32).astype(np.float64)
    return np.array([0.0, 1.0, -1.0])


class _MinMaxSolver(_Solver):
    """The min-max tables of :func:`solve_best_dog`: at every node the dog
    takes the candidate that concedes the least margin to the sheep's best
    response, and the sheep answers it by the oracle's rule."""

    def __init__(self, params, grid, resolution, safety, margin, steps, dog_table):
        super().__init__(params, grid, resolution, safety, margin, steps)
        self.dog_table = dog_table
        self.scripted = scripted_dog(params)
        self.candidates = dog_candidates(params, resolution)

    def min_max(self, rs, dtheta, lowest_layer: int = 0):
        """The min-max dog at states ``(rs, Δθ)`` (1-d): its arc fraction ``s``,
        the sheep's best margin against it (the state's value) and the steps to
        go of the sheep's choice against it.

        Every candidate ``c`` concedes ``Q(c)``, the best margin of the
        oracle's look-ahead against it (:meth:`look_ahead`, refinements
        included). The dog takes the smallest; eq. 11's choice unless another
        concedes less by more than the rounding tolerance (ties to eq. 11, then
        to the first candidate). Exact pruning keeps this cheap: the sheep's
        best base action against eq. 11, tried against every candidate, bounds
        that candidate's ``Q`` from below (it is among the actions the
        look-ahead tries against any dog), so only the candidates whose bound
        is below eq. 11's ``Q`` are searched in full. The sheep's move for the
        bound is made once per state, and the dog's candidates broadcast against it."""
        n, rows = rs.shape[0], np.arange(rs.shape[0])
        scripted = np.broadcast_to(np.asarray(self.scripted(rs, dtheta), np.float64), rs.shape)
        _, q, steps = self.look_ahead(rs, dtheta, scripted, lowest_layer)
        pick, value = _choose(q, steps, self.safety, self.tolerance)
        to_go = steps[rows, pick]
        s = scripted.copy()
        candidates = self.candidates
        base = self.actions[np.argmax(q[:, :self.actions.size], axis=1)]
        _, rs1, theta_s1 = self._move(base[:, None], rs[:, None], dtheta[:, None])
        bound = self._score(rs1, theta_s1, candidates, lowest_layer, with_steps=False)[0]
        threshold = value - self.tolerance
        i, j = np.nonzero((bound < threshold[:, None]) & (candidates[None, :] != scripted[:, None]))
        if i.size:
            conceded = np.full(bound.shape, np.inf)
            per = max(1, POINTS_PER_CHUNK // self.n_tried)
            for start in range(0, i.size, per):
                a, b = i[start:start + per], j[start:start + per]
                conceded[a, b] = self.look_ahead(rs[a], dtheta[a], candidates[b], lowest_layer)[1].max(axis=1)
            best = np.argmin(conceded, axis=1)
            better = np.nonzero(conceded[rows, best] < threshold)[0]
            if better.size:
                s[better] = candidates[best[better]]
                _, value[better], _, to_go[better] = self.respond(rs[better], dtheta[better], s[better], lowest_layer)
        return s, value, to_go

    def node_values(self, layer: int, rs, dtheta, dog_table):
        """A layer's margins and steps to go against the min-max dog, whose
        choice at its nodes it writes into ``dog_table``."""
        dog_table[layer], best, steps = self.min_max(rs, dtheta, layer + 1)
        return best, steps


class MinMaxDog:
    """The min-max dog of a :class:`BestDogSolution` as a vectorised function
    ``(rs, Δθ) -> s`` (the interface of :func:`solve`'s ``dog``).

    **Between the nodes** it does what the DP did at them: the one-step
    look-ahead of :meth:`_MinMaxSolver.min_max` at the actual state, reading
    the interpolated margin table (the candidate that concedes the least to
    the sheep's best look-ahead response; eq. 11's choice there among them).
    At a node (``rs`` and ``Δθ`` exactly a grid node's) it returns the DP's
    own choice from the table, which the look-ahead reproduces up to the
    rounding of the step's radial cell, so that ``solve(params, dog=this)``
    rebuilds the min-max tables exactly. The oracle sheep and the dog policy
    ask the same states in turn during a roll-out, so the last answer is
    remembered (a memo, no change to any result)."""

    def __init__(self, solver: _MinMaxSolver):
        self._solver = solver
        self._last = None

    def __call__(self, rs, dtheta):
        solver = self._solver
        grid = solver.grid
        rs, dtheta = _check_states(rs, dtheta, solver.params.radius)
        shape = rs.shape
        rs, dtheta = rs.ravel(), dtheta.ravel()
        last = self._last
        if last is not None and last[0].shape == rs.shape and np.array_equal(last[0], rs) \
                and np.array_equal(last[1], dtheta):
            return last[2].reshape(shape).copy()
        layer = np.clip(np.rint(rs * rs / grid.du), 0, grid.n_layers).astype(np.int64)
        angle = np.mod(np.rint((dtheta + math.pi) / grid.dtheta_step), grid.n_theta).astype(np.int64)
        node = (grid.rs[layer] == rs) & (grid.dtheta[angle] == dtheta)
        s = np.empty(rs.shape)
        s[node] = solver.dog_table[layer[node], angle[node]]
        between = np.nonzero(~node)[0]
        chunk = max(1, POINTS_PER_CHUNK // (solver.n_tried + solver.candidates.size))
        for start in range(0, between.size, chunk):
            part = between[start:start + chunk]
            s[part] = solver.min_max(rs[part], dtheta[part])[0]
        self._last = (rs.copy(), dtheta.copy(), s.copy())
        return s.reshape(shape)

    def __repr__(self):
        p = self._solver.params
        return f"MinMaxDog(speed_ratio={p.speed_ratio}, sheep_action={p.sheep_action!r}, dog_action={p.dog_action!r})"


def _check_states(rs, dtheta, radius: float):
    rs, dtheta = np.broadcast_arrays(np.asarray(rs, np.float64), np.asarray(dtheta, np.float64))
    if not np.all((rs >= 0.0) & (rs <= radius)):
        raise ValueError(f"invalid rs: must be in [0, radius={radius}]")
    if not np.all(np.isfinite(dtheta)):
        raise ValueError("invalid dtheta: must be finite")
    return rs, dtheta


class MarginTables:
    """A solve's margin and steps-to-go tables on a :class:`LayerGrid`, read
    between the nodes: what every solution below has in common."""

    def __init__(self, solver: _Solver, resolution: Resolution):
        self.params, self.grid, self.safety = solver.params, solver.grid, solver.safety
        self.resolution = resolution
        self._solver = solver

    @property
    def margin(self) -> np.ndarray:
        """The margin at every node, shape ``grid.shape`` (layers from the centre out)."""
        return self._solver.margin

    def _interpolate(self, table, rs, dtheta):
        rs, dtheta = _check_states(rs, dtheta, self.params.radius)
        return self.grid.apply(table, self.grid.stencil(rs, dtheta)).reshape(rs.shape)

    def value(self, rs, dtheta):
        """The margin ``m(rs, Δθ)``, interpolated; ``rs`` in ``[0, R]``."""
        return self._interpolate(self._solver.margin, rs, dtheta)

    def escapable(self, rs, dtheta):
        """Whether the sheep escapes from ``(rs, Δθ)`` against this dog: ``m > 0``."""
        return self.value(rs, dtheta) > 0.0

    def steps_to_go(self, rs, dtheta):
        """Steps the sheep takes to reach the rim (in the DP's plays,
        which go on through captures), interpolated."""
        return self._interpolate(self._solver.steps, rs, dtheta)

    def escape_probability(self, spawn: str | None = None, n: int = 2048, margin_above: float = 0.0) -> float:
        """The oracle's escape probability from a random start: the measure of
        the escapable set under ``spawn`` (default ``params.sheep_spawn``),
        integrated by the midpoint rule on ``n × n`` points in the spawn's own
        uniforms ``(u_r, u_θ)`` (:func:`rules.start_from_uniforms`, with ``Δθ``
        uniform because ``θs`` and ``θd`` are). ``margin_above``: count only
        the starts whose margin exceeds it (distance units), the escapes that
        survive an error that small (the *robust* ceiling)."""
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"invalid n={n!r}: must be an integer >= 1")
        if isinstance(margin_above, bool) or not isinstance(margin_above, (int, float)) or not margin_above >= 0:
            raise ValueError(f"invalid margin_above={margin_above!r}: must be a number >= 0")
        p = self.params if spawn is None else self.params.replace(sheep_spawn=spawn)
        # The margins at the integration points are computed once per (spawn, n), so
        # the ceilings at several margins (the grade's robust part) cost one pass.
        memo = self.__dict__.setdefault("_integration_margins", {})
        if (p.sheep_spawn, n) not in memo:
            u = (np.arange(n) + 0.5) / n
            rows = max(1, POINTS_PER_CHUNK // n)
            parts = []
            for start in range(0, n, rows):
                rs, theta_s, theta_d = rules.start_from_uniforms(u[start:start + rows, None], u[None, :], 0.5, p, NUMPY)
                parts.append(self.value(rs, rules.relative_angle(theta_s, theta_d, NUMPY)).ravel())
            memo[(p.sheep_spawn, n)] = np.concatenate(parts)
        return int(np.count_nonzero(memo[(p.sheep_spawn, n)] > margin_above)) / (n * n)


class OracleSolution(MarginTables):
    """A solved game: the margin tables (:class:`MarginTables`), the dog they
    answer and the action set the oracle sheep chooses from."""

    def __init__(self, solver: _Solver, resolution: Resolution, dog, key: str):
        super().__init__(solver, resolution)
        self.dog, self.key = dog, key

    def decide(self, rs, dtheta):
        """The oracle's choice at states ``(rs, Δθ)`` (1-d float64 arrays):
        ``(deflection, margin, steps to go)``, each per state."""
        rs, dtheta = _check_states(rs, dtheta, self.params.radius)
        rs, dtheta = rs.ravel(), dtheta.ravel()
        s = np.broadcast_to(np.asarray(self.dog(rs, dtheta), np.float64), rs.shape)
        out = [np.empty(rs.shape) for _ in range(3)]
        chunk = max(1, POINTS_PER_CHUNK // (self._solver.actions.size + 2 * self._solver.refine))
        for start in range(0, rs.size, chunk):
            part = slice(start, start + chunk)
            for table, result in zip(out, self._solver.decide(rs[part], dtheta[part], s[part])):
                table[part] = result
        return tuple(out)

    def policy(self) -> "OracleSheep":
        """The oracle sheep, a policy for the environment and the evaluation."""
        return OracleSheep(self)


class OracleSheep(Policy):
    """The oracle's sheep: the lexicographic greedy one-step look-ahead on the
    solution's tables (module docstring), for observation batches (NumPy or
    torch) like every policy of :mod:`dogsheep_marl.policies`."""

    agent = "sheep"

    def __init__(self, solution: OracleSolution):
        super().__init__(solution.params)
        self.solution = solution

    def __call__(self, obs):
        rs, dtheta, xp = decode(obs, self.params)
        if xp.name == "torch":
            delta = self.solution.decide(rs.cpu().numpy(), dtheta.cpu().numpy())[0]
            delta = rs.new_tensor(delta)
        else:
            delta = self.solution.decide(rs, dtheta)[0]
        return deflection_to_action(delta, rs, dtheta, self.params, xp)

    def __repr__(self):
        return f"OracleSheep(speed_ratio={self.params.speed_ratio}, sheep_action={self.params.sheep_action!r})"


class BestDogSolution(OracleSolution):
    """A game solved by :func:`solve_best_dog`: the min-max margin and steps
    tables, and the min-max dog's arc fraction at every node
    (:attr:`dog_table`). :attr:`dog` is the min-max dog as a function
    ``(rs, Δθ) -> s`` (:class:`MinMaxDog`), so :meth:`value`,
    :meth:`escapable` and :meth:`escape_probability` give the game's value
    (what the best dog concedes) and :meth:`policy` the oracle sheep against
    the best dog; :meth:`dog_policy` is the best dog as a dog policy."""

    @property
    def dog_table(self) -> np.ndarray:
        """The min-max dog's arc fraction ``s`` at every node, shape ``grid.shape``."""
        return self._solver.dog_table

    def dog_policy(self) -> "BestDog":
        """The min-max dog as a dog policy (observation batch → action batch)."""
        return BestDog(self)


class BestDog(Policy):
    """The min-max dog (:func:`solve_best_dog`) as a dog policy for the
    environment and the evaluation: it reads ``(rs, Δθ)``
    (:func:`policies.decode`) and plays :class:`MinMaxDog`'s choice, as a
    float32 arc fraction (``"continuous"``) or the action of ``0, +1, −1``
    (``"discrete"``), for NumPy or torch observation batches. It depends on
    the sheep's action set it was solved for (``params.sheep_action``)."""

    agent = "dog"

    reads_relative_state_only = True  # a function of (rs, Δθ): the oracle's best response to it is solvable

    def __init__(self, solution: BestDogSolution):
        super().__init__(solution.params)
        self.solution = solution

    def __call__(self, obs):
        rs, dtheta, xp = decode(obs, self.params)
        on_torch = xp.name == "torch"
        s = self.solution.dog(rs.cpu().numpy() if on_torch else rs, dtheta.cpu().numpy() if on_torch else dtheta)
        return _dog_action(s, self.params, rs)

    def __repr__(self):
        p = self.params
        return (f"{type(self).__name__}(speed_ratio={p.speed_ratio}, sheep_action={p.sheep_action!r}, "
                f"dog_action={p.dog_action!r})")


def _dog_action(s, params: GameParams, like):
    """Arc fractions ``s`` as the dog's actions: float32 ``(..., 1)``
    (``"continuous"``) or ``0, 1, 2`` (``"discrete"``), a torch tensor on
    ``like``'s device where ``like`` (the decoded observation) is one."""
    if params.dog_action == "continuous":
        action = np.asarray(s, np.float32)[..., None]
    else:
        action = np.where(s > 0, 1, np.where(s < 0, 2, 0)).astype(np.int64)
    if ops_for(like).name == "torch":
        import torch

        return torch.as_tensor(action, device=like.device)
    return action


def default_safety(params: GameParams) -> float:
    """``κ``, the margin the oracle sheep keeps when it can: half the smaller of
    the capture distance and the sheep's step (at least a thousandth of ``R``)."""
    return max(0.5 * min(params.capture_distance, params.sheep_speed), 1e-3 * params.radius)


# -- the cost guard ---------------------------------------------------------------------------
MAX_MB_ENV = "DOGSHEEP_ORACLE_MAX_MB"
MAX_SECONDS_ENV = "DOGSHEEP_ORACLE_MAX_SECONDS"
DEFAULT_MAX_MB = 200.0  # MB = 10**6 bytes, of the two tables
DEFAULT_MAX_SECONDS = 120.0  # of the estimated sweep
MB = 10**6
# The sweep's time model: seconds = nodes * (TIME_PER_NODE + TIME_PER_ACTION * actions tried per node),
# fitted on default-resolution solves (cache off, best of 2) on this project's 2-core machine:
# attenuated at eta = 2 and 4.5 (0.27 s, 1.35 s; 2 actions), discrete at eta = 2 (12.7 s; 181 actions)
# and continuous at eta = 2 and 4.5 (3.0 s, 14.9 s; 41 actions; docs/oracle.md's quiet-machine
# benchmarks/oracle_solve.py timing gave 2.25 s and 11.1 s). The model is within 10% of each; a loaded
# machine takes up to 3 times longer, and a learned dog adds its own evaluation on every node.
TIME_PER_NODE = 2.9e-7
TIME_PER_ACTION = 1.55e-7
# The min-max dog's sweep (solve_best_dog) costs the oracle's sweep (against eq. 11's choice) plus, per node,
# one sheep action tried against each of the k dog candidates (the bound) and BEST_DOG_OPEN[sheep_action]
# candidates searched in full (an oracle look-ahead each). The counts are the most measured per node at the
# coarse resolution at eta = 2 and 4.5 (continuous 0.080 and 0.037, attenuated 0.93 and 2.91, fixed 0.13 and
# 0.04, discrete 0.080 at eta = 2 and 0.039 at eta = 4), rounded up; docs/game_value.md compares the model
# with measured times.
BEST_DOG_OPEN = {"continuous": 0.1, "attenuated": 3.0, "fixed": 0.15, "discrete": 0.1}
_DEFAULT_GAME = GameParams()
_ACTION_CAUSES = ("n_deflections", "sheep_action", "best_dog")  # they cost time, not table size


@dataclass(frozen=True)
class OracleCost:
    """A solve's estimated cost (:func:`estimate_cost`): ``bytes`` of its two
    float32 tables (margin and steps to go, ``n_layers × n_theta`` each; the
    sweep's peak working memory is about 4 times that, from the float64 grid and
    dog's actions it builds once), ``seconds`` of its sweep (the time model
    above), the table's ``n_layers`` (radial layers of nodes, ``LayerGrid.n_layers
    + 1``) and ``n_theta``, the actions tried per node ``n_tried``, and
    ``causes``: ``(name, value, factor, reason)`` for each parameter that makes it larger
    than the default game at the default resolution, largest factor first."""

    bytes: int
    seconds: float
    n_layers: int
    n_theta: int
    n_tried: int
    causes: tuple = ()

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n_layers, self.n_theta)

    def describe(self, size_only: bool = False) -> str:
        """The causes in words, e.g. ``dog_speed=1.0 (the default is 16.0: 256x the layers)``;
        ``size_only``: only those that make the tables larger (not the actions tried)."""
        causes = [c for c in self.causes if not (size_only and c[0] in _ACTION_CAUSES)]
        if not causes:
            return "no parameter exceeds its default (the limit is below the default game's cost)"
        return ", ".join(f"{name}={value!r} ({why})" for name, value, _, why in causes)


def _tried_per_node(params: GameParams, resolution: Resolution) -> int:
    if params.sheep_action == "continuous":
        return resolution.n_actions + 2 * resolution.refine
    return params.n_deflections if params.sheep_action == "discrete" else 2


def _dog_candidate_count(params: GameParams, resolution: Resolution) -> int:
    return resolution.n_dog_actions if params.dog_action == "continuous" else 3


def estimate_cost(params: GameParams, resolution=None, best_dog: bool = False) -> OracleCost:
    """The estimated tables' size and sweep time of ``solve(params, resolution=resolution)``,
    from the parameters alone (nothing is allocated). The table has
    ``⌈radial·(R/vs)²⌉ + 1 = ⌈radial·(radius·speed_ratio/dog_speed)²⌉ + 1`` radial
    layers by ``n_theta`` angles, so a small ``dog_speed`` or a large ``radius`` or
    ``speed_ratio`` is the usual culprit, named in :attr:`OracleCost.causes`.
    ``best_dog``: the cost of :func:`solve_best_dog` instead (a third table, the
    dog's float64 choice, and the dog candidates' extra time, the cause ``best_dog``)."""
    if not isinstance(params, GameParams):
        raise ValueError(f"invalid params={params!r}: must be a GameParams")
    resolution = _resolution(resolution)
    n_layers = LayerGrid.layers_for(params.radius, params.sheep_speed, resolution.radial) + 1
    nodes = n_layers * resolution.n_theta
    tried = _tried_per_node(params, resolution)
    seconds = nodes * (TIME_PER_NODE + TIME_PER_ACTION * tried)
    table_bytes = 2 * 4 * nodes
    if best_dog:
        k = _dog_candidate_count(params, resolution)
        per_node = TIME_PER_NODE + TIME_PER_ACTION * tried
        extra = nodes * (TIME_PER_NODE + TIME_PER_ACTION * k + BEST_DOG_OPEN[params.sheep_action] * per_node)
        dog_factor = (seconds + extra) / seconds
        seconds += extra
        table_bytes += 8 * nodes
    base, default = _DEFAULT_GAME, RESOLUTIONS["default"]
    factors = (
        ("dog_speed", params.dog_speed, (base.dog_speed / params.dog_speed) ** 2, base.dog_speed, "layers"),
        ("radius", params.radius, (params.radius / base.radius) ** 2, base.radius, "layers"),
        ("speed_ratio", params.speed_ratio, (params.speed_ratio / base.speed_ratio) ** 2, base.speed_ratio, "layers"),
        ("resolution.radial", resolution.radial, resolution.radial / default.radial, default.radial, "layers"),
        ("resolution.n_theta", resolution.n_theta, resolution.n_theta / default.n_theta, default.n_theta, "angles"),
    )
    causes = [(name, value, factor, f"the default is {usual!r}: {factor:.3g}x the {what}")
              for name, value, factor, usual, what in factors if factor > 1.0 + 1e-12]
    if tried > 2:  # the default action set tries 2 actions per node
        name, value = {"discrete": ("n_deflections", params.n_deflections)}.get(
            params.sheep_action, ("sheep_action", params.sheep_action))
        causes.append((name, value, tried / 2, f"{tried} actions tried per node, not 2: {tried / 2:.3g}x the time"))
    if best_dog:
        causes.append(("best_dog", k, dog_factor, f"the min-max dog's {k} candidates per node: about "
                                                   f"{dog_factor:.3g}x the oracle's time"))
    causes.sort(key=lambda cause: -cause[2])
    return OracleCost(bytes=table_bytes, seconds=seconds, n_layers=n_layers, n_theta=resolution.n_theta,
                      n_tried=tried, causes=tuple(causes))


def cost_limits(max_bytes=None, max_seconds=None) -> tuple[float, float]:
    """``(bytes, seconds)``: the arguments if given, else ``$DOGSHEEP_ORACLE_MAX_MB``
    (in MB, 10⁶ bytes) and ``$DOGSHEEP_ORACLE_MAX_SECONDS``, else 200 MB and 120 s."""
    return (oracle_cache.limit(max_bytes, MAX_MB_ENV, DEFAULT_MAX_MB, MB, "max_bytes"),
            oracle_cache.limit(max_seconds, MAX_SECONDS_ENV, DEFAULT_MAX_SECONDS, 1.0, "max_seconds"))


def _refuse_if_large(params: GameParams, cost: OracleCost, limits, check_bytes=True, check_time=True,
                     call: str = "solve"):
    max_bytes, max_seconds = limits
    over = []
    if check_bytes and cost.bytes > max_bytes:
        over.append("tables")
    if check_time and cost.seconds > max_seconds:
        over.append("time")
    if not over:
        return
    settings = {"tables": ("max_bytes=", f"{MAX_MB_ENV}={math.ceil(cost.bytes / MB)}"),
                "time": ("max_seconds=", f"{MAX_SECONDS_ENV}={math.ceil(cost.seconds)}")}
    raise OracleTooLarge(
        f"oracle too large: GameParams(radius={params.radius!r}, dog_speed={params.dog_speed!r}, "
        f"speed_ratio={params.speed_ratio!r}, sheep_action={params.sheep_action!r}) needs a "
        f"{cost.n_layers:,} x {cost.n_theta:,} table (radial layers grow like "
        f"(radius * speed_ratio / dog_speed)^2): about {cost.bytes / MB:,.0f} MB of tables (limit "
        f"{max_bytes / MB:,.0f} MB) and {cost.seconds:,.0f} s (limit {max_seconds:,.0f} s); "
        f"{' and '.join(over)} over the limit. It is large because of "
        f"{cost.describe(size_only='time' not in over)}. To allow it: {call}(..., allow_large=True) "
        f"(or {' and '.join(settings[what][0] for what in over)}), or set "
        f"{' and '.join(settings[what][1] for what in over)} (inf: no limit)"
    )


def check_cost(params: GameParams, resolution=None, max_bytes=None, max_seconds=None,
               best_dog: bool = False) -> OracleCost:
    """:func:`estimate_cost`, refused with :class:`OracleTooLarge` over the
    limits (:func:`cost_limits`), e.g. to refuse a run before it trains rather
    than when it grades (``best_dog``: for :func:`solve_best_dog`)."""
    cost = estimate_cost(params, resolution, best_dog)
    _refuse_if_large(params, cost, cost_limits(max_bytes, max_seconds),
                     call="solve_best_dog" if best_dog else "solve")
    return cost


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
    dog_table = _dog_on_grid(dog, grid)
    dog_digest = hashlib.sha256(dog_table.tobytes()).hexdigest()
    key = oracle_cache.make_key(cache_fields(params, resolution, dog_digest, safety))
    solver = _solved(params, grid, cost, limits, cache, key, {},
                     lambda tables: _Solver(params, grid, resolution, safety, tables["margin"], tables["steps"]),
                     lambda solver: solver.sweep(dog_table))
    return OracleSolution(solver, resolution, dog, key)


def _prepare(params, resolution, safety, max_bytes, max_seconds, allow_large, best_dog=False):
    """The arguments :func:`solve` and :func:`solve_best_dog` share, checked,
    and the cost guard's test of the tables' size: ``(resolution, safety,
    cost, limits)``, ``limits`` ``None`` when the guard is off."""
    if not isinstance(params, GameParams):
        raise ValueError(f"invalid params={params!r}: must be a GameParams")
    resolution = _resolution(resolution)
    safety = default_safety(params) if safety is None else safety
    if isinstance(safety, bool) or not isinstance(safety, (int, float)) or not 0 < safety < math.inf:
        raise ValueError(f"invalid safety={safety!r}: must be a finite number > 0")
    if not isinstance(allow_large, bool):
        raise ValueError(f"invalid allow_large={allow_large!r}: must be True or False")
    cost = estimate_cost(params, resolution, best_dog)
    limits = None if allow_large else cost_limits(max_bytes, max_seconds)
    if limits is not None:
        _refuse_if_large(params, cost, limits, check_time=False, call="solve_best_dog" if best_dog else "solve")
    return resolution, float(safety), cost, limits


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
        _refuse_if_large(params, cost, limits, check_bytes=False, call=call)  # a cached table costs no sweep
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
                     lambda tables: _MinMaxSolver(params, grid, resolution, safety, tables["margin"], tables["steps"],
                                                  tables["dog"]),
                     lambda solver: solver.sweep(solver.dog_table), call="solve_best_dog")
    return BestDogSolution(solver, resolution, MinMaxDog(solver), key)


def oracle_escape_rate(params: GameParams, spawn: str | None = None, n: int = 2048, **solve_kwargs) -> float:
    """The oracle's escape probability under ``spawn`` (default
    ``params.sheep_spawn``); ``solve_kwargs`` go to :func:`solve`."""
    return solve(params, **solve_kwargs).escape_probability(spawn, n)


# -- the best dog against a given sheep ------------------------------------------------------------
class _ResponseSolver(_Solver):
    """The tables of :func:`solve_dog_response`: the sheep's action at every
    state is the given sheep's, and the dog takes the candidate that leaves it
    the least margin."""

    def __init__(self, params, grid, resolution, safety, margin, steps, dog_table, sheep):
        super().__init__(params, grid, resolution, safety, margin, steps)
        self.dog_table, self.sheep = dog_table, sheep
        self.scripted = scripted_dog(params)
        self.candidates = dog_candidates(params, resolution)

    def answer(self, rs, dtheta, actions, lowest_layer: int = 0):
        """The dog's best answer at states ``(rs, Δθ)`` (1-d) to the sheep's
        ``actions`` there (numbers of the sheep's action space): its arc
        fraction ``s``, the margin it leaves (the state's value) and the steps
        to go. Every candidate ``c`` leaves ``min(gap, m(x'))`` after the
        sheep's move and its own; the dog takes the smallest, eq. 11's choice
        unless another leaves less by more than the rounding tolerance (ties
        to eq. 11, then to the first candidate)."""
        rows = np.arange(rs.shape[0])
        scripted = np.broadcast_to(np.asarray(self.scripted(rs, dtheta), np.float64), rs.shape)
        choices = np.concatenate([scripted[:, None], np.broadcast_to(self.candidates, (rs.shape[0],
                                                                                       self.candidates.size))], axis=1)
        _, rs1, theta_s1 = self._move(np.asarray(actions, np.float64)[:, None], rs[:, None], dtheta[:, None])
        q, steps = self._score(rs1, theta_s1, choices, lowest_layer)
        best = np.argmin(q, axis=1)
        pick = np.where(q[rows, best] < q[:, 0] - self.tolerance, best, 0)
        return choices[rows, pick], q[rows, pick], steps[rows, pick]

    def node_values(self, layer: int, rs, dtheta, dog_table):
        """A layer's margins and steps to go against the dog's best answer,
        whose choice at its nodes it writes into ``dog_table``."""
        dog_table[layer], margin, steps = self.answer(rs, dtheta, self.sheep(rs, dtheta), layer + 1)
        return margin, steps


class DogResponseSolution(MarginTables):
    """A sheep's exploitability, solved by :func:`solve_dog_response`: the
    margin the best dog leaves the given sheep at every node (the sheep reads
    the states with its time features frozen, :func:`policy_on_states`; the
    tables of :class:`MarginTables`, whose ``escape_probability`` is then what
    the DP says the sheep escapes against that dog), the dog's choice there
    (:attr:`dog_table`), and the dog as a policy against the *real* sheep
    (:meth:`dog_policy`), whose measured escape rate is the number to trust."""

    def __init__(self, solver: "_ResponseSolver", resolution: Resolution, sheep_policy):
        super().__init__(solver, resolution)
        self.sheep_policy = sheep_policy

    @property
    def dog_table(self) -> np.ndarray:
        """The dog's arc fraction ``s`` at every node, shape ``grid.shape``."""
        return self._solver.dog_table

    def dog_policy(self) -> "ResponseDog":
        """The best dog against this sheep, as a dog policy."""
        return ResponseDog(self)


class ResponseDog(Policy):
    """The dog of a :class:`DogResponseSolution` as a dog policy: at every
    observation it asks the sheep policy what it will do (a greedy learned
    sheep is a deterministic function of the observation both agents see, so
    a dog that knows the sheep's rule knows its move) and answers with
    :meth:`_ResponseSolver.answer`'s one-step look-ahead on the interpolated
    margin table. Its action is a float32 arc fraction (``"continuous"``) or
    ``0, 1, 2`` (``"discrete"``), for NumPy or torch observation batches."""

    agent = "dog"

    def __init__(self, solution: DogResponseSolution):
        super().__init__(solution.params)
        self.solution = solution

    def __call__(self, obs):
        rs, dtheta, xp = decode(obs, self.params)
        on_torch = xp.name == "torch"
        action = self.solution.sheep_policy(obs)
        if hasattr(action, "detach"):
            action = action.detach().cpu().numpy()
        rs_np = rs.cpu().numpy() if on_torch else np.asarray(rs)
        dtheta_np = dtheta.cpu().numpy() if on_torch else np.asarray(dtheta)
        shape = rs_np.shape
        rs_np, dtheta_np = rs_np.reshape(-1), dtheta_np.reshape(-1)
        action = np.asarray(action, np.float64).reshape(rs_np.shape)
        solver = self.solution._solver
        s = np.empty(rs_np.shape)
        chunk = max(1, POINTS_PER_CHUNK // (solver.candidates.size + 1))
        for start in range(0, rs_np.size, chunk):
            part = slice(start, start + chunk)
            s[part] = solver.answer(rs_np[part], dtheta_np[part], action[part])[0]
        return _dog_action(s.reshape(shape), self.params, rs)

    __repr__ = BestDog.__repr__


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
    solver = _solved(params, grid, cost, limits, False, None, {"dog": np.float64},
                     lambda tables: _ResponseSolver(params, grid, resolution, safety, tables["margin"],
                                                    tables["steps"], tables["dog"],
                                                    policy_on_states(sheep, params)),
                     lambda solver: solver.sweep(solver.dog_table), call="solve_dog_response")
    return DogResponseSolution(solver, resolution, sheep)
