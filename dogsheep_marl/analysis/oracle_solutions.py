"""The oracle's solved tables read between the nodes, and the policies that play them.

:class:`MarginTables` (value, escapable set, steps to go, escape probability)
is what every solve returns; :class:`OracleSolution` and its oracle sheep
(:class:`OracleSheep`), the min-max solution (:class:`BestDogSolution`) and its
dog policy (:class:`BestDog`) build on it. The solves themselves:
:mod:`dogsheep_marl.analysis.oracle`.
"""

from __future__ import annotations

import numpy as np

from .. import rules
from ..ops import NUMPY, ops_for
from ..params import GameParams
from ..policies import Policy, decode, deflection_to_action
from .oracle_resolution import Resolution
from .oracle_solver import POINTS_PER_CHUNK, Solver


def check_states(rs, dtheta, radius: float):
    rs, dtheta = np.broadcast_arrays(np.asarray(rs, np.float64), np.asarray(dtheta, np.float64))
    if not np.all((rs >= 0.0) & (rs <= radius)):
        raise ValueError(f"invalid rs: must be in [0, radius={radius}]")
    if not np.all(np.isfinite(dtheta)):
        raise ValueError("invalid dtheta: must be finite")
    return rs, dtheta


class MarginTables:
    """A solve's margin and steps-to-go tables on a :class:`LayerGrid`, read
    between the nodes: what every solution below has in common."""

    def __init__(self, solver: Solver, resolution: Resolution):
        self.params, self.grid, self.safety = solver.params, solver.grid, solver.safety
        self.resolution = resolution
        self.solver = solver

    @property
    def margin(self) -> np.ndarray:
        """The margin at every node, shape ``grid.shape`` (layers from the centre out)."""
        return self.solver.margin

    def _interpolate(self, table, rs, dtheta):
        rs, dtheta = check_states(rs, dtheta, self.params.radius)
        return self.grid.apply(table, self.grid.stencil(rs, dtheta)).reshape(rs.shape)

    def value(self, rs, dtheta):
        """The margin ``m(rs, Δθ)``, interpolated; ``rs`` in ``[0, R]``."""
        return self._interpolate(self.solver.margin, rs, dtheta)

    def escapable(self, rs, dtheta):
        """Whether the sheep escapes from ``(rs, Δθ)`` against this dog: ``m > 0``."""
        return self.value(rs, dtheta) > 0.0

    def steps_to_go(self, rs, dtheta):
        """Steps the sheep takes to reach the rim (in the DP's plays,
        which go on through captures), interpolated."""
        return self._interpolate(self.solver.steps, rs, dtheta)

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
        # the ceilings at several margins (the grade's robust part) cost one pass. The
        # points are a product (rs by row, Δθ by column), so each chunk of rows is
        # interpolated with the grid's product stencil: the same numbers as
        # interpolating every point (tests/test_oracle.py), in half the time.
        memo = self.__dict__.setdefault("_integration_margins", {})
        if (p.sheep_spawn, n) not in memo:
            u = (np.arange(n) + 0.5) / n
            rows = max(1, POINTS_PER_CHUNK // n)
            rs, theta_s, theta_d = rules.start_from_uniforms(u[:, None], u[None, :], 0.5, p, NUMPY)
            dtheta = rules.relative_angle(theta_s, theta_d, NUMPY)
            check_states(rs, dtheta, p.radius)
            memo[(p.sheep_spawn, n)] = np.concatenate([
                self.grid.apply(self.solver.margin, self.grid.product_stencil(rs[start:start + rows], dtheta))
                for start in range(0, n, rows)])
        return int(np.count_nonzero(memo[(p.sheep_spawn, n)] > margin_above)) / (n * n)


class OracleSolution(MarginTables):
    """A solved game: the margin tables (:class:`MarginTables`), the dog they
    answer and the action set the oracle sheep chooses from."""

    def __init__(self, solver: Solver, resolution: Resolution, dog, key: str):
        super().__init__(solver, resolution)
        self.dog, self.key = dog, key

    def decide(self, rs, dtheta):
        """The oracle's choice at states ``(rs, Δθ)`` (1-d float64 arrays):
        ``(deflection, margin, steps to go)``, each per state."""
        rs, dtheta = check_states(rs, dtheta, self.params.radius)
        rs, dtheta = rs.ravel(), dtheta.ravel()
        s = np.broadcast_to(np.asarray(self.dog(rs, dtheta), np.float64), rs.shape)
        out = [np.empty(rs.shape) for _ in range(3)]
        chunk = max(1, POINTS_PER_CHUNK // (self.solver.actions.size + 2 * self.solver.refine))
        for start in range(0, rs.size, chunk):
            part = slice(start, start + chunk)
            for table, result in zip(out, self.solver.decide(rs[part], dtheta[part], s[part])):
                table[part] = result
        return tuple(out)

    def policy(self) -> "OracleSheep":
        """The oracle sheep, a policy for the environment and the evaluation."""
        return OracleSheep(self)


class OracleSheep(Policy):
    """The oracle's sheep: the lexicographic greedy one-step look-ahead on the
    solution's tables (:mod:`dogsheep_marl.analysis.oracle`), for observation batches (NumPy or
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
        return self.solver.dog_table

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
        return dog_actions(s, self.params, rs)

    def __repr__(self):
        p = self.params
        return (f"{type(self).__name__}(speed_ratio={p.speed_ratio}, sheep_action={p.sheep_action!r}, "
                f"dog_action={p.dog_action!r})")


def dog_actions(s, params: GameParams, like):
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
