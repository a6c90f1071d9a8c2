"""The oracle's grid over the relative state ``(rs, Δθ)`` and its interpolation.

The radial nodes are uniform in ``u = rs²``, from the centre (``u = 0``) to the
rim (``u = R²``), no further apart than ``vs²``. Every sheep step has
``rs'² = rs² + 2·rs·vs·cos δ + vs² ≥ rs² + vs²`` (``|δ| ≤ π/2``), so a step from
radial layer ``j`` always lands at or beyond layer ``j + 1``: sweeping the
layers from the rim inwards, every value a step reads is already known, and the
dynamic programme is a single sweep with no iteration.

The angular nodes are uniform and periodic: ``Δθ_k = wrap(−π + 2πk/N)`` (node 0
is ``Δθ = π``, where the scripted dog's tie goes to ``+1``). Values between
nodes are bilinear in ``(u, Δθ)``.
"""

from __future__ import annotations

import math

import numpy as np

from .. import rules
from ..ops import NUMPY


class LayerGrid:
    """Radial layers uniform in ``rs²`` (``refinement`` layers per ``vs²``) by
    ``n_theta`` periodic angles."""

    def __init__(self, radius: float, sheep_speed: float, n_theta: int, refinement: int):
        self.radius = radius
        self.n_layers = self.layers_for(radius, sheep_speed, refinement)
        self.du = radius * radius / self.n_layers
        self.rs = np.sqrt(np.arange(self.n_layers + 1) * self.du)
        self.rs[-1] = radius  # the rim, exactly
        self.n_theta = n_theta
        self.dtheta_step = 2.0 * math.pi / n_theta
        self.dtheta = rules.wrap(-math.pi + self.dtheta_step * np.arange(n_theta), NUMPY)

    @staticmethod
    def layers_for(radius: float, sheep_speed: float, refinement: int) -> int:
        """The number of radial cells, ``⌈refinement·(R / vs)²⌉``, without
        building the grid (the oracle's cost estimate reads it)."""
        return max(1, math.ceil(refinement * radius * radius / (sheep_speed * sheep_speed)))

    @property
    def shape(self):
        """``(layers, angles)``: the shape of a table of node values."""
        return (self.n_layers + 1, self.n_theta)

    def stencil(self, rs, dtheta, lowest_layer: int = 0):
        """The four nodes around each point and their bilinear weights:
        ``(flat indices (4, n), weights (4, n))``.

        ``rs`` is clamped to ``[0, R]`` and the radial cell to layers
        ``≥ lowest_layer`` (the DP passes the layer above the one it computes:
        a step lands there or beyond, up to rounding).
        """
        rs = np.asarray(rs, np.float64).ravel()
        dtheta = np.asarray(dtheta, np.float64).ravel()
        position = np.clip(rs, 0.0, self.radius) ** 2 / self.du
        low = np.clip(np.floor(position), min(lowest_layer, self.n_layers - 1), self.n_layers - 1)
        w_up = np.clip(position - low, 0.0, 1.0)
        angle = (dtheta + math.pi) / self.dtheta_step
        k = np.floor(angle)
        w_next = angle - k
        k0 = np.mod(k, self.n_theta).astype(np.int64)
        k1 = np.mod(k0 + 1, self.n_theta)
        row0 = low.astype(np.int64) * self.n_theta
        row1 = row0 + self.n_theta
        index = np.stack((row0 + k0, row0 + k1, row1 + k0, row1 + k1))
        weight = np.stack(
            ((1 - w_up) * (1 - w_next), (1 - w_up) * w_next, w_up * (1 - w_next), w_up * w_next)
        )
        return index, weight

    def product_stencil(self, rs, dtheta):
        """:meth:`stencil` at every point of the product of ``rs`` (rows) and ``dtheta``
        (columns), points in row-major order: the same indices and weights, element for
        element, as ``stencil`` of the broadcast arrays, with the radial part computed once
        per row and the angular part once per column (the integral of
        :meth:`~dogsheep_marl.analysis.oracle_solutions.MarginTables.escape_probability`
        runs on such a product)."""
        rs = np.asarray(rs, np.float64).ravel()
        dtheta = np.asarray(dtheta, np.float64).ravel()
        position = np.clip(rs, 0.0, self.radius) ** 2 / self.du
        low = np.clip(np.floor(position), 0, self.n_layers - 1)
        w_up = np.clip(position - low, 0.0, 1.0)[:, None]
        angle = (dtheta + math.pi) / self.dtheta_step
        k = np.floor(angle)
        w_next = (angle - k)[None, :]
        k0 = np.mod(k, self.n_theta).astype(np.int64)
        k1 = np.mod(k0 + 1, self.n_theta)[None, :]
        k0 = k0[None, :]
        row0 = (low.astype(np.int64) * self.n_theta)[:, None]
        row1 = row0 + self.n_theta
        index = np.stack((row0 + k0, row0 + k1, row1 + k0, row1 + k1)).reshape(4, -1)
        weight = np.stack(
            ((1 - w_up) * (1 - w_next), (1 - w_up) * w_next, w_up * (1 - w_next), w_up * w_next)
        ).reshape(4, -1)
        return index, weight

    @staticmethod
    def apply(table, stencil):
        """Interpolate a table of node values (shape :attr:`shape`) with a
        :meth:`stencil`; float64, one value per point."""
        index, weight = stencil
        return np.einsum("kn,kn->n", table.ravel()[index].astype(np.float64), weight)
