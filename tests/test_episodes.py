"""Episodes worked out by hand from chosen starts (spec, *One step*, *Rewards*,
*Start of an episode*, *Named policies*).

Unless a test says otherwise the parameters are the defaults: ``R = 200``,
``Vd = 16``, ``η = 2`` so ``vs = 8``, ``c = 20``, ``max_cycles = 500``, and the
dog's full-speed step turns it by ``Vd/R = 0.08`` rad.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.utils import seeding

from dogsheep_marl import Outcome, Region, dogsheep_v0
from dogsheep_marl.ops import SCALAR
from dogsheep_marl.policies import ScriptedDog, scripted_dog_fraction
from dogsheep_marl.rules import relative_angle

DOG, SHEEP = "dog_0", "sheep_0"
STRAIGHT = 0.0  # continuous sheep action: δ = 0
STAY = 0.0  # continuous dog action: s = 0


def start(rs, theta_s, theta_d):
    return {"sheep_r": rs, "sheep_theta": theta_s, "dog_theta": theta_d}


def game(**params):
    return dogsheep_v0.parallel_env(**{"sheep_action": "continuous", **params})


def dtheta(env):
    return relative_angle(env.theta_s, env.theta_d, SCALAR)


def run(env, sheep, dog, limit=1000):
    """Steps the env with fixed actions until it ends; returns the list of
    ``(rewards, terminations, truncations, infos)`` per step."""
    steps = []
    while env.agents and len(steps) < limit:
        _, rewards, terms, truncs, infos = env.step({DOG: dog, SHEEP: sheep})
        steps.append((rewards, terms, truncs, infos))
    return steps


# -- escape and capture of the straight sheep -------------------------------------------------
@pytest.mark.parametrize("r_birth, escape_step, r_out", [(100.0, 13, 204.0), (104.0, 12, 200.0)])
def test_straight_sheep_escape_step(r_birth, escape_step, r_out):
    """From ``rs = 100`` the sheep needs ``(200 − 100)/8 = 12.5`` steps: it is at
    196 after 12 and at 204 ≥ R after 13. From 104 it lands on the rim exactly,
    ``rs = 200 = R``, after 12, which is an escape (``≥ R``). The dog, opposite
    and standing still, is never near. The time-out term stays 0 because
    ``x = t − (200 − r_birth)/8 ≤ 1`` until the escape."""
    env = game()
    env.reset(options=start(r_birth, 0.0, math.pi))
    steps = run(env, STRAIGHT, STAY)
    assert len(steps) == escape_step
    for t, (rewards, terms, truncs, infos) in enumerate(steps[:-1], start=1):
        assert rewards == {DOG: 0.0, SHEEP: 0.0}
        assert not terms[SHEEP] and not truncs[SHEEP]
        assert infos[SHEEP]["outcome"] == Outcome.RUNNING and infos[SHEEP]["t"] == t
    rewards, terms, truncs, infos = steps[-1]
    assert rewards == {DOG: -10.0, SHEEP: 10.0}
    assert terms == {DOG: True, SHEEP: True} and truncs == {DOG: False, SHEEP: False}
    assert infos[DOG]["outcome"] == infos[SHEEP]["outcome"] == Outcome.ESCAPED
    assert env.rs == r_out and env.theta_s == 0.0
    assert env.agents == []


def test_straight_sheep_caught_at_capture_distance_exactly():
    """Dog and sheep on the same ray, the dog standing still: the separation is
    ``200 − (100 + 8n)``, 28 after 9 steps and exactly ``c = 20`` after 10, which
    is a capture (``≤ c``), before the sheep ever reaches the rim."""
    env = game()
    env.reset(options=start(100.0, 0.0, 0.0))
    steps = run(env, STRAIGHT, STAY)
    assert len(steps) == 10
    assert all(s[3][SHEEP]["outcome"] == Outcome.RUNNING for s in steps[:-1])
    rewards, terms, truncs, infos = steps[-1]
    assert env.rs == 180.0
    assert rewards == {DOG: 10.0, SHEEP: -10.0}
    assert terms == {DOG: True, SHEEP: True} and not any(truncs.values())
    assert infos[SHEEP]["outcome"] == Outcome.CAPTURED


def test_capture_beats_escape_and_no_outcome_at_the_start():
    """Born 4 from the dog (within ``c = 20``): the start itself is no capture.
    One straight step takes the sheep to 204 ≥ R, but 4 from the dog: capture
    is tested first, so it is caught."""
    env = game()
    _, infos = env.reset(options=start(196.0, 0.0, 0.0))
    assert infos[SHEEP]["outcome"] == Outcome.RUNNING and env.agents == [DOG, SHEEP]
    rewards, terms, truncs, infos = run(env, STRAIGHT, STAY)[0]
    assert env.rs == 204.0
    assert infos[SHEEP]["outcome"] == Outcome.CAPTURED and rewards[SHEEP] == -10.0 and terms[SHEEP]


def test_scripted_dog_catches_straight_sheep_at_step_6():
    """Sheep at ``(150, 0.5)`` running straight out, scripted dog from angle 0.
    After ``n ≤ 6`` steps the dog is at ``0.08n`` and the sheep at ``150 + 8n``;
    by the law of cosines the separation is 38.7 (n = 4), 21.9 (n = 5), 4.45
    (n = 6): caught at step 6, at ``rs = 198``, a step before it would be out."""
    env = game()
    env.reset(options=start(150.0, 0.5, 0.0))
    separations = []
    while env.agents:
        s = scripted_dog_fraction(dtheta(env), env.params, SCALAR)
        assert s == 1.0  # 0.5 rad is more than six full steps away
        _, rewards, *_, infos = env.step({DOG: s, SHEEP: STRAIGHT})
        n = env.t
        separations.append(math.sqrt(200**2 + (150 + 8 * n) ** 2 - 2 * 200 * (150 + 8 * n) * math.cos(0.5 - 0.08 * n)))
    assert env.t == 6 and env.rs == 198.0
    assert infos[SHEEP]["outcome"] == Outcome.CAPTURED and rewards[SHEEP] == -10.0
    assert separations[-2] > 20 >= separations[-1]
    assert separations[3:] == pytest.approx([38.732, 21.902, 4.454], abs=1e-3)


# -- the scripted dog ------------------------------------------------------------------------
def test_scripted_dog_stops_on_the_sheeps_radius():
    """Δθ = 0.5 = 6·0.08 + 0.02: six full steps, then ``s = R·0.02/Vd = 0.25``,
    ending on the sheep's radius, and then it stays: never past it."""
    env = game()
    env.reset(options=start(10.0, 0.5, 0.0))
    fractions, angles = [], []
    for _ in range(12):
        s = scripted_dog_fraction(dtheta(env), env.params, SCALAR)
        env.step({DOG: s, SHEEP: STRAIGHT})
        fractions.append(s)
        angles.append(dtheta(env))
    assert fractions[:6] == [1.0] * 6
    assert fractions[6] == pytest.approx(0.25, abs=1e-12)
    assert fractions[7:] == pytest.approx([0.0] * 5, abs=1e-12)
    assert angles[:6] == pytest.approx([0.42, 0.34, 0.26, 0.18, 0.10, 0.02], abs=1e-12)
    assert all(abs(a) <= 1e-12 for a in angles[6:])
    assert all(a >= -1e-15 for a in angles)


def test_scripted_dog_policy_stops_on_the_radius_from_observations():
    """The same chase through :class:`ScriptedDog`, which reads Δθ from the
    float32 observation: it stops on the radius to float32 precision."""
    env = game()
    obs, _ = env.reset(options=start(10.0, 0.5, 0.0))
    dog = ScriptedDog(env.params)
    angles = []
    for _ in range(12):
        action = dog(obs[DOG][None])[0]
        obs, *_ = env.step({DOG: action, SHEEP: STRAIGHT})
        angles.append(dtheta(env))
    assert angles[5] == pytest.approx(0.02, abs=1e-6)
    assert all(abs(a) <= 1e-6 for a in angles[6:])


def test_discrete_scripted_dog_stays_within_half_a_step():
    """The discrete dog moves 0.08 or not at all: from Δθ = 0.5 it moves six
    times (action 1) to Δθ = 0.02 ≤ Vd/(2R) = 0.04, then stays (action 0)."""
    env = game(dog_action="discrete")
    obs, _ = env.reset(options=start(10.0, 0.5, 0.0))
    dog = ScriptedDog(env.params)
    actions = []
    for _ in range(10):
        action = int(dog(obs[DOG][None])[0])
        obs, *_ = env.step({DOG: action, SHEEP: STRAIGHT})
        actions.append(action)
    assert actions == [1] * 6 + [0] * 4
    assert dtheta(env) == pytest.approx(0.02, abs=1e-12)


@pytest.mark.parametrize("theta_s, theta_d", [(math.pi, 0.0), (0.0, math.pi)], ids=["pi", "minus_pi"])
@pytest.mark.parametrize("dog_action, expected", [("continuous", 1.0), ("discrete", 1)])
def test_tie_at_pi_goes_counter_clockwise(theta_s, theta_d, dog_action, expected):
    """Sheep diametrically opposite: both arcs are equally short. ``Δθ`` lies in
    (−π, π], so ``θs − θd = ±π`` both give ``Δθ = π``, and the dog goes +1
    (counter-clockwise): θd increases by ``Vd/R``."""
    env = game(dog_action=dog_action)
    obs, _ = env.reset(options=start(10.0, theta_s, theta_d))
    assert dtheta(env) == math.pi
    action = ScriptedDog(env.params)(obs[DOG][None])[0]
    assert action == expected
    env.step({DOG: action, SHEEP: STRAIGHT})
    assert env.theta_d == pytest.approx(theta_d + 0.08 if theta_d == 0.0 else -math.pi + 0.08, abs=1e-12)


# -- rewards ---------------------------------------------------------------------------------
# Sheep born at 104 with vs = 8: the quickest escape takes (200 − 104)/8 = 12
# steps, so x = t − 12. Running tangentially (δ = +π/2) it stays inside
# (rs² = 104² + 64t) and away from the dog standing opposite.
TIMEOUT_START = start(104.0, 0.0, math.pi)
TANGENTIAL = 1.0


def timeout_rewards(**params):
    env = game(max_cycles=20, **params)
    env.reset(options=TIMEOUT_START)
    steps = run(env, TANGENTIAL, STAY)
    assert len(steps) == 20
    assert steps[-1][2] == {DOG: True, SHEEP: True} and not any(steps[-1][1].values())
    assert steps[-1][3][SHEEP]["outcome"] == Outcome.TRUNCATED
    for rewards, *_ in steps:
        assert rewards[DOG] == -rewards[SHEEP]
    return [rewards[SHEEP] for rewards, *_ in steps]


def test_timeout_reward_eq20_values():
    """Eq. 20 with ρ = 1/15, η = 2: ``x = t − 12``; 0 while ``x ≤ 1`` (t ≤ 13),
    then ``−(1/15)·log2(x)``: −1/15 at t = 14 (x = 2), −2/15 at t = 16 (x = 4),
    −3/15 at t = 20 (x = 8), the truncating step, which is paid too."""
    rewards = timeout_rewards()
    assert rewards[:13] == [0.0] * 13
    assert rewards[14 - 1] == pytest.approx(-1 / 15, rel=1e-12)
    assert rewards[15 - 1] == pytest.approx(-math.log2(3) / 15, rel=1e-12)
    assert rewards[16 - 1] == pytest.approx(-2 / 15, rel=1e-12)
    assert rewards[20 - 1] == pytest.approx(-3 / 15, rel=1e-12)
    assert all(a > b for a, b in zip(rewards[12:], rewards[13:]))


def test_timeout_reward_scale_and_base():
    """ρ = 0.5 and η = 4 (vs = 4): the quickest escape takes 96/4 = 24 steps, so at
    t = 20 ``x < 1`` and every reward is 0; with η = 2 and ρ = 0.5,
    t = 16 gives ``−0.5·log2(4) = −1``."""
    assert timeout_rewards(speed_ratio=4.0, timeout_scale=0.5) == [0.0] * 20
    assert timeout_rewards(timeout_scale=0.5)[16 - 1] == pytest.approx(-1.0, rel=1e-12)


def test_no_timeout_reward_when_off():
    assert timeout_rewards(timeout_reward=False) == [0.0] * 20


# -- seeding ---------------------------------------------------------------------------------
def play_seeded(seed, sheep_actions, dog_actions, **params):
    """The whole record of a seeded episode: observations, rewards, flags,
    infos and the float64 state after every step."""
    env = dogsheep_v0.parallel_env(**params)
    obs, infos = env.reset(seed=seed)
    record = [(obs[DOG].tobytes(), obs[SHEEP].tobytes(), infos, env.rs, env.theta_s, env.theta_d)]
    for a, s in zip(sheep_actions, dog_actions):
        if not env.agents:
            break
        obs, rewards, terms, truncs, infos = env.step({DOG: s, SHEEP: a})
        record.append((obs[DOG].tobytes(), obs[SHEEP].tobytes(), rewards, terms, truncs, infos,
                       env.rs, env.theta_s, env.theta_d, env.state().tobytes()))
    return record


@pytest.mark.parametrize("sheep_spawn", ["uniform_radius", "uniform_area"])
def test_same_seed_same_actions_same_episode(sheep_spawn):
    rng = np.random.default_rng(7)
    sheep_actions = rng.uniform(-1, 1, size=(200, 1)).astype(np.float32)
    dog_actions = rng.uniform(-1, 1, size=(200, 1)).astype(np.float32)
    params = {"sheep_action": "continuous", "sheep_spawn": sheep_spawn}
    first = play_seeded(123, sheep_actions, dog_actions, **params)
    assert len(first) > 2
    assert first == play_seeded(123, sheep_actions, dog_actions, **params)
    assert first[0] != play_seeded(124, sheep_actions, dog_actions, **params)[0]


@pytest.mark.parametrize("sheep_spawn", ["uniform_radius", "uniform_area"])
def test_start_draws_rs_theta_s_theta_d_in_order_and_continue(sheep_spawn):
    """``np_random(seed)`` gives ``rs``, ``θs``, ``θd`` in that order; a reset
    without a seed continues the same generator."""
    env = dogsheep_v0.parallel_env(sheep_spawn=sheep_spawn)
    rng, _ = seeding.np_random(2024)
    for seed in (2024, None, None):
        env.reset(seed=seed)
        u_r, u_s, u_d = rng.random(), rng.random(), rng.random()
        rs = 200.0 * (u_r if sheep_spawn == "uniform_radius" else math.sqrt(u_r))
        assert (env.rs, env.theta_s, env.theta_d) == (rs, -math.pi + 2 * math.pi * u_s, -math.pi + 2 * math.pi * u_d)
        assert env.r_birth == env.rs and env.t == 0


def test_reset_with_seed_restarts_the_generator():
    env = dogsheep_v0.parallel_env()
    env.reset(seed=5)
    first = (env.rs, env.theta_s, env.theta_d)
    env.reset()
    assert (env.rs, env.theta_s, env.theta_d) != first
    env.reset(seed=5)
    assert (env.rs, env.theta_s, env.theta_d) == first


# -- observations, state and info ------------------------------------------------------------
def test_info_fields_are_ints():
    env = game()
    _, infos = env.reset(options=start(100.0, 0.0, math.pi))
    records = [infos]
    while env.agents:
        records.append(env.step({DOG: STAY, SHEEP: STRAIGHT})[4])
    for infos in records:
        for agent in (DOG, SHEEP):
            assert set(infos[agent]) >= {"outcome", "t", "birth_region"}
            assert all(type(v) is int for v in infos[agent].values())
    # rs = 100 = r0 with |Δθ| = π > (R − rs)·η/R = 1: outside M1 (eq. 13).
    assert records[0][SHEEP] == {"outcome": 0, "t": 0, "birth_region": int(Region.MR_MINUS_M1)}
    assert records[-1][SHEEP]["outcome"] == Outcome.ESCAPED and records[-1][SHEEP]["t"] == 13


@pytest.mark.parametrize(
    "rs, dtheta_, region",
    [(50.0, 3.0, Region.M0), (150.0, 0.4, Region.M1), (150.0, 0.6, Region.MR_MINUS_M1)],
)
def test_birth_region_in_info(rs, dtheta_, region):
    """``r0 = R/η = 100``; M1 at ``rs = 150`` is ``|Δθ| ≤ (200 − 150)·2/200 = 0.5`` (eq. 13)."""
    env = game()
    _, infos = env.reset(options=start(rs, 1.0 + dtheta_, 1.0))
    assert infos[DOG]["birth_region"] == infos[SHEEP]["birth_region"] == region
    _, _, _, _, infos = env.step({DOG: STAY, SHEEP: STRAIGHT})
    assert infos[SHEEP]["birth_region"] == region


def test_observation_and_state_values():
    """After 3 straight steps from ``(rs, θs, θd) = (60, 2.5, −2.0)``, the dog
    standing still, with ``η = 4`` (``vs = 4``): ``rs = 72``,
    ``Δθ = wrap(4.5) = 4.5 − 2π``."""
    env = game(max_cycles=30, speed_ratio=4.0)  # vs = 4
    env.reset(options=start(60.0, 2.5, -2.0))
    for _ in range(3):
        obs, *_ = env.step({DOG: STAY, SHEEP: STRAIGHT})
    d = 4.5 - 2 * math.pi
    expected_obs = np.array([72 / 200, math.sin(d), math.cos(d), d / math.pi, 3 / 30, 60 / 200, 1 / 4], np.float32)
    expected_state = np.array(
        [72 / 200, math.cos(2.5), math.sin(2.5), math.cos(-2.0), math.sin(-2.0), 3 / 30, 60 / 200, 1 / 4], np.float32
    )
    np.testing.assert_allclose(obs[DOG], expected_obs, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(obs[DOG], obs[SHEEP])
    np.testing.assert_allclose(env.state(), expected_state, rtol=1e-6, atol=1e-7)
    assert obs[DOG].dtype == env.state().dtype == np.float32
    assert env.state_space.contains(env.state())


# -- sheep moves -----------------------------------------------------------------------------
@pytest.mark.parametrize("dtheta_", [1.0, -1.0, 2.5, math.pi])
@pytest.mark.parametrize("action, sign", [(1, +1.0), (0, -1.0)])
def test_attenuated_deflection_eq19(dtheta_, action, sign):
    """Eq. 19 at ``rs = 100 = R/2``: ``θsa = (π/2)·(1/2)·|cos(Δθ/2)|``; the sheep
    moves ``vs = 8`` along ``θs ± θsa`` in Cartesian terms (at Δθ = π the
    angle discount is 0 and both actions run straight out)."""
    theta_s = 0.3
    env = dogsheep_v0.parallel_env(sheep_action="attenuated")
    env.reset(options=start(100.0, theta_s, theta_s - dtheta_))
    env.step({DOG: STAY, SHEEP: action})
    heading = theta_s + sign * (math.pi / 2) * 0.5 * abs(math.cos(dtheta_ / 2))
    x = 100 * math.cos(theta_s) + 8 * math.cos(heading)
    y = 100 * math.sin(theta_s) + 8 * math.sin(heading)
    assert env.rs * math.cos(env.theta_s) == pytest.approx(x, abs=1e-9)
    assert env.rs * math.sin(env.theta_s) == pytest.approx(y, abs=1e-9)


@pytest.mark.parametrize(
    "params, action, delta",
    [
        ({"sheep_action": "fixed"}, 1, math.pi / 4),
        ({"sheep_action": "fixed", "fixed_deflection": 0.3}, 0, -0.3),
        ({"sheep_action": "discrete", "n_deflections": 5}, 3, math.pi / 4),
        ({"sheep_action": "discrete"}, 0, -math.pi / 2),
        ({"sheep_action": "continuous"}, np.array([-0.5], np.float32), -math.pi / 4),
    ],
)
def test_deflection_of_each_action_set(params, action, delta):
    env = dogsheep_v0.parallel_env(**params)
    env.reset(options=start(50.0, -1.0, 2.0))
    env.step({DOG: 0.0 if env.params.dog_action == "continuous" else 0, SHEEP: action})
    x = 50 * math.cos(-1.0) + 8 * math.cos(-1.0 + delta)
    y = 50 * math.sin(-1.0) + 8 * math.sin(-1.0 + delta)
    assert env.rs * math.cos(env.theta_s) == pytest.approx(x, abs=1e-9)
    assert env.rs * math.sin(env.theta_s) == pytest.approx(y, abs=1e-9)


def test_sheep_at_centre_keeps_its_angle():
    """At ``rs = 0`` the outward direction is the sheep's polar angle from
    birth: ``δ = 0`` runs out along it exactly, ``δ`` turns the heading to ``θs + δ``."""
    env = game()
    env.reset(options=start(0.0, 1.234, -2.0))
    env.step({DOG: STAY, SHEEP: STRAIGHT})
    assert (env.rs, env.theta_s) == (8.0, 1.234)
    env.reset(options=start(0.0, 1.234, -2.0))
    env.step({DOG: STAY, SHEEP: 0.5})
    assert env.rs == pytest.approx(8.0, abs=1e-12)
    assert env.theta_s == pytest.approx(1.234 + math.pi / 4, abs=1e-12)


def test_dog_moves_its_arc():
    """``θd' = θd + s·Vd/R``; the discrete actions are 0 stay, 1 +Vd, 2 −Vd."""
    env = game()
    env.reset(options=start(10.0, 0.0, 1.0))
    env.step({DOG: np.array([-0.25], np.float32), SHEEP: STRAIGHT})
    assert env.theta_d == pytest.approx(1.0 - 0.02, abs=1e-12)
    env = game(dog_action="discrete")
    for action, move in ((0, 0.0), (1, 0.08), (2, -0.08)):
        env.reset(options=start(10.0, 0.0, 1.0))
        env.step({DOG: action, SHEEP: STRAIGHT})
        assert env.theta_d == pytest.approx(1.0 + move, abs=1e-12)
