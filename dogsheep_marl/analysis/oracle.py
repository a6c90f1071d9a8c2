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
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import rules
from ..ops import NUMPY
from ..params import GameParams
from ..policies import Policy, decode, deflection_to_action, scripted_dog_discrete, scripted_dog_fraction
from ..rules import Outcome
from . import oracle_cache
from .oracle_grid import LayerGrid

_SOURCES = ("rules.py", "analysis/oracle.py", "analysis/oracle_grid.py")
_PACKAGE = Path(__file__).resolve().parents[1]
STEP_TIE = 0.5  # actions within half a step of the quickest count as equally quick
MARGIN_TOLERANCE = 1e-9  # times R: clipped margins this close count as equal
POINTS_PER_CHUNK = 1 << 18  # (state, action) pairs evaluated at once, bounding memory


def _code_version() -> str:
    """A digest of the sources the tables depend on: the rules and this solver."""
    return oracle_cache.make_key({name: (_PACKAGE / name).read_text() for name in _SOURCES})


CODE_VERSION = _code_version()


@dataclass(frozen=True)
class Resolution:
    """The DP's resolution: ``n_theta`` angles and ``radial`` layers per ``vs²``
    of ``rs²``; for the ``"continuous"`` action set, ``n_actions`` evenly spaced
    actions refined ``refine`` times around the best (each time trying the two
    actions half the last spacing either side of it), so the deflection is
    resolved to ``π / ((n_actions − 1)·2^refine)``."""

    n_theta: int = 720
    n_actions: int = 33
    refine: int = 4
    radial: int = 1

    def __post_init__(self):
        for name, lowest in (("n_theta", 8), ("n_actions", 3), ("refine", 0), ("radial", 1)):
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


RESOLUTIONS = {
    "coarse": Resolution(n_theta=180, n_actions=17, refine=2, radial=1),
    "default": Resolution(n_theta=720, n_actions=33, refine=4, radial=1),
    "fine": Resolution(n_theta=1440, n_actions=65, refine=5, radial=2),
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


def dog_from_policy(policy, params: GameParams, t: float = 0.0, r_birth: float | None = None):
    """A dog policy (observation batch → action batch) as a function
    ``(rs, Δθ) -> s``, its time features frozen: step ``t`` and birth radius
    ``r_birth`` (``None``: the sheep's current radius, as on an episode's first
    step). The observations are float32, as the environment gives them."""
    def dog(rs, dtheta):
        rs, dtheta = np.broadcast_arrays(np.asarray(rs, np.float64), np.asarray(dtheta, np.float64))
        born = rs if r_birth is None else np.full(rs.shape, float(r_birth))
        clock = np.full(rs.size, float(t))
        obs = np.stack(rules.observation(rs.ravel(), dtheta.ravel(), clock, born.ravel(), params, NUMPY), axis=-1)
        action = policy(obs.astype(np.float32))
        if hasattr(action, "detach"):
            action = action.detach().cpu().numpy()
        action = np.asarray(action, np.float64).reshape(-1)
        return rules.dog_arc_fraction(action, params, NUMPY).reshape(rs.shape)

    return dog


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
        p = self.params
        if p.sheep_action == "continuous":
            # The policy hands the env float32 actions: try exactly those.
            actions = np.asarray(actions, np.float32).astype(np.float64)
        shape = np.broadcast_shapes(np.shape(actions), rs.shape)
        delta = np.broadcast_to(rules.sheep_deflection(actions, rs, dtheta, p, NUMPY), shape)
        # The dog stands at angle 0, so the sheep's polar angle is Δθ.
        rs1, theta_s1 = rules.move_sheep(rs, dtheta, delta, p, NUMPY)
        theta_d1 = rules.move_dog(0.0, s, p, NUMPY)
        gap = rules.separation(rs1, theta_s1, theta_d1, p, NUMPY) - p.capture_distance
        running = rules.outcome(rs1, theta_s1, theta_d1, 0, self.uncatchable, NUMPY) == int(Outcome.RUNNING)
        stencil = self.grid.stencil(rs1, rules.relative_angle(theta_s1, theta_d1, NUMPY), lowest_layer)
        later_margin = self.grid.apply(self.margin, stencil).reshape(shape)
        later_steps = self.grid.apply(self.steps, stencil).reshape(shape)
        q = np.where(running, np.minimum(gap, later_margin), gap)
        return delta, q, 1.0 + np.where(running, later_steps, 0.0)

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

    def sweep(self, dog_table):
        """Fill both tables, from the rim inwards (module docstring)."""
        grid = self.grid
        rows = np.arange(grid.n_theta)
        for layer in range(grid.n_layers, -1, -1):
            rs = np.full(grid.n_theta, grid.rs[layer])
            _, q, steps = self.look_ahead(rs, grid.dtheta, dog_table[layer], layer + 1)
            pick, best = _choose(q, steps, self.safety, self.tolerance)
            self.margin[layer] = best
            self.steps[layer] = steps[rows, pick]

    def decide(self, rs, dtheta, s):
        """The oracle's deflection, its margin and steps to go at any states."""
        delta, q, steps = self.look_ahead(rs, dtheta, s)
        pick, _ = _choose(q, steps, self.safety, self.tolerance)
        rows = np.arange(rs.shape[0])
        return delta[rows, pick], q[rows, pick], steps[rows, pick]


def _check_states(rs, dtheta, radius: float):
    rs, dtheta = np.broadcast_arrays(np.asarray(rs, np.float64), np.asarray(dtheta, np.float64))
    if not np.all((rs >= 0.0) & (rs <= radius)):
        raise ValueError(f"invalid rs: must be in [0, radius={radius}]")
    if not np.all(np.isfinite(dtheta)):
        raise ValueError("invalid dtheta: must be finite")
    return rs, dtheta


class OracleSolution:
    """A solved game: margin and steps-to-go tables on a :class:`LayerGrid`,
    the dog they answer and the action set they choose from."""

    def __init__(self, solver: _Solver, resolution: Resolution, dog, key: str):
        self.params, self.grid, self.safety = solver.params, solver.grid, solver.safety
        self.resolution, self.dog, self.key = resolution, dog, key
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
        """Steps the oracle sheep takes to reach the rim (in the DP's plays,
        which go on through captures), interpolated."""
        return self._interpolate(self._solver.steps, rs, dtheta)

    def escape_probability(self, spawn: str | None = None, n: int = 2048) -> float:
        """The oracle's escape probability from a random start: the measure of
        the escapable set under ``spawn`` (default ``params.sheep_spawn``),
        integrated by the midpoint rule on ``n × n`` points in the spawn's own
        uniforms ``(u_r, u_θ)`` (:func:`rules.start_from_uniforms`, with ``Δθ``
        uniform because ``θs`` and ``θd`` are)."""
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"invalid n={n!r}: must be an integer >= 1")
        p = self.params if spawn is None else self.params.replace(sheep_spawn=spawn)
        u = (np.arange(n) + 0.5) / n
        escaped = 0
        rows = max(1, POINTS_PER_CHUNK // n)
        for start in range(0, n, rows):
            rs, theta_s, theta_d = rules.start_from_uniforms(u[start:start + rows, None], u[None, :], 0.5, p, NUMPY)
            escaped += int(np.count_nonzero(self.escapable(rs, rules.relative_angle(theta_s, theta_d, NUMPY))))
        return escaped / (n * n)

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


def default_safety(params: GameParams) -> float:
    """``κ``, the margin the oracle sheep keeps when it can: half the smaller of
    the capture distance and the sheep's step (at least a thousandth of ``R``)."""
    return max(0.5 * min(params.capture_distance, params.sheep_speed), 1e-3 * params.radius)


def solve(params: GameParams, dog=None, resolution=None, cache=True, safety: float | None = None) -> OracleSolution:
    """Solve the game of ``params`` for the sheep against ``dog``.

    ``dog``: ``None`` for eq. 11's scripted dog of ``params.dog_action``, or a
    vectorised function ``(rs, Δθ) -> s`` (module docstring). ``resolution``: a
    :class:`Resolution`, a name in :data:`RESOLUTIONS`, or ``None`` for
    ``"default"``. ``cache``: ``True`` for :func:`oracle_cache.cache_dir`, a
    folder, or ``False``. ``safety``: ``κ`` (:func:`default_safety` if ``None``).

    The cache key holds every field the tables depend on: ``R``, ``Vd``, ``η``,
    ``c``, the action set (with ``fixed_deflection`` or ``n_deflections`` where
    they matter), a digest of the dog's action at every node, the resolution,
    ``κ`` and :data:`CODE_VERSION`.
    """
    if not isinstance(params, GameParams):
        raise ValueError(f"invalid params={params!r}: must be a GameParams")
    resolution = _resolution(resolution)
    safety = default_safety(params) if safety is None else safety
    if isinstance(safety, bool) or not isinstance(safety, (int, float)) or not 0 < safety < math.inf:
        raise ValueError(f"invalid safety={safety!r}: must be a finite number > 0")
    dog = scripted_dog(params) if dog is None else dog
    grid = LayerGrid(params.radius, params.sheep_speed, resolution.n_theta, resolution.radial)
    dog_table = _dog_on_grid(dog, grid)
    fields = {
        "code": CODE_VERSION,
        "game": [params.radius, params.dog_speed, params.speed_ratio, params.capture_distance],
        "sheep_action": params.sheep_action,
        "fixed_deflection": params.fixed_deflection if params.sheep_action == "fixed" else None,
        "n_deflections": params.n_deflections if params.sheep_action == "discrete" else None,
        "dog": hashlib.sha256(dog_table.tobytes()).hexdigest(),
        "resolution": [resolution.n_theta, resolution.n_actions, resolution.refine, resolution.radial],
        "safety": float(safety),
    }
    key = oracle_cache.make_key(fields)
    directory = None if cache is True else Path(cache) if cache else None
    shapes = {"margin": grid.shape, "steps": grid.shape}
    stored = oracle_cache.load(key, directory, shapes) if cache else None
    tables = stored or {name: np.zeros(shape, np.float32) for name, shape in shapes.items()}
    solver = _Solver(params, grid, resolution, float(safety), tables["margin"], tables["steps"])
    if stored is None:
        solver.sweep(dog_table)
        if cache:
            oracle_cache.store(key, tables, directory)
    return OracleSolution(solver, resolution, dog, key)


def oracle_escape_rate(params: GameParams, spawn: str | None = None, n: int = 2048, **solve_kwargs) -> float:
    """The oracle's escape probability under ``spawn`` (default
    ``params.sheep_spawn``); ``solve_kwargs`` go to :func:`solve`."""
    return solve(params, **solve_kwargs).escape_probability(spawn, n)
