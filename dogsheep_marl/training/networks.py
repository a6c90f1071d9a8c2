"""Stacked networks: ``M`` independent MLPs of one shape, computed as one.

A population's members (and a one-member run, ``M = 1``) keep their weights
stacked: each layer's weight ``[M, a, b]`` and bias ``[M, 1, b]`` is one tensor
whose row ``m`` is member ``m``'s, so one batched matrix product
(``torch.baddbmm``) computes every member, and the optimiser, the per-member
gradient clip, the soft target update and compaction each act on a few tensors.
:attr:`StackedMLP.flat` lays a member's parameters out as one row ``[M, P]``, the
form of checkpoints and snapshots.

Gradients are autograd's. A loss reads the weights through *leaves* that share
their storage (:meth:`StackedMLP.leaf`); members' parameters are disjoint rows, so
the gradient of the sum of the members' losses is, row by row, each member's own
gradient (``tests/test_learning_core.py`` checks a population
of three against three one-member runs). Each member is initialised as
:func:`dogsheep_marl.training.models.mlp` initialises one (PyTorch's ``nn.Linear``
default, from the member's own seed); :meth:`StackedMLP.load_member` and
:meth:`StackedMLP.export_member` move one member's weights in and out of that plain
network, the format of every checkpoint.

A network may read Fourier features of its input first (``fourier = [k, σ]``,
:class:`dogsheep_marl.training.models.FourierFeatures`): each member's fixed matrix
``B`` ``[n_in, k]`` is a *buffer* (:attr:`StackedMLP.buffers`), stacked as the weights
are, carried by :attr:`StackedMLP.flat` (so a snapshot row holds it) and never trained.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ..errors import ConfigError

# In place on a product's fresh output (which no backward pass needs): one allocation
# less per layer.
ACTIVATIONS = {"relu": torch.relu_, "tanh": torch.tanh_, "elu": lambda x: F.elu(x, inplace=True)}


class StackedMLP:
    """``M`` MLPs of one shape: input ``[M, B, n_in]`` → output ``[M, B, n_out]``,
    member ``m`` computed by its own weights only. ``squash``: a tanh on the output
    (DDPG's actor, actions in (−1, 1)). :attr:`params`: the layers' tensors, weight
    and bias in turn."""

    def __init__(self, members: int, n_in: int, n_out: int, hidden, activation: str, squash: bool = False,
                 device="cpu", fourier=None):
        if activation not in ACTIVATIONS:
            raise ConfigError(f"invalid config activation={activation!r}: must be one of {sorted(ACTIVATIONS)}")
        self.buffer_shapes = [] if fourier is None else [(n_in, int(fourier[0]))]  # B of the Fourier features
        widths = [n_in + 2 * sum(k for _, k in self.buffer_shapes), *hidden, n_out]
        self.shapes = list(zip(widths, widths[1:]))
        self.activation, self.squash = activation, squash
        self.params = [torch.zeros((members, *shape), device=device) for shape in self.param_shapes()]
        self.buffers = [torch.zeros((members, *shape), device=device) for shape in self.buffer_shapes]

    def param_shapes(self) -> list[tuple[int, int]]:
        """Each parameter tensor's shape but its member dimension: ``(a, b)`` and ``(1, b)`` per layer."""
        return [shape for a, b in self.shapes for shape in ((a, b), (1, b))]

    def stored_shapes(self) -> list[tuple[int, int]]:
        """:meth:`param_shapes`, then the buffers': the layout of :attr:`flat`."""
        return self.param_shapes() + self.buffer_shapes

    def inputs(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` ``[M, B, n_in]``, with its Fourier features ``sin``, ``cos`` of ``2π x B`` after it if the
        network has them (as :class:`~dogsheep_marl.training.models.FourierFeatures` computes them)."""
        if not self.buffers:
            return x
        phase = torch.bmm(2 * math.pi * x, self.buffers[0])
        return torch.cat([x, phase.sin(), phase.cos()], -1)

    @property
    def members(self) -> int:
        return self.params[0].shape[0]

    @property
    def flat(self) -> torch.Tensor:
        """Every member's parameters (and buffers) as one row, ``[M, P]`` (a copy)."""
        return flatten(self.params + self.buffers)

    @flat.setter
    def flat(self, value: torch.Tensor) -> None:
        tensors = unflatten(value, self.stored_shapes())
        self.params, self.buffers = tensors[:len(self.params)], tensors[len(self.params):]

    def layers(self, params: list | None = None) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The layers' ``(weight [M, a, b], bias [M, 1, b])`` of ``params`` (default :attr:`params`)."""
        params = self.params if params is None else params
        return list(zip(params[0::2], params[1::2]))

    def preactivation(self, x: torch.Tensor, params: list | None = None) -> torch.Tensor:
        """The members' last layer for ``x`` ``[M, B, n_in]``, before the output's tanh (the
        network's output where it has none); ``params``: the weights to read (default
        :attr:`params`; a :meth:`leaf` for a gradient)."""
        act, layers = ACTIVATIONS[self.activation], self.layers(params)
        x = self.inputs(x)
        for i, (w, b) in enumerate(layers):
            x = torch.baddbmm(b, x, w)
            if i < len(layers) - 1:
                x = act(x)
        return x

    def __call__(self, x: torch.Tensor, params: list | None = None) -> torch.Tensor:
        z = self.preactivation(x, params)
        return torch.tanh(z) if self.squash else z

    def leaf(self) -> list[torch.Tensor]:
        """The weights as fresh autograd leaves sharing :attr:`params`' storage: a loss
        computed through them leaves each one's gradient in its ``.grad`` (read it before
        the weights change)."""
        return [p.detach().requires_grad_(True) for p in self.params]

    def copy(self) -> "StackedMLP":
        """An independent copy (a target network)."""
        other = object.__new__(StackedMLP)
        other.shapes, other.activation, other.squash = self.shapes, self.activation, self.squash
        other.buffer_shapes = self.buffer_shapes
        other.params = [p.clone() for p in self.params]
        other.buffers = [b.clone() for b in self.buffers]
        return other

    def with_rows(self, flat: torch.Tensor) -> "StackedMLP":
        """A network of this shape holding the rows ``flat`` ``[M', P]`` (past snapshots, one exported row)."""
        other = self.copy()
        other.flat = flat.reshape(-1, sum(a * b for a, b in self.stored_shapes()))
        return other

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the members ``idx``."""
        self.params = [p[idx].contiguous() for p in self.params]
        self.buffers = [b[idx].contiguous() for b in self.buffers]

    def state_dict(self) -> dict:
        return {"flat": self.flat}

    def load_state_dict(self, state: dict) -> None:
        for p, saved in zip(self.params + self.buffers, unflatten(state["flat"], self.stored_shapes()), strict=True):
            p.copy_(saved)

    @staticmethod
    def _linears(net: nn.Module) -> list[nn.Linear]:
        return [m for m in net.modules() if isinstance(m, nn.Linear)]

    @staticmethod
    def _buffers(net: nn.Module) -> list[torch.Tensor]:
        return [b for _, b in net.named_buffers()]

    def _pairs(self, net: nn.Module, outputs: slice):
        """Each layer's stacked weight and bias beside ``net``'s linear layer, the last one's
        columns cut to ``outputs`` (the outputs ``net`` holds)."""
        layers = self.layers()
        for i, ((w, b), linear) in enumerate(zip(layers, self._linears(net), strict=True)):
            cols = outputs if i == len(layers) - 1 else slice(None)
            yield w[:, :, cols], b[:, 0, cols], linear

    @torch.no_grad()
    def load_member(self, m: int, net: nn.Module, outputs: slice = slice(None)) -> None:
        """Member ``m`` takes the weights (and Fourier matrix) of a plain network of the same shape,
        or, with ``outputs``, of one whose last layer holds only those outputs (a SAC or PPO actor's
        mean row); the other outputs' weights are left as they are."""
        for w, b, linear in self._pairs(net, outputs):
            w[m].copy_(linear.weight.T)
            b[m].copy_(linear.bias)
        for mine, theirs in zip(self.buffers, self._buffers(net), strict=True):
            mine[m].copy_(theirs)

    @torch.no_grad()
    def export_member(self, m: int, net: nn.Module, outputs: slice = slice(None)) -> nn.Module:
        """``net`` (a plain network of the same shape, or with ``outputs`` only those of the last
        layer) with member ``m``'s weights (and Fourier matrix)."""
        for w, b, linear in self._pairs(net, outputs):
            linear.weight.copy_(w[m].T)
            linear.bias.copy_(b[m])
        for mine, theirs in zip(self.buffers, self._buffers(net), strict=True):
            theirs.copy_(mine[m])
        return net


def flatten(tensors: list[torch.Tensor]) -> torch.Tensor:
    """Stacked tensors ``[M, ...]`` as one row per member, ``[M, P]`` (a copy)."""
    return torch.cat([t.reshape(t.shape[0], -1) for t in tensors], 1)


def unflatten(flat: torch.Tensor, shapes) -> list[torch.Tensor]:
    """:func:`flatten`'s inverse: contiguous tensors ``[M, *shape]`` from rows ``[M, P]``."""
    out, start = [], 0
    for shape in shapes:
        n = shape[0] * shape[1]
        out.append(flat[:, start : start + n].reshape(flat.shape[0], *shape).clone())
        start += n
    return out
