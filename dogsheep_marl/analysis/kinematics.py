"""Paper §4: the kinematics of the dog–sheep game in continuous time, point agents.

The model of §4 (not the env): the dog runs on the circle of radius ``R`` at speed
``Vd``, the sheep inside it at ``vs = Vd/η``; both turn instantly; there is no
capture distance (the sheep is caught only if the dog stands on its exit point
when it arrives) and no time limit. Times are in the units the speeds are given
in (the env's steps, for :class:`~dogsheep_marl.params.GameParams`). States are
``(rs, Δθ)`` with ``Δθ = wrap(θs − θd)``, counter-clockwise positive, as in the
spec.

Two dashes recur below. Running straight out, the sheep reaches its exit point
``(R, θs)`` after ``(R − rs)/vs``; the dog gets there along the shorter arc after
``|Δθ|·R/Vd``. The eq. 11 dog does exactly that (it runs to the sheep's radius
and stops on it), so a straight sheep escapes iff eq. 15 holds at its start.

The real game has steps and a capture distance ``c``; its escape set differs
(the oracle computes it). In particular, a kinematic sheep that has to turn in
M0 first wins its dash by a margin that tends to zero, so any ``c > 0`` loses
many of those escapes.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from ..ops import NUMPY, SCALAR
from ..params import SHEEP_SPAWNS, GameParams
from ..rules import wrap
from ..rules import in_m1, region

__all__ = [
    "eq15_met",
    "escape_arc",
    "in_m1",
    "is_evadable",
    "kinematic_escape_probability",
    "kinematic_escapes",
    "kinematic_turn_time",
    "r0",
    "region",
    "straight_escape_probability",
]

PI = math.pi
TWO_PI = 2.0 * math.pi


def r0(params: GameParams) -> float:
    """``r0 = R·vs/Vd = R/η`` (§4.1): the radius where the sheep's best angular
    speed ``vs/rs`` equals the dog's ``Vd/R``; M0 is ``rs < r0``."""
    return params.r0


def _speed_ratios(speed_ratio, lowest: float, allowed: str) -> np.ndarray:
    eta = np.asarray(speed_ratio, dtype=np.float64)
    bad = ~(np.isfinite(eta) & (eta > lowest))
    if np.any(bad):
        raise ValueError(f"invalid speed_ratio={speed_ratio!r}: {allowed}")
    return eta


def _result(x):
    """A NumPy result as a Python scalar when it is 0-d."""
    return x.item() if np.ndim(x) == 0 else x


def is_evadable(speed_ratio):
    """Eq. 14: the game is evadable from M0 iff ``(R − r0)/vs < π·R/Vd``, i.e.
    ``η − 1 < π``, ``η < π + 1`` (a sheep at ``r0`` opposite the dog dashes out
    before the dog runs half the circle). Its negation is eq. 12, the game
    capturable from M0. Element-wise over ``speed_ratio > 0``."""
    eta = _speed_ratios(speed_ratio, 0.0, "must be a finite number > 0 (or an array of them)")
    return _result(eta - 1.0 < PI)


def eq15_met(rs, dtheta, params: GameParams):
    """Eq. 15, the sheep's evasion condition: ``(R − rs)/vs < |Δθ|·R/Vd``, its dash
    straight out beats the dog to its exit point. The paper states it for
    ``rs ∈ [0, r0]`` (when the kinematic sheep stops turning); for ``rs ≥ r0`` it
    is exactly "not in M1" (eq. 13). ``Δθ`` must be wrapped to (−π, π].
    Element-wise on floats, NumPy arrays or torch tensors."""
    p = params
    return (p.radius - rs) / p.sheep_speed < abs(dtheta) * p.radius / p.dog_speed


# -- eqs. 16–18: the arc of exit points a straight run reaches first ------------------------
def _race_margin(alpha, x, dtheta, eta):
    """(dog's time − sheep's time) to the exit point at ``θs + α``, in units of
    ``R/vs``: the dog runs the shorter arc ``|wrap(α + Δθ)|`` at ``η``, the sheep
    the chord of eq. 16, ``d/R = √(x² sin²α + (1 − x cos α)²)``, ``x = rs/R``."""
    chord = math.sqrt(x * x + 1.0 - 2.0 * x * math.cos(alpha))
    return abs(wrap(alpha + dtheta, SCALAR)) / eta - chord


def _tangent_offsets(x, eta):
    """The offsets ``α ∈ (0, π)`` of the exit points whose chord from the sheep is
    tangent to the circle of radius ``r0``: there the chord's length changes at
    ``R/η`` per radian, as fast as the dog's arc, so the race margin has a
    turning point. None when the sheep is inside ``r0``. (From
    ``x·sin α / (d/R) = 1/η``, a quadratic in ``cos α``.)"""
    k = 1.0 / eta
    disc = (1.0 - k * k) * (x * x - k * k)
    if disc <= 0.0:
        return ()
    root = math.sqrt(disc)
    return tuple(math.acos(min(1.0, max(-1.0, (k * k + sgn * root) / x))) for sgn in (1.0, -1.0))


def _escape_arc_one(x, dtheta, eta):
    """:func:`escape_arc` for one state with ``x = rs/R``, ``Δθ`` wrapped."""
    if not _race_margin(0.0, x, dtheta, eta) > 0.0:
        return math.nan, math.nan
    if dtheta < 0.0:  # the mirror image: α → −α, Δθ → −Δθ
        lo, hi = _escape_arc_one(x, -dtheta, eta)
        return -hi, -lo

    def margin(a):
        return _race_margin(a, x, dtheta, eta)

    # Towards the dog (α from 0 down to −Δθ) the margin falls monotonically to
    # −(distance to the dog): one root.
    lo = brentq(margin, -dtheta, 0.0, xtol=1e-14)
    # Away from the dog (α from 0 up to 2π − Δθ, the dog's point again) the margin
    # can rise and fall several times; between consecutive turning points (the
    # dog's antipode α = π − Δθ, where its arc peaks, and the r0-tangent offsets)
    # it is monotone, so the first turning point with margin ≤ 0 brackets the
    # nearest root.
    apex, end = PI - dtheta, TWO_PI - dtheta
    turning = {apex, end}
    for a in _tangent_offsets(x, eta):
        if a < apex:
            turning.add(a)  # where the dog's arc grows
        if apex < TWO_PI - a < end:
            turning.add(TWO_PI - a)  # where it shrinks
    start = 0.0
    for a in sorted(b for b in turning if b > 0.0):
        m = margin(a)
        if m <= 0.0:
            return lo, (a if m == 0.0 else brentq(margin, start, a, xtol=1e-14))
        start = a
    raise AssertionError("unreachable: the margin is negative at the dog's own point")


_escape_arc_vec = np.vectorize(_escape_arc_one, otypes=[float, float])


def _check_states(rs, dtheta, p: GameParams):
    rs = np.asarray(rs, dtype=np.float64)
    dtheta = np.asarray(dtheta, dtype=np.float64)
    if not np.all(np.isfinite(rs) & (rs >= 0.0) & (rs < p.radius)):
        raise ValueError(f"invalid rs={rs!r}: must be finite and in [0, radius={p.radius})")
    if not np.all(np.isfinite(dtheta)):
        raise ValueError(f"invalid dtheta={dtheta!r}: must be finite")
    return rs, wrap(dtheta, NUMPY)


def escape_arc(rs, dtheta, params: GameParams):
    """Eqs. 16–18: the ends ``(α−, α+)`` of the arc of exit points ``(R, θs + α)``
    that the sheep reaches before the dog, running straight at them.

    The race is the paper's definition (§4.2.3, "if the sheep runs straight toward
    E0∓ the dog would catch it just in time"): the sheep covers the chord
    ``d(α)`` of eq. 16 at ``vs``; the dog races to the exit point itself, along
    the shorter arc at ``Vd``; the ends solve eq. 17,
    ``d(α)/vs = |wrap(α + Δθ)|·R/Vd``. They are found numerically (Brent's
    method, to 1e-14 rad). Running at a point strictly inside escapes from any
    dog, since none reaches it sooner; the eq. 11 dog, which follows the sheep's
    radius instead, may also miss points outside.

    Returned as offsets from the sheep's polar angle, counter-clockwise positive:
    ``θE0− = θs + α−`` is the clockwise end and ``θE0+ = θs + α+`` the
    counter-clockwise one, ``α− < 0 < α+`` and ``α+ − α− < 2π`` (an end may lie
    more than π from ``θs``). The paper's eq. 18 labels the ends by the side of
    the dog, garbled in the text; these labels are the spec's convention.

    The arc is the connected set of winning exit points that contains
    ``E0 = (R, θs)``, the paper's "open neighbourhood of θE0". It exists iff
    eq. 15 holds (the radial dash wins): always in Mr∖M1, never in M1, and in M0
    once the kinematic sheep has turned far enough. Otherwise both ends are
    NaN. Outside ``r0`` the winning exit points can form a second arc, around
    the dog's antipode, which is not this one.

    Element-wise over ``rs ∈ [0, R)`` and finite ``Δθ`` (wrapped to (−π, π]);
    scalars give a pair of floats, arrays a pair of arrays (a Python loop).
    """
    rs, dtheta = _check_states(rs, dtheta, params)
    lo, hi = _escape_arc_vec(rs / params.radius, dtheta, params.speed_ratio)
    return _result(lo), _result(hi)


# -- the kinematic sheep of §4.2 --------------------------------------------------------------
def kinematic_turn_time(rs, dtheta, params: GameParams):
    """How long the kinematic sheep (§4.2.1) turns before eq. 15 holds and it runs
    straight, in continuous time.

    Inside M0 it heads tangentially away from the dog (``δ = ±π/2``). In continuous
    time a tangential heading keeps ``rs`` fixed (``d rs/dt = vs·cos δ = 0``; the
    env's steps are straight segments along the tangent, so there ``rs²`` grows
    by ``vs²`` a step, a growth that vanishes as the steps shrink), while the eq. 11
    dog follows, so ``|Δθ|`` grows at ``vs/rs − Vd/R > 0``. Eq. 15 turns true when
    ``|Δθ|`` passes ``θ* = η·(1 − rs/R)``, after
    ``(θ* − |Δθ|)/(vs/rs − Vd/R)``, if ``θ* < π``. If ``θ* ≥ π`` (possible only
    for ``η > π``, at ``rs ≤ R·(1 − π/η)``) it never does: ``|Δθ|`` reaches π
    and stays there, the sheep circling opposite the dog forever (``inf``).

    0 when eq. 15 already holds or ``rs ≥ r0`` (the sheep runs straight at once).
    Element-wise over ``rs ∈ [0, R)`` and finite ``Δθ`` (wrapped).
    """
    p = params
    rs, dtheta = _check_states(rs, dtheta, p)
    target = p.speed_ratio * (1.0 - rs / p.radius)
    with np.errstate(divide="ignore"):
        rate = p.sheep_speed / rs - p.dog_speed / p.radius
        turning = (target - np.abs(dtheta)) / rate
    straight_now = eq15_met(rs, dtheta, p) | (rs >= p.r0)
    return _result(np.where(straight_now, 0.0, np.where(target < PI, turning, math.inf)))


def kinematic_escapes(rs, dtheta, params: GameParams):
    """Whether the kinematic sheep (§4.2.1) escapes the eq. 11 dog in continuous
    time: in Mr it runs straight, escaping iff eq. 15 holds (not in M1); in M0 it
    turns at its radius until eq. 15 holds (see :func:`kinematic_turn_time`), which
    it reaches iff ``(R − rs)/vs < π·R/Vd`` (eq. 14 at its own radius instead of
    ``r0``), whatever ``Δθ``. Those that had to turn first win by a margin that
    tends to zero: the dash starts the instant the race is no longer lost.
    Element-wise over ``rs ∈ [0, R)`` and finite ``Δθ`` (wrapped)."""
    p = params
    rs, dtheta = _check_states(rs, dtheta, p)
    wins_opposite = (p.radius - rs) / p.sheep_speed < PI * p.radius / p.dog_speed
    return _result(eq15_met(rs, dtheta, p) | ((rs < p.r0) & wins_opposite))


# -- closed-form escape probabilities ---------------------------------------------------------
# With y = 1 − rs/R (the sheep's distance to the circle, in units of R) and
# |Δθ| ~ U[0, π], the straight dash from y wins with probability
# max(0, 1 − y/m), m = π/η. Each spawn gives y a density f; these are its
# CDF F(u) = ∫₀ᵘ f and first moment K(u) = ∫₀ᵘ y·f.
_SPAWN_MOMENTS = {
    "uniform_radius": (lambda u: u, lambda u: u * u / 2.0),  # f(y) = 1
    "uniform_area": (lambda u: 2.0 * u - u * u, lambda u: u * u - 2.0 * u**3 / 3.0),  # f(y) = 2(1 − y)
}


def _moments(speed_ratio, spawn):
    if spawn not in SHEEP_SPAWNS:
        raise ValueError(f"invalid spawn={spawn!r}: must be one of {list(SHEEP_SPAWNS)}")
    eta = _speed_ratios(
        speed_ratio, 1.0, "the escape probabilities need a finite speed_ratio > 1, so that r0 < R"
    )
    return eta, PI / eta, _SPAWN_MOMENTS[spawn]


def straight_escape_probability(speed_ratio, spawn: str = "uniform_radius"):
    """The straight sheep's escape probability against the eq. 11 dog in the
    continuous-time point model, for a random start of the given spawn
    (``θs, θd`` uniform, so ``Δθ ~ U(−π, π]``): ``P(|Δθ| > η·(1 − rs/R))``
    (eq. 15 at the start). Closed form, with ``m = π/η``:

    * ``uniform_radius``: ``1 − η/(2π)`` for ``η ≤ π``, ``π/(2η)`` beyond;
    * ``uniform_area``: ``1 − η/(3π)`` for ``η ≤ π``, ``m − m²/3`` beyond.

    Element-wise over ``speed_ratio > 1``; independent of ``R`` and ``Vd``.
    """
    eta, m, (cdf, moment) = _moments(speed_ratio, spawn)
    u = np.minimum(1.0, m)
    return _result(cdf(u) - moment(u) / m)


def kinematic_escape_probability(speed_ratio, spawn: str = "uniform_radius"):
    """The kinematic sheep's escape probability against the eq. 11 dog in the
    continuous-time point model (:func:`kinematic_escapes`), for a random start
    of the given spawn. Born in Mr it is the straight sheep; born in M0 it
    escapes iff ``rs > R·(1 − π/η)``. Closed form, with ``m = π/η`` and
    ``c = 1 − 1/η`` (``1 − r0/R``):

    * ``uniform_radius``: ``min(1, m) − (η − 1)²/(2πη)`` for ``η < π + 1``;
    * ``uniform_area``: ``F(min(1, m)) − (c²/m)·(1 − 2c/3)``, ``F(u) = 2u − u²``,
      for ``η < π + 1``;
    * for ``η ≥ π + 1`` (eq. 12: no escape from M0) it equals
      :func:`straight_escape_probability`.

    Element-wise over ``speed_ratio > 1``; independent of ``R`` and ``Vd``.
    The env's kinematic sheep differs: its tangential steps spiral outwards, and
    its capture distance takes escapes won by a vanishing margin.
    """
    eta, m, (cdf, moment) = _moments(speed_ratio, spawn)
    # Like the straight sheep, except that from M0 (y > c) it never loses a race
    # it can win at |Δθ| = π: only Mr contributes the lost races.
    return _result(cdf(np.minimum(1.0, m)) - moment(np.minimum(1.0 - 1.0 / eta, m)) / m)
