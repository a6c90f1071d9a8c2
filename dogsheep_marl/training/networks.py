"""Stacked networks: ``M`` independent MLPs of one shape, computed as one.

A population's members (and a one-member run, ``M = 1``) keep their weights
stacked: member ``m``'s parameters are row ``m`` of one tensor ``flat`` ``[M, P]``
(the layers' weights ``[M, a, b]`` and biases ``[M, 1, b]`` are views of it), so
one batched matrix product (``torch.baddbmm``) computes every member, and the
optimiser, the per-member gradient clip, the soft target update, compaction and
checkpoints each act on one tensor.

Gradients are autograd's. A loss reads the weights through *leaves* copied from
``flat`` for that update (:meth:`StackedMLP.leaf`, one per layer's weight and bias)
and :meth:`StackedMLP.grad_of` lays their gradient out as ``flat`` is; members'
parameters are disjoint rows, so the gradient of the sum of the members' losses is,
row by row, each member's own gradient (``tests/test_learning_core.py`` checks a population
of three against three one-member runs). Each member is initialised as
:func:`dogsheep_marl.training.models.mlp` initialises one (PyTorch's ``nn.Linear``
default, from the member's own seed); :meth:`StackedMLP.load_member` and
:meth:`StackedMLP.export_member` move one member's weights in and out of that plain
network, the format of every checkpoint.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..errors import ConfigError

ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh, "elu": F.elu}


class StackedMLP:
    """``M`` MLPs of one shape: input ``[M, B, n_in]`` → output ``[M, B, n_out]``,
    member ``m`` computed by its own weights only. ``squash``: a tanh on the output
    (DDPG's actor, actions in (−1, 1))."""

    def __init__(self, members: int, n_in: int, n_out: int, hidden, activation: str, squash: bool = False,
                 device="cpu"):
        if activation not in ACTIVATIONS:
            raise ConfigError(f"invalid config activation={activation!r}: must be one of {sorted(ACTIVATIONS)}")
        widths = [n_in, *hidden, n_out]
        self.shapes = list(zip(widths, widths[1:]))
        self.activation, self.squash = activation, squash
        self.flat = torch.zeros(members, sum(a * b + b for a, b in self.shapes), device=device)

    @property
    def members(self) -> int:
        return self.flat.shape[0]

    def layers(self, flat: torch.Tensor | list) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The layers' ``(weight [M, a, b], bias [M, 1, b])``: views of ``flat`` ``[M, P]``, or
        the tensors of a :meth:`leaf` as they are."""
        if isinstance(flat, list):
            return flat
        M, start, out = flat.shape[0], 0, []
        for a, b in self.shapes:
            w = flat[:, start : start + a * b].view(M, a, b)
            start += a * b
            out.append((w, flat[:, start : start + b].view(M, 1, b)))
            start += b
        return out

    def preactivation(self, x: torch.Tensor, flat: torch.Tensor | list | None = None) -> torch.Tensor:
        """The members' last layer for ``x`` ``[M, B, n_in]``, before the output's tanh
        (the network's output where it has none); ``flat``: the weights to read
        (default :attr:`flat`; a :meth:`leaf` for a gradient)."""
        act, layers = ACTIVATIONS[self.activation], self.layers(self.flat if flat is None else flat)
        for i, (w, b) in enumerate(layers):
            x = torch.baddbmm(b, x, w)
            if i < len(layers) - 1:
                x = act(x)
        return x

    def __call__(self, x: torch.Tensor, flat: torch.Tensor | list | None = None) -> torch.Tensor:
        z = self.preactivation(x, flat)
        return torch.tanh(z) if self.squash else z

    def leaf(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The weights as fresh autograd leaves, one contiguous copy per layer's weight and
        bias (a product's backward pass into strided views of one tensor, and the zeros
        each slice's backward fills it with, cost several times the arithmetic at many
        members): a loss computed through them has its gradient in :meth:`grad_of`."""
        return [(w.clone().requires_grad_(True), b.clone().requires_grad_(True)) for w, b in self.layers(self.flat)]

    def grad_of(self, leaf: list, out: torch.Tensor | None = None) -> torch.Tensor:
        """The gradient of a :meth:`leaf`'s weights as one ``[M, P]`` tensor, member ``m``'s in
        row ``m`` (written into ``out`` where given; zeros for a layer that got none)."""
        out = torch.empty_like(self.flat) if out is None else out
        for (w, b), (gw, gb) in zip(self.layers(out), leaf, strict=True):
            for view, param in ((w, gw), (b, gb)):
                if param.grad is None:
                    view.zero_()
                else:
                    view.copy_(param.grad)
        return out

    def copy(self) -> "StackedMLP":
        """An independent copy (a target network)."""
        other = object.__new__(StackedMLP)
        other.shapes, other.activation, other.squash = self.shapes, self.activation, self.squash
        other.flat = self.flat.clone()
        return other

    def with_rows(self, flat: torch.Tensor) -> "StackedMLP":
        """A network of this shape holding the rows ``flat`` ``[M', P]`` (past snapshots, one exported row)."""
        other = self.copy()
        other.flat = flat.reshape(-1, self.flat.shape[1]).clone()
        return other

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the members ``idx``."""
        self.flat = self.flat[idx].contiguous()

    def state_dict(self) -> dict:
        return {"flat": self.flat.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.flat.copy_(state["flat"])

    @staticmethod
    def _linears(net: nn.Module) -> list[nn.Linear]:
        return [m for m in net.modules() if isinstance(m, nn.Linear)]

    @torch.no_grad()
    def load_member(self, m: int, net: nn.Module) -> None:
        """Member ``m`` takes the weights of a plain network of the same shape."""
        for (w, b), linear in zip(self.layers(self.flat), self._linears(net), strict=True):
            w[m].copy_(linear.weight.T)
            b[m, 0].copy_(linear.bias)

    @torch.no_grad()
    def export_member(self, m: int, net: nn.Module) -> nn.Module:
        """``net`` (a plain network of the same shape) with member ``m``'s weights."""
        for (w, b), linear in zip(self.layers(self.flat), self._linears(net), strict=True):
            linear.weight.copy_(w[m].T)
            linear.bias.copy_(b[m, 0])
        return net
