"""The kinematic regions of paper §4 (Fig. 2), element-wise on any backend."""

from __future__ import annotations

from ..params import GameParams
from ..rules import Region


def in_m1(rs, dtheta, p: GameParams, xp):
    """Eq. 13: ``M1 = {r0 ≤ rs < R, |Δθ| ≤ (R − rs)·Vd/(vs·R)}``, where the dog
    reaches the sheep's exit point first whatever the sheep does."""
    outer = xp.logical_and(rs >= p.r0, rs < p.radius)
    return xp.logical_and(outer, xp.abs(dtheta) <= (p.radius - rs) * p.speed_ratio / p.radius)


def region(rs, dtheta, p: GameParams, xp):
    """The :class:`~dogsheep_marl.rules.Region` code of a state: M0 (``rs < r0``),
    M1 (eq. 13) or Mr∖M1."""
    return xp.where(
        rs < p.r0,
        int(Region.M0),
        xp.where(in_m1(rs, dtheta, p, xp), int(Region.M1), int(Region.MR_MINUS_M1)),
    )
