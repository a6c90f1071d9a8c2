"""What imitation learns from: the teacher that labels the states, and where its labels weigh most.

**The oracle** (``imitation.teacher=oracle``, the default): the exact best response to
eq. 11's dog (:func:`dogsheep_marl.analysis.oracle.solve`); imitating it measures how
close a network can get to the optimum when it is told the answer.

**The hold** (``imitation.teacher=hold``, the continuous set only; not in the paper): an
expert that takes the oracle's escapes and is easier to fit. At η = 4.5 about a third of
the oracle's escapes clear the capture distance by 0.13 distance units (the *knife-edge*
escapes): the sheep circles inside ``r0 = R/η`` until the dog is at its antipode, then
dashes. The oracle's circling, computed on a grid, wobbles; a network fitted to it loses
those escapes (docs/training.md, *η = 4.5*). The hold replaces it with a closed form:

* inside ``r0``, the *deadbeat hold* (:class:`DeadbeatHold`): with ``ε = π − |Δθ|`` the
  sheep's distance from the dog's antipode and ``ω = Vd/R`` the dog's move in a step
  (eq. 11's dog runs at full speed towards the sheep), the deflection whose angular move
  ``φ = atan2(vs·sin δ, rs + vs·cos δ)`` (the spec's step) is ``φ* = ε + ω``, which puts
  the dog exactly at the antipode after the step: ``δ = φ* + arcsin(rs·sin φ*/vs)``, turned
  away from the dog; where no deflection reaches ``φ*``, the full turn ``π/2``;
* from ``r0`` on, the oracle, its action from radius ``FAR`` on moved ``hold_shift``
  towards the radial (``benchmarks/knife_edge_hold.py`` measured how far the dash's end
  may be moved and still escape: 0.005 is inside it at η = 4.5).

Its results record its own grade beside the network's (``teacher_grade``), so what the
network reaches is read against what it was shown.

**Knife weights** (``imitation.knife_weight`` w): each state's loss is weighted by
``1 + w`` where the oracle's margin there is in ``(0, KNIFE]`` distance units (the states
whose precision decides a knife-edge escape), 1 elsewhere.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..params import GameParams
from ..policies import HALF_PI, DeflectionSheep, tangent_deflection

TEACHERS = ("oracle", "hold")
KNIFE = 0.5   # distance units: a knife-edge state's margin at most (benchmarks/knife_edge.py)
FAR = 100.0   # the radius from which the hold's dash is moved by its shift


def banded(inner, outer, lo: float, hi: float, radius: float, shift: float = 0.0):
    """A sheep (observation batches, NumPy or torch) that plays ``outer`` where the sheep's radius
    is in ``[lo, hi)``, its action moved ``shift`` (``+``: more tangential; clipped to ``[−1, 1]``),
    and ``inner`` elsewhere."""
    def sheep(obs):
        o = np.asarray(obs, dtype=np.float32)
        r = o[:, :1] * radius
        a = np.asarray(outer(o))
        a = np.clip(a + shift * np.sign(a), -1.0, 1.0)
        return np.where((r >= lo) & (r < hi), a, np.asarray(inner(o))).astype(np.float32)
    return sheep


class DeadbeatHold(DeflectionSheep):
    """The deadbeat hold inside ``r0``, the tangent sheep's dash outside (module docstring)."""

    needs_straight = False

    def deflection(self, rs, dtheta, xp):
        p = self.params
        away = xp.where(dtheta < 0, -1.0, 1.0)  # turned away from the dog (+ at Δθ = 0)
        wanted = (math.pi - xp.abs(dtheta)) + p.dog_speed / p.radius  # φ* = ε + ω
        x = rs * xp.sin(xp.clip(wanted, 0.0, HALF_PI)) / p.sheep_speed
        reachable = (x <= 1.0) & (wanted < HALF_PI)
        x = xp.clip(x, 0.0, 1.0)
        hold = xp.where(reachable, xp.clip(wanted + xp.atan2(x, xp.sqrt(1.0 - x * x)), 0.0, HALF_PI), HALF_PI)
        return xp.where(rs < p.r0, away * hold, tangent_deflection(rs, dtheta, p, xp))


def hold_teacher(params: GameParams, oracle, shift: float, shift_from: float = FAR):
    """The deadbeat hold inside ``r0``, ``oracle`` outside, its action from radius
    ``shift_from`` on (``r0`` at the least) moved ``shift`` towards the radial."""
    inside_out = banded(DeadbeatHold(params), oracle, params.r0, math.inf, params.radius)
    return banded(inside_out, oracle, max(shift_from, params.r0), math.inf, params.radius, -shift)


def teacher(name: str, params: GameParams, solution, shift: float = 0.0):
    """The labelling policy ``name`` (:data:`TEACHERS`) of the game, from the oracle's ``solution``."""
    if name == "oracle":
        return solution.policy()
    return hold_teacher(params, solution.policy(), shift)


def knife_weights(solution, params: GameParams, obs: torch.Tensor, weight: float) -> torch.Tensor:
    """``1 + weight`` on the states (observation rows) where the oracle's margin is in
    ``(0, KNIFE]``, 1 elsewhere (float32 ``[N]``)."""
    if weight == 0:
        return torch.ones(obs.shape[0])
    o = obs.double().numpy()
    margin = solution.value(o[:, 0] * params.radius, np.arctan2(o[:, 1], o[:, 2]))
    return torch.as_tensor(1.0 + weight * ((margin > 0) & (margin <= KNIFE)), dtype=torch.float32)
