"""The rules of the dog–sheep game: the one source of truth every backend runs.

Each function is element-wise and takes an array namespace ``xp`` from
:mod:`dogsheep_marl.ops`, so the PettingZoo env (Python floats), the vectorised
evaluation and oracle (NumPy) and the batched TorchRL env (torch) execute the
same lines. Equation numbers are those of Xu, Zhang, Wang & Dong (2022).

The state of a game is ``(rs, theta_s, theta_d, t, r_birth)``: the sheep's polar
coordinates, the dog's polar angle on the circle, the step count and the sheep's
starting radius. Angles are radians, counter-clockwise from +x.
"""

from __future__ import annotations

import enum
import math

from .params import GameParams

PI = math.pi
TWO_PI = 2.0 * math.pi
ESCAPE_REWARD = 10.0
CAPTURE_REWARD = -10.0
N_OBS = 7
N_STATE = 8


class Outcome(enum.IntEnum):
    """``info["outcome"]`` codes."""

    RUNNING = 0
    CAPTURED = 1
    ESCAPED = 2
    TRUNCATED = 3


class Region(enum.IntEnum):
    """``info["birth_region"]`` codes: the kinematic regions of paper §4 (Fig. 2)."""

    M0 = 0
    M1 = 1
    MR_MINUS_M1 = 2


def wrap(a, xp):
    """Map an angle to (−π, π]."""
    return a - TWO_PI * xp.ceil((a - PI) / TWO_PI)


def relative_angle(theta_s, theta_d, xp):
    """``Δθ = wrap(θs − θd)``, the signed angle from the dog to the sheep."""
    return wrap(theta_s - theta_d, xp)


def attenuated_deflection(rs, dtheta, p: GameParams, xp):
    """Eq. 19: the largest deflection of the attenuated action set,
    ``θsa = (π/2)·(1 − rs/R)·|cos(Δθ/2)|`` (a distance and an angle discount)."""
    return (PI / 2) * (1.0 - rs / p.radius) * xp.abs(xp.cos(dtheta / 2))


def sheep_deflection(action, rs, dtheta, p: GameParams, xp):
    """The deflection ``δ ∈ [−π/2, π/2]`` (from the outward radial direction,
    positive counter-clockwise) that a valid sheep action means."""
    kind = p.sheep_action
    if kind == "continuous":
        return (PI / 2) * action
    if kind == "discrete":
        return -PI / 2 + action * (PI / (p.n_deflections - 1))
    # ``rs * 0.0 +`` gives the fixed angle rs's dtype: torch.where on two
    # Python floats would round it to float32.
    half = attenuated_deflection(rs, dtheta, p, xp) if kind == "attenuated" else rs * 0.0 + p.fixed_deflection
    return xp.where(action == 1, half, -half)


def dog_arc_fraction(action, p: GameParams, xp):
    """``s ∈ [−1, 1]``: the fraction of ``Vd`` the dog runs, positive
    counter-clockwise, for a valid dog action."""
    if p.dog_action == "continuous":
        return action
    # ``action * 0.0`` keeps the action's float dtype (see sheep_deflection).
    return xp.where(action == 1, 1.0, xp.where(action == 2, -1.0, action * 0.0))


def move_sheep(rs, theta_s, delta, p: GameParams, xp):
    """Step 1: the sheep runs ``vs`` along heading ``θs + δ``. Written in polar
    form so that a radial run (``δ = 0``) keeps ``θs`` exactly."""
    x = rs + p.sheep_speed * xp.cos(delta)
    y = p.sheep_speed * xp.sin(delta)
    return xp.hypot(x, y), wrap(theta_s + xp.atan2(y, x), xp)


def move_dog(theta_d, s, p: GameParams, xp):
    """Step 2: the dog runs an arc of ``s·Vd`` along the circle."""
    return wrap(theta_d + s * (p.dog_speed / p.radius), xp)


def separation(rs, theta_s, theta_d, p: GameParams, xp):
    """``‖pd − ps‖``, the distance between the dog and the sheep."""
    return xp.hypot(
        p.radius * xp.cos(theta_d) - rs * xp.cos(theta_s),
        p.radius * xp.sin(theta_d) - rs * xp.sin(theta_s),
    )


def outcome(rs, theta_s, theta_d, t, p: GameParams, xp):
    """Step 4: the :class:`Outcome` code of a new state, tested in the order
    captured, escaped, truncated."""
    return outcome_at(separation(rs, theta_s, theta_d, p, xp), rs, t, p, xp)


def outcome_at(distance, rs, t, p: GameParams, xp):
    """:func:`outcome` from the dog–sheep ``distance`` (:func:`separation`) already known."""
    captured = distance <= p.capture_distance
    escaped = rs >= p.radius
    truncated = t >= p.max_cycles
    return xp.where(
        captured,
        int(Outcome.CAPTURED),
        xp.where(escaped, int(Outcome.ESCAPED), xp.where(truncated, int(Outcome.TRUNCATED), 0)),
    )


def timeout_reward(t, r_birth, p: GameParams, xp):
    """Eq. 20, the time-out reward after step ``t``: with
    ``x = t − (R − r_birth)/vs`` (steps beyond the quickest escape),
    ``−ρ·ln(x)/ln(η)`` if ``x > 1``, else 0."""
    x = t - (p.radius - r_birth) / p.sheep_speed
    penalty = -p.timeout_scale * xp.log(xp.clip(x, 1.0, math.inf)) / p.log_speed_ratio
    return xp.where(x > 1.0, penalty, 0.0)


def sheep_reward(code, t, r_birth, p: GameParams, xp):
    """The sheep's reward for a step that ended in ``code`` at step ``t``:
    ±10 on escape or capture, otherwise the time-out reward (if enabled).
    The dog's reward is its negative. ``p`` may be a
    :class:`~dogsheep_marl.params.GameBatch` whose games differ in the flag."""
    if isinstance(p.timeout_reward, bool):
        running = timeout_reward(t, r_birth, p, xp) if p.timeout_reward else 0.0
    else:  # a GameBatch's per-game flags
        running = xp.where(p.timeout_reward, timeout_reward(t, r_birth, p, xp), 0.0)
    return xp.where(
        code == int(Outcome.CAPTURED),
        CAPTURE_REWARD,
        xp.where(code == int(Outcome.ESCAPED), ESCAPE_REWARD, running),
    )


def step(rs, theta_s, theta_d, t, r_birth, delta, s, p: GameParams, xp):
    """One step of the game, both agents acting on the state at its start.

    Returns ``(rs', θs', θd', t', code, sheep_reward)``.
    """
    rs2, ts2 = move_sheep(rs, theta_s, delta, p, xp)
    td2 = move_dog(theta_d, s, p, xp)
    t2 = t + 1
    code = outcome(rs2, ts2, td2, t2, p, xp)
    return rs2, ts2, td2, t2, code, sheep_reward(code, t2, r_birth, p, xp)


def in_m1(rs, dtheta, p: GameParams, xp):
    """Eq. 13: ``M1 = {r0 ≤ rs < R, |Δθ| ≤ (R − rs)·Vd/(vs·R)}``, where the dog
    reaches the sheep's exit point first whatever the sheep does."""
    outer = xp.logical_and(rs >= p.r0, rs < p.radius)
    return xp.logical_and(outer, xp.abs(dtheta) <= (p.radius - rs) * p.speed_ratio / p.radius)


def region(rs, dtheta, p: GameParams, xp):
    """The :class:`Region` code of a state (paper §4, Fig. 2): M0 (``rs < r0``),
    M1 (eq. 13) or Mr∖M1; every env reports it as the birth region."""
    return xp.where(
        rs < p.r0,
        int(Region.M0),
        xp.where(in_m1(rs, dtheta, p, xp), int(Region.M1), int(Region.MR_MINUS_M1)),
    )


def start_from_uniforms(u_r, u_theta_s, u_theta_d, p: GameParams, xp):
    """The starting ``(rs, θs, θd)`` from three U[0, 1) draws, in the spec's
    order: ``rs`` by the spawn rule, then ``θs`` and ``θd`` uniform on [−π, π)."""
    scaled = u_r if p.sheep_spawn == "uniform_radius" else xp.sqrt(u_r)
    return p.radius * scaled, -PI + TWO_PI * u_theta_s, -PI + TWO_PI * u_theta_d


def observation(rs, dtheta, t, r_birth, p: GameParams, xp):
    """The 7 rotation-invariant features both agents observe:
    ``[rs/R, sin Δθ, cos Δθ, Δθ/π, t/max_cycles, r_birth/R, 1/η]``."""
    return (
        rs / p.radius,
        xp.sin(dtheta),
        xp.cos(dtheta),
        dtheta / PI,
        t / p.max_cycles,
        r_birth / p.radius,
        rs * 0.0 + 1.0 / p.speed_ratio,
    )


def global_state(rs, theta_s, theta_d, t, r_birth, p: GameParams, xp):
    """``state()``: ``[rs/R, cos θs, sin θs, cos θd, sin θd, t/max_cycles, r_birth/R, 1/η]``."""
    return (
        rs / p.radius,
        xp.cos(theta_s),
        xp.sin(theta_s),
        xp.cos(theta_d),
        xp.sin(theta_d),
        t / p.max_cycles,
        r_birth / p.radius,
        rs * 0.0 + 1.0 / p.speed_ratio,
    )


def observation_bounds(p: GameParams):
    """``(low, high)`` of the observation features: every value that can occur.
    ``rs/R`` can exceed 1 on the escaping step, by at most ``vs/R``. The constant
    ``1/η`` gets the range ``[0, max(1, 1/η)]`` rather than a single point, which
    Gymnasium's checker warns about on every ``make``."""
    low = (0.0, -1.0, -1.0, -1.0, 0.0, 0.0, 0.0)
    high = (1.0 + p.sheep_speed / p.radius, 1.0, 1.0, 1.0, 1.0, 1.0, max(1.0, 1.0 / p.speed_ratio))
    return low, high


def state_bounds(p: GameParams):
    """``(low, high)`` of :func:`global_state`, on the pattern of :func:`observation_bounds`."""
    (r_lo, *_, t_lo, b_lo, e_lo), (r_hi, *_, t_hi, b_hi, e_hi) = observation_bounds(p)
    return (r_lo, -1.0, -1.0, -1.0, -1.0, t_lo, b_lo, e_lo), (r_hi, 1.0, 1.0, 1.0, 1.0, t_hi, b_hi, e_hi)
