"""The min-max dog: its DP (the dog conceding the least to the sheep's best answer) and the dog between nodes.

:class:`MinMaxSolver` is the sweep of :func:`~dogsheep_marl.analysis.oracle.solve_best_dog`;
:class:`MinMaxDog` evaluates its choice at any state by the same one-step
look-ahead. The method: :mod:`dogsheep_marl.analysis.oracle`, *The best dog*.
"""

from __future__ import annotations

import math

import numpy as np

from .oracle_dogs import scripted_dog
from .oracle_solutions import check_states
from .oracle_solver import POINTS_PER_CHUNK, choose_action, Solver


class MinMaxSolver(Solver):
    """The min-max tables of :func:`solve_best_dog`: at every node the dog
    takes the candidate that concedes the least margin to the sheep's best
    response, and the sheep answers it by the oracle's rule."""

    def __init__(self, params, grid, resolution, safety, margin, steps, dog_table, candidates):
        super().__init__(params, grid, resolution, safety, margin, steps)
        self.dog_table = dog_table
        self.scripted = scripted_dog(params)
        self.candidates = candidates  # dog_candidates(params, resolution), handed in by solve_best_dog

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
        pick, value = choose_action(q, steps, self.safety, self.tolerance)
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
    look-ahead of :meth:`MinMaxSolver.min_max` at the actual state, reading
    the interpolated margin table (the candidate that concedes the least to
    the sheep's best look-ahead response; eq. 11's choice there among them).
    At a node (``rs`` and ``Δθ`` exactly a grid node's) it returns the DP's
    own choice from the table, which the look-ahead reproduces up to the
    rounding of the step's radial cell, so that ``solve(params, dog=this)``
    rebuilds the min-max tables exactly. The oracle sheep and the dog policy
    ask the same states in turn during a roll-out, so the last answer is
    remembered (a memo, no change to any result)."""

    def __init__(self, solver: MinMaxSolver):
        self.solver = solver
        self._last = None

    def __call__(self, rs, dtheta):
        solver = self.solver
        grid = solver.grid
        rs, dtheta = check_states(rs, dtheta, solver.params.radius)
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
        p = self.solver.params
        return f"MinMaxDog(speed_ratio={p.speed_ratio}, sheep_action={p.sheep_action!r}, dog_action={p.dog_action!r})"
