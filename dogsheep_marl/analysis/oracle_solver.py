"""The oracle's DP against a given dog: the one-step look-ahead, the lexicographic choice, the sweep.

:class:`Solver` fills the margin and steps-to-go tables of a :class:`LayerGrid`
from the rim inwards, choosing at every node by :func:`choose_action` with the safety
level :func:`default_safety`; the min-max dog's and the dog-response solvers
(:mod:`.oracle_minmax`, :mod:`.oracle_response`) build on it. The value, the
sweep and the choice rule are described in :mod:`dogsheep_marl.analysis.oracle`.
"""

from __future__ import annotations

import numpy as np

from .. import rules
from ..ops import NUMPY
from ..params import GameParams
from ..rules import Outcome
from .oracle_grid import LayerGrid
from .oracle_resolution import Resolution, action_values

STEP_TIE = 0.5  # actions within half a step of the quickest count as equally quick
MARGIN_TOLERANCE = 1e-9  # times R: clipped margins this close count as equal
POINTS_PER_CHUNK = 1 << 18  # (state, action) pairs evaluated at once, bounding memory


def choose_action(q, steps, safety: float, tolerance: float):
    """The lexicographic choice (:mod:`dogsheep_marl.analysis.oracle`): the index of the chosen
    action per row, and the best margin."""
    best = q.max(axis=1)
    admissible = np.minimum(q, safety) >= (np.minimum(best, safety) - tolerance)[:, None]
    quickest = np.where(admissible, steps, np.inf).min(axis=1)
    candidates = admissible & (steps <= (quickest + STEP_TIE)[:, None])
    return np.argmax(np.where(candidates, q, -np.inf), axis=1), best


class Solver:
    """The tables and the one-step look-ahead that fills and reads them."""

    def __init__(self, params: GameParams, grid: LayerGrid, resolution: Resolution, safety: float, margin, steps):
        self.params, self.grid, self.safety = params, grid, safety
        self.margin, self.steps = margin, steps
        self.actions = action_values(params, resolution)
        self.refine = resolution.refine if params.sheep_action == "continuous" else 0
        self.tolerance = MARGIN_TOLERANCE * params.radius
        # Plays go on through captures, which the margin records (:mod:`dogsheep_marl.analysis.oracle`).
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
        distance = rules.separation(rs1, theta_s1, theta_d1, p, NUMPY)  # computed once: half the DP's arithmetic
        gap = distance - p.capture_distance
        running = rules.outcome_at(distance, rs1, 0, self.uncatchable, NUMPY) == int(Outcome.RUNNING)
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
        """The sheep's lexicographic choice (:mod:`dogsheep_marl.analysis.oracle`) against the
        dog's ``s`` at states ``(rs, Δθ)`` (1-d): per state, the chosen
        deflection, the best margin (the state's value), the chosen action's
        margin and its steps to go."""
        delta, q, steps = self.look_ahead(rs, dtheta, s, lowest_layer)
        pick, best = choose_action(q, steps, self.safety, self.tolerance)
        rows = np.arange(rs.shape[0])
        return delta[rows, pick], best, q[rows, pick], steps[rows, pick]

    def node_values(self, layer: int, rs, dtheta, dog_table):
        """A layer's margins and steps to go, against the dog's ``s`` at its nodes."""
        _, best, _, steps = self.respond(rs, dtheta, dog_table[layer], layer + 1)
        return best, steps

    def sweep(self, dog_table):
        """Fill the tables, from the rim inwards (:mod:`dogsheep_marl.analysis.oracle`)."""
        grid = self.grid
        for layer in range(grid.n_layers, -1, -1):
            rs = np.full(grid.n_theta, grid.rs[layer])
            self.margin[layer], self.steps[layer] = self.node_values(layer, rs, grid.dtheta, dog_table)

    def decide(self, rs, dtheta, s):
        """The oracle's deflection, its margin and steps to go at any states."""
        delta, _, q, steps = self.respond(rs, dtheta, s)
        return delta, q, steps


def default_safety(params: GameParams) -> float:
    """``κ``, the margin the oracle sheep keeps when it can: half the smaller of
    the capture distance and the sheep's step (at least a thousandth of ``R``)."""
    return max(0.5 * min(params.capture_distance, params.sheep_speed), 1e-3 * params.radius)
