"""The best dog against a given sheep: its DP, its solution (the sheep's exploitability) and its policy.

:class:`ResponseSolver` is the sweep of
:func:`~dogsheep_marl.analysis.oracle.solve_dog_response`, which returns a
:class:`DogResponseSolution`; :class:`ResponseDog` plays its dog against the
real sheep. The method: :mod:`dogsheep_marl.analysis.oracle`, *The best dog
against a given sheep*.
"""

from __future__ import annotations

import numpy as np

from ..policies import Policy, decode
from .oracle_dogs import scripted_dog
from .oracle_resolution import Resolution
from .oracle_solutions import BestDog, MarginTables, dog_actions
from .oracle_solver import POINTS_PER_CHUNK, Solver


class ResponseSolver(Solver):
    """The tables of :func:`solve_dog_response`: the sheep's action at every
    state is the given sheep's, and the dog takes the candidate that leaves it
    the least margin."""

    def __init__(self, params, grid, resolution, safety, margin, steps, dog_table, sheep, candidates):
        super().__init__(params, grid, resolution, safety, margin, steps)
        self.dog_table, self.sheep = dog_table, sheep
        self.scripted = scripted_dog(params)
        self.candidates = candidates  # dog_candidates(params, resolution), handed in by solve_dog_response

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

    def __init__(self, solver: "ResponseSolver", resolution: Resolution, sheep_policy):
        super().__init__(solver, resolution)
        self.sheep_policy = sheep_policy

    @property
    def dog_table(self) -> np.ndarray:
        """The dog's arc fraction ``s`` at every node, shape ``grid.shape``."""
        return self.solver.dog_table

    def dog_policy(self) -> "ResponseDog":
        """The best dog against this sheep, as a dog policy."""
        return ResponseDog(self)


class ResponseDog(Policy):
    """The dog of a :class:`DogResponseSolution` as a dog policy: at every
    observation it asks the sheep policy what it will do (a greedy learned
    sheep is a deterministic function of the observation both agents see, so
    a dog that knows the sheep's rule knows its move) and answers with
    :meth:`ResponseSolver.answer`'s one-step look-ahead on the interpolated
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
        solver = self.solution.solver
        s = np.empty(rs_np.shape)
        chunk = max(1, POINTS_PER_CHUNK // (solver.candidates.size + 1))
        for start in range(0, rs_np.size, chunk):
            part = slice(start, start + chunk)
            s[part] = solver.answer(rs_np[part], dtheta_np[part], action[part])[0]
        return dog_actions(s.reshape(shape), self.params, rs)

    __repr__ = BestDog.__repr__
