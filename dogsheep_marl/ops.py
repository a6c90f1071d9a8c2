"""Array namespaces, so the rules are written once and run on three backends.

The rules in :mod:`dogsheep_marl.rules` take an ``xp`` argument holding the few
element-wise functions they need. Three namespaces exist:

* :data:`SCALAR` works on Python floats with :mod:`math`; the PettingZoo env uses
  it because one ``math.sin`` costs a tenth of one ``numpy.sin`` on a scalar.
* :data:`NUMPY` works on NumPy arrays; the vectorised evaluation and the oracle
  use it.
* :func:`torch_ops` works on torch tensors; the batched TorchRL env uses it.

All three compute in float64 unless given float32 tensors.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np


def _scalar_where(cond, a, b):
    return a if cond else b


def _scalar_clip(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


SCALAR = SimpleNamespace(
    name="scalar",
    sin=math.sin,
    cos=math.cos,
    atan2=math.atan2,
    hypot=math.hypot,
    sqrt=math.sqrt,
    log=math.log,
    ceil=math.ceil,
    abs=abs,
    where=_scalar_where,
    clip=_scalar_clip,
    minimum=min,
    maximum=max,
    logical_and=lambda a, b: a and b,
    logical_not=lambda a: not a,
)

NUMPY = SimpleNamespace(
    name="numpy",
    sin=np.sin,
    cos=np.cos,
    atan2=np.arctan2,
    hypot=np.hypot,
    sqrt=np.sqrt,
    log=np.log,
    ceil=np.ceil,
    abs=np.abs,
    where=np.where,
    clip=np.clip,
    minimum=np.minimum,
    maximum=np.maximum,
    logical_and=np.logical_and,
    logical_not=np.logical_not,
)

_TORCH = None


def torch_ops() -> SimpleNamespace:
    """The torch namespace, built on first use so that importing the package
    does not import torch."""
    global _TORCH
    if _TORCH is None:
        import torch

        _TORCH = SimpleNamespace(
            name="torch",
            sin=torch.sin,
            cos=torch.cos,
            atan2=torch.atan2,
            hypot=torch.hypot,
            sqrt=torch.sqrt,
            log=torch.log,
            ceil=torch.ceil,
            abs=torch.abs,
            where=torch.where,
            clip=torch.clamp,
            minimum=torch.minimum,
            maximum=torch.maximum,
            logical_and=torch.logical_and,
            logical_not=torch.logical_not,
        )
    return _TORCH


def ops_for(x) -> SimpleNamespace:
    """The namespace that fits ``x``: torch for tensors, NumPy for arrays,
    :data:`SCALAR` for Python numbers."""
    if isinstance(x, np.ndarray):
        return NUMPY
    if isinstance(x, (float, int)):
        return SCALAR
    if type(x).__module__.startswith("torch"):
        return torch_ops()
    return NUMPY
