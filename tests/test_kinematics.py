"""Paper §4 in continuous time with point agents (spec, *Kinematic analysis*):
``r0``, evadability (eqs. 12, 14), the regions (eq. 13), eq. 15, the escape arc
(eqs. 16–18) against brute force, the kinematic sheep's turning against a
fine time-stepping of the game's own rules, and the closed-form escape
probabilities against Monte Carlo.

The brute-force checks compute races in Cartesian coordinates, independently of
the module: a sheep running straight to an exit point escapes iff its time
``d/vs`` beats the dog's ``arc·R/Vd`` along the shorter arc.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dogsheep_marl import GameParams, Region
from dogsheep_marl.analysis import kinematics as kin
from dogsheep_marl import rules as regions  # the regions are rules (eq. 13)
from dogsheep_marl.ops import NUMPY
from dogsheep_marl.policies import kinematic_deflection, scripted_dog_fraction
from dogsheep_marl.rules import move_dog, move_sheep, relative_angle, start_from_uniforms

PI = math.pi
P = GameParams()  # R = 200, Vd = 16, η = 2: vs = 8, r0 = 100


def straight_run_escapes(rs, theta_s, theta_d, exit_angle, p):
    """The race to an exit point, in Cartesian form: the sheep runs the chord,
    the dog the shorter arc (measured by atan2, not by ``wrap``)."""
    ex, ey = p.radius * np.cos(exit_angle), p.radius * np.sin(exit_angle)
    chord = np.hypot(ex - rs * np.cos(theta_s), ey - rs * np.sin(theta_s))
    dx, dy = np.cos(theta_d), np.sin(theta_d)
    arc = np.abs(np.arctan2(dx * ey - dy * ex, dx * ex + dy * ey))  # angle between dog and exit
    return chord / p.sheep_speed < arc * p.radius / p.dog_speed


def radial_race_won(rs, dtheta, p):
    """Running straight out from ``(rs, Δθ)``: the sheep's time against the dog's."""
    return (p.radius - rs) / p.sheep_speed < np.abs(dtheta) * p.radius / p.dog_speed


# -- r0, evadability, regions, eq. 15 ---------------------------------------------------------
def test_r0_is_where_the_angular_speeds_match():
    for eta in (1.5, 2.0, 4.0):
        p = P.replace(speed_ratio=eta)
        assert kin.r0(p) == pytest.approx(200.0 / eta)
        assert p.sheep_speed / kin.r0(p) == pytest.approx(p.dog_speed / p.radius)


def test_evadability_threshold_is_pi_plus_one():
    """Eq. 14 holds for η < π + 1 and eq. 12 (its negation) from π + 1 on."""
    threshold = PI + 1.0
    assert kin.is_evadable(threshold - 1e-9) is True
    assert kin.is_evadable(threshold) is False
    assert kin.is_evadable(threshold + 1e-9) is False
    etas = np.array([0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 4.2, 5.0, 10.0])
    direct = [(p.radius - p.r0) / p.sheep_speed < PI * p.radius / p.dog_speed
              for p in (P.replace(speed_ratio=float(e), timeout_reward=False) for e in etas)]
    np.testing.assert_array_equal(kin.is_evadable(etas), direct)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, [2.0, 0.0]])
def test_is_evadable_refuses_bad_speed_ratio(bad):
    with pytest.raises(ValueError, match="speed_ratio"):
        kin.is_evadable(bad)


def test_region_is_the_one_of_regions_module():
    assert kin.region is regions.region and kin.in_m1 is regions.in_m1


@pytest.mark.parametrize(
    "rs, dtheta, expected",
    [
        (0.0, 0.0, Region.M0),
        (99.9, PI, Region.M0),
        (100.0, 0.0, Region.M1),  # r0 belongs to the ring
        (100.0, 1.0, Region.M1),  # the bound (R − rs)·η/R = 1.0 belongs to M1
        (100.0, -1.0 - 1e-9, Region.MR_MINUS_M1),
        (150.0, 0.4, Region.M1),
        (150.0, 0.6, Region.MR_MINUS_M1),
        (199.0, -0.02, Region.MR_MINUS_M1),
    ],
)
def test_region_examples(rs, dtheta, expected):
    assert int(kin.region(np.float64(rs), np.float64(dtheta), P, NUMPY)) == expected


def test_eq15_examples():
    # (R − rs)/vs against |Δθ|·R/Vd = 12.5·|Δθ|: at rs = 150, 6.25 steps, so |Δθ| > 0.5.
    assert not kin.eq15_met(150.0, 0.5, P)  # a tie is not an escape
    assert kin.eq15_met(150.0, -0.5 - 1e-9, P)
    assert not kin.eq15_met(0.0, 2.0, P)  # 25 steps against 25 steps
    assert kin.eq15_met(0.0, 2.0 + 1e-9, P)


def test_eq15_is_the_complement_of_m1_in_the_ring():
    rng = np.random.default_rng(1)
    rs = rng.uniform(P.r0, P.radius, 2000)
    dtheta = rng.uniform(-PI, PI, 2000)
    np.testing.assert_array_equal(kin.eq15_met(rs, dtheta, P), ~kin.in_m1(rs, dtheta, P, NUMPY))


# -- eqs. 16–18: the escape arc -----------------------------------------------------------
def random_states_with_eq15(p, n, rng):
    """Random ``(rs, θs, θd)`` from which the radial dash wins, in M0 and Mr∖M1."""
    rs = rng.uniform(0.0, p.radius, 40 * n)
    theta_s = rng.uniform(-PI, PI, rs.size)
    theta_d = rng.uniform(-PI, PI, rs.size)
    keep = radial_race_won(rs, relative_angle(theta_s, theta_d, NUMPY), p)
    return rs[keep][:n], theta_s[keep][:n], theta_d[keep][:n]


@pytest.mark.parametrize("eta", [1.1, 1.5, 2.0, 3.0, 4.5])
def test_escape_arc_against_brute_force(eta):
    """Aiming 1e-7 rad inside either end escapes, 1e-7 rad outside does not, and
    the arc is exactly the run of winning exit points around ``θs`` on a grid of
    20,000 exit points around the circle."""
    p = P.replace(speed_ratio=eta)
    rng = np.random.default_rng(int(eta * 10))
    rs, theta_s, theta_d = random_states_with_eq15(p, 30, rng)
    dtheta = relative_angle(theta_s, theta_d, NUMPY)
    assert np.any(rs >= p.r0)
    lo, hi = kin.escape_arc(rs, dtheta, p)
    assert np.all((lo < 0) & (hi > 0) & (hi - lo < 2 * PI))
    eps = 1e-7
    assert np.all(straight_run_escapes(rs, theta_s, theta_d, theta_s + lo + eps, p))
    assert np.all(straight_run_escapes(rs, theta_s, theta_d, theta_s + hi - eps, p))
    assert not np.any(straight_run_escapes(rs, theta_s, theta_d, theta_s + lo - eps, p))
    assert not np.any(straight_run_escapes(rs, theta_s, theta_d, theta_s + hi + eps, p))
    for i in range(rs.size):
        # Offsets from θs covering the circle once, from just past the dog, and 0.
        start = -dtheta[i] if dtheta[i] > 0 else -dtheta[i] - 2 * PI
        grid = np.sort(np.append(start + np.linspace(0.0, 2 * PI, 20000, endpoint=False)[1:], 0.0))
        wins = straight_run_escapes(rs[i], theta_s[i], theta_d[i], theta_s[i] + grid, p)
        zero = np.searchsorted(grid, 0.0)
        losses = np.flatnonzero(~wins)
        last_loss_before = losses[losses < zero].max()
        first_loss_after = losses[losses > zero].min()
        assert grid[last_loss_before] < lo[i] < grid[last_loss_before + 1]
        assert grid[first_loss_after - 1] < hi[i] < grid[first_loss_after]


def test_escape_arc_is_the_component_around_the_radial_exit():
    """Near the circle at η = 1.5, exit points around the dog's antipode win too,
    in a second arc; the escape arc is the one around ``θs``."""
    p = P.replace(speed_ratio=1.5)
    rs, dtheta = 0.99 * p.radius, 0.5
    lo, hi = kin.escape_arc(rs, dtheta, p)
    grid = np.linspace(hi + 1e-6, 2 * PI - dtheta - 1e-6, 20000)
    wins = straight_run_escapes(rs, dtheta, 0.0, dtheta + grid, p)
    assert not wins[0] and wins.any()  # a second arc beyond the first loss
    assert hi < PI - dtheta  # which ends before the dog's antipode


def test_escape_arc_mirrors_with_dtheta_and_takes_scalars():
    lo, hi = kin.escape_arc(150.0, 1.2, P)
    assert isinstance(lo, float) and isinstance(hi, float)
    mlo, mhi = kin.escape_arc(150.0, -1.2, P)
    assert (mlo, mhi) == pytest.approx((-hi, -lo), abs=1e-12)
    # Δθ = π: the dog is opposite, the arc symmetric.
    lo, hi = kin.escape_arc(150.0, PI, P)
    assert lo == pytest.approx(-hi, abs=1e-12)


@pytest.mark.parametrize("rs, dtheta", [(150.0, 0.3), (100.0, 0.0), (0.0, 1.0), (50.0, -1.5), (199.0, 0.0)])
def test_escape_arc_is_nan_when_the_radial_dash_loses(rs, dtheta):
    """M1 and M0 before eq. 15 holds: no arc around ``θs``."""
    assert not kin.eq15_met(rs, dtheta, P)
    lo, hi = kin.escape_arc(rs, dtheta, P)
    assert math.isnan(lo) and math.isnan(hi)


@pytest.mark.parametrize(
    "rs, dtheta, name",
    [(200.0, 1.0, "rs"), (-1.0, 1.0, "rs"), (math.nan, 1.0, "rs"), (50.0, math.inf, "dtheta")],
)
def test_state_validation(rs, dtheta, name):
    for f in (kin.escape_arc, kin.kinematic_turn_time, kin.kinematic_escapes):
        with pytest.raises(ValueError, match=name):
            f(rs, dtheta, P)


# -- the kinematic sheep's turn in M0 ----------------------------------------------------------
def fine_params(eta, step):
    """The game at ``R = 1`` with steps of ``vs = step`` and no capture distance."""
    return GameParams(radius=1.0, dog_speed=eta * step, speed_ratio=eta, dog_size=0.0,
                      sheep_size=0.0, timeout_reward=False, sheep_action="continuous")


def run_kinematic_sheep_in_fine_steps(rs0, dtheta0, p, n_steps):
    """The game's own rules (``move_sheep``, ``move_dog``, the kinematic sheep's
    and eq. 11 dog's decision rules) in small steps: the point model in small
    time steps. Returns the step at which each sheep first stops turning (−1 if
    never), its ``(rs, Δθ)`` then, and its final ``(rs, Δθ)``."""
    rs, theta_s, theta_d = rs0.copy(), dtheta0.copy(), np.zeros_like(rs0)
    switch = np.full(rs0.shape, -1)
    rs_switch, dtheta_switch = np.full(rs0.shape, math.nan), np.full(rs0.shape, math.nan)
    for n in range(n_steps):
        dtheta = relative_angle(theta_s, theta_d, NUMPY)
        delta = kinematic_deflection(rs, dtheta, p, NUMPY)
        new = (delta == 0.0) & (switch < 0)
        switch[new], rs_switch[new], dtheta_switch[new] = n, rs[new], dtheta[new]
        s = scripted_dog_fraction(dtheta, p, NUMPY)
        rs, theta_s = move_sheep(rs, theta_s, delta, p, NUMPY)
        theta_d = move_dog(theta_d, s, p, NUMPY)
    return switch, rs_switch, dtheta_switch, rs, relative_angle(theta_s, theta_d, NUMPY)


@pytest.mark.parametrize(
    "eta, rs_range, turns_out",
    [
        (2.0, (0.05, 0.30), True),  # r0 = 0.5: every M0 start meets eq. 15
        (3.5, (0.12, 0.20), True),  # π < η < π + 1: outside R·(1 − π/η) ≈ 0.102 it does...
        (3.5, (0.02, 0.08), False),  # ...inside it never does
        (4.5, (0.02, 0.15), False),  # η > π + 1 (eq. 12): never, anywhere in M0
    ],
)
def test_kinematic_turn_matches_fine_time_steps(eta, rs_range, turns_out):
    """In small steps the kinematic sheep's radius grows by ``step²`` a step
    (``rs² = rs0² + n·step²``), which vanishes per unit time as the steps
    shrink: it turns at its radius, meeting eq. 15 at the predicted time and
    then winning the dash by less than a step, or never, circling opposite the
    dog (``|Δθ| → π``)."""
    step = 2e-4
    p = fine_params(eta, step)
    rng = np.random.default_rng(7)
    rs0 = rng.uniform(*rs_range, 12)
    dtheta0 = rng.uniform(-PI, PI, 12)
    predicted = np.asarray(kin.kinematic_turn_time(rs0, dtheta0, p))
    assert np.all(np.isfinite(predicted) == turns_out)
    slowest = (1.0 / rs_range[1] - eta) * step  # the slowest turning rate d|Δθ|/dt
    n_steps = int(1.1 * predicted.max()) + 10 if turns_out else int(1.1 * PI / slowest)
    switch, rs_switch, dtheta_switch, rs_end, dtheta_end = run_kinematic_sheep_in_fine_steps(
        rs0, dtheta0, p, n_steps
    )
    if not turns_out:
        assert np.all(switch == -1)
        np.testing.assert_allclose(rs_end**2 - rs0**2, n_steps * step**2, rtol=1e-6)
        assert np.all(np.abs(dtheta_end) >= PI - step / rs0)  # within one sheep step of π
        return
    assert np.all(switch >= 0)
    np.testing.assert_allclose(rs_switch**2 - rs0**2, switch * step**2, rtol=1e-6)
    # Bounds from the drift: the turning rate ω(rs) = step·(1/rs − η) lies between
    # ω at rs0 and at the radius of the switch; the eq. 15 threshold moves by η·drift.
    w0, w1 = step * (1 / rs0 - eta), step * (1 / rs_switch - eta)
    tolerance = eta * (rs_switch - rs0) / w1 + predicted * (w0 / w1 - 1.0) + 2.0
    assert np.all(np.abs(switch - predicted) <= tolerance)
    assert np.all(tolerance <= 0.02 * predicted + 2.0)  # tight enough to mean something
    # The dash then wins by a margin (in steps) below one step's gain of the
    # turn, ω/(η·step): a margin of vanishing time as the steps shrink.
    turned = switch > 0
    margin = np.abs(dtheta_switch) / p.dog_speed - (1.0 - rs_switch) / p.sheep_speed
    assert np.all(margin[turned] > 0)
    assert np.all(margin[turned] <= 1.01 * w0[turned] / (eta * step))


def test_kinematic_turn_time_cases():
    p = P.replace(speed_ratio=3.5)  # r0 ≈ 57.1, R·(1 − π/η) ≈ 20.5
    assert kin.kinematic_turn_time(100.0, 0.1, p) == 0.0  # Mr: straight at once (M1: caught)
    assert kin.kinematic_turn_time(50.0, 3.0, p) == 0.0  # eq. 15 already holds
    assert kin.kinematic_turn_time(10.0, 1.0, p) == math.inf  # θ* = 3.325 > π
    # θ* = 3.5·(1 − 0.15) = 2.975, rate = vs/rs − Vd/R = 16/3.5/30 − 0.08
    assert kin.kinematic_turn_time(30.0, -1.0, p) == pytest.approx((2.975 - 1.0) / (16 / 3.5 / 30 - 0.08))
    assert kin.kinematic_turn_time(0.0, 0.0, P) == 0.0  # infinitely fast turning at the centre


# -- closed-form escape probabilities ---------------------------------------------------------
ETAS = [1.2, 2.0, 3.0, PI, 3.6, PI + 1.0, 4.5, 6.0, 10.0]


@pytest.mark.parametrize("spawn", ["uniform_radius", "uniform_area"])
@pytest.mark.parametrize("eta", ETAS)
def test_escape_probabilities_against_monte_carlo(eta, spawn):
    """40,000 starts drawn by the game's spawn rule; each outcome decided by the
    races above. Tolerance: 4 binomial standard errors."""
    p = P.replace(speed_ratio=eta, sheep_spawn=spawn)
    rng = np.random.default_rng(12345)
    n = 40_000
    rs, theta_s, theta_d = start_from_uniforms(rng.random(n), rng.random(n), rng.random(n), p, NUMPY)
    dtheta = relative_angle(theta_s, theta_d, NUMPY)
    straight = radial_race_won(rs, dtheta, p)
    # The kinematic sheep: in Mr, straight; in M0, it turns at its radius up to
    # |Δθ| = π, so it escapes iff the dash from there wins.
    kinematic = np.where(rs < p.r0, radial_race_won(rs, PI, p), straight)
    np.testing.assert_array_equal(kin.kinematic_escapes(rs, dtheta, p), kinematic)
    for closed, outcomes in ((kin.straight_escape_probability(eta, spawn), straight),
                             (kin.kinematic_escape_probability(eta, spawn), kinematic)):
        se = math.sqrt(closed * (1.0 - closed) / n)
        assert abs(outcomes.mean() - closed) <= 4.0 * se + 1e-12


@pytest.mark.parametrize("spawn", ["uniform_radius", "uniform_area"])
def test_escape_probability_shapes(spawn):
    etas = np.linspace(1.01, 12.0, 400)
    straight = kin.straight_escape_probability(etas, spawn)
    kinematic = kin.kinematic_escape_probability(etas, spawn)
    assert np.all(np.diff(straight) < 0) and np.all(np.diff(kinematic) < 0)
    assert np.all(kinematic >= straight)
    beyond = etas >= PI + 1.0
    np.testing.assert_array_equal(kinematic[beyond], straight[beyond])  # eq. 12: M0 lost
    for f in (kin.straight_escape_probability, kin.kinematic_escape_probability):
        for knot in (PI, PI + 1.0):  # the pieces join
            assert f(knot - 1e-9, spawn) == pytest.approx(f(knot + 1e-9, spawn), abs=1e-8)
    assert kin.kinematic_escape_probability(1.0 + 1e-12, spawn) == pytest.approx(1.0)
    assert kin.straight_escape_probability(np.ones((2, 3)) * 2.0, spawn).shape == (2, 3)
    assert isinstance(kin.straight_escape_probability(2.0, spawn), float)


def test_escape_probability_values():
    assert kin.straight_escape_probability(2.0) == pytest.approx(1.0 - 1.0 / PI)
    assert kin.straight_escape_probability(5.0) == pytest.approx(PI / 10.0)
    assert kin.kinematic_escape_probability(2.0) == pytest.approx(1.0 - 1.0 / (4.0 * PI))
    assert kin.straight_escape_probability(2.0, "uniform_area") == pytest.approx(1.0 - 2.0 / (3.0 * PI))


@pytest.mark.parametrize("bad", [1.0, 0.5, -2.0, math.nan, math.inf, [2.0, 1.0]])
def test_escape_probabilities_refuse_speed_ratio_at_most_one(bad):
    for f in (kin.straight_escape_probability, kin.kinematic_escape_probability):
        with pytest.raises(ValueError, match="speed_ratio"):
            f(bad)


def test_escape_probabilities_refuse_unknown_spawn():
    for f in (kin.straight_escape_probability, kin.kinematic_escape_probability):
        with pytest.raises(ValueError, match="spawn"):
            f(2.0, "disc")
