"""The oracle's cost guard: a solve's tables and sweep time estimated from its parameters, and refused over the limits.

:func:`estimate_cost` (an :class:`OracleCost`) reads only the parameters and
the resolution; :func:`check_cost` refuses with :class:`OracleTooLarge` above
:func:`cost_limits` (``$DOGSHEEP_ORACLE_MAX_MB``, ``$DOGSHEEP_ORACLE_MAX_SECONDS``).
The solves of :mod:`dogsheep_marl.analysis.oracle` apply it before they
allocate anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import OracleTooLarge
from ..params import GameParams
from . import oracle_cache
from .oracle_grid import LayerGrid
from .oracle_resolution import RESOLUTIONS, Resolution, resolution_named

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
DEFAULT_GAME = GameParams()
ACTION_CAUSES = ("n_deflections", "sheep_action", "best_dog")  # they cost time, not table size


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
        causes = [c for c in self.causes if not (size_only and c[0] in ACTION_CAUSES)]
        if not causes:
            return "no parameter exceeds its default (the limit is below the default game's cost)"
        return ", ".join(f"{name}={value!r} ({why})" for name, value, _, why in causes)


def tried_per_node(params: GameParams, resolution: Resolution) -> int:
    if params.sheep_action == "continuous":
        return resolution.n_actions + 2 * resolution.refine
    return params.n_deflections if params.sheep_action == "discrete" else 2


def dog_candidate_count(params: GameParams, resolution: Resolution) -> int:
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
    resolution = resolution_named(resolution)
    n_layers = LayerGrid.layers_for(params.radius, params.sheep_speed, resolution.radial) + 1
    nodes = n_layers * resolution.n_theta
    tried = tried_per_node(params, resolution)
    seconds = nodes * (TIME_PER_NODE + TIME_PER_ACTION * tried)
    table_bytes = 2 * 4 * nodes
    if best_dog:
        k = dog_candidate_count(params, resolution)
        per_node = TIME_PER_NODE + TIME_PER_ACTION * tried
        extra = nodes * (TIME_PER_NODE + TIME_PER_ACTION * k + BEST_DOG_OPEN[params.sheep_action] * per_node)
        dog_factor = (seconds + extra) / seconds
        seconds += extra
        table_bytes += 8 * nodes
    base, default = DEFAULT_GAME, RESOLUTIONS["default"]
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


def refuse_if_large(params: GameParams, cost: OracleCost, limits, check_bytes=True, check_time=True,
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
    refuse_if_large(params, cost, cost_limits(max_bytes, max_seconds),
                     call="solve_best_dog" if best_dog else "solve")
    return cost
