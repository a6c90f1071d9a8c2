"""Properties of every step and every episode, over random parameters, starts
and actions (spec, *Actions*, *One step*, *Rewards*, *Observations*).

The parameters range over the valid :class:`GameParams`, with the dog's step
kept to at most one radian (``Vd ≤ R``) so that its arc can be read back from
two wrapped angles.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dogsheep_marl import Outcome, dogsheep_v0
from dogsheep_marl.ops import SCALAR
from dogsheep_marl.params import DOG_ACTION_SETS, SHEEP_ACTION_SETS, SHEEP_SPAWNS
from dogsheep_marl.rules import separation, wrap

DOG, SHEEP = "dog_0", "sheep_0"


@st.composite
def game_params(draw):
    radius = draw(st.floats(1.0, 1000.0))
    timeout_reward = draw(st.booleans())
    eta_low = 1.01 if timeout_reward else 0.2
    sizes = draw(st.floats(0.0, 0.9)) * radius
    share = draw(st.floats(0.0, 1.0))
    return {
        "radius": radius,
        "dog_speed": draw(st.floats(1e-3, 1.0)) * radius,
        "speed_ratio": draw(st.floats(eta_low, 8.0)),
        "dog_size": sizes * share,
        "sheep_size": sizes * (1.0 - share),
        "max_cycles": draw(st.integers(1, 150)),
        "sheep_action": draw(st.sampled_from(SHEEP_ACTION_SETS)),
        "fixed_deflection": draw(st.floats(1e-3, math.pi / 2)),
        "n_deflections": draw(st.integers(2, 400)),
        "dog_action": draw(st.sampled_from(DOG_ACTION_SETS)),
        "timeout_reward": timeout_reward,
        "timeout_scale": draw(st.floats(0.0, 2.0)),
        "sheep_spawn": draw(st.sampled_from(SHEEP_SPAWNS)),
    }


@st.composite
def starts(draw, radius):
    """A chosen start, or ``None`` for a seeded random one."""
    if draw(st.booleans()):
        return None
    angle = st.floats(-10.0, 10.0)
    return {
        "sheep_r": draw(st.floats(0.0, 1.0, exclude_max=True)) * radius,
        "sheep_theta": draw(angle),
        "dog_theta": draw(angle),
    }


def position(rs, theta):
    return np.array([rs * math.cos(theta), rs * math.sin(theta)])


def check_episode(params, start, seed):
    """Plays one episode with random actions drawn from the action spaces and
    checks every step; returns the final outcome code."""
    env = dogsheep_v0.parallel_env(**params)
    p = env.params
    obs, infos = env.reset(seed=seed, options=start)
    for agent in (DOG, SHEEP):
        env.action_space(agent).seed(seed + (agent == SHEEP))
    space = env.observation_space(DOG)
    assert all(space.contains(o) and np.isfinite(o).all() for o in obs.values())
    assert 0.0 <= env.rs < p.radius
    while True:
        before = (env.rs, env.theta_s, env.theta_d, env.t)
        actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        rs, theta_s, theta_d, t = before

        assert env.t == t + 1
        assert env.rs >= rs  # never back towards the centre
        moved = np.linalg.norm(position(env.rs, env.theta_s) - position(rs, theta_s))
        assert math.isclose(moved, p.sheep_speed, rel_tol=1e-9, abs_tol=1e-9 * p.radius)
        arc = p.radius * abs(wrap(env.theta_d - theta_d, SCALAR))
        assert arc <= p.dog_speed * (1 + 1e-9)
        state = env.state()
        assert math.isclose(math.hypot(state[3], state[4]), 1.0, rel_tol=1e-6)  # the dog on the circle
        assert env.state_space.contains(state)

        for o in obs.values():
            assert o.shape == (7,) and np.isfinite(o).all() and space.contains(o)
        assert rewards[DOG] + rewards[SHEEP] == 0.0
        assert terms[DOG] == terms[SHEEP] and truncs[DOG] == truncs[SHEEP]
        assert infos[DOG] == infos[SHEEP]
        code = infos[SHEEP]["outcome"]
        if code == Outcome.RUNNING:
            assert not terms[SHEEP] and not truncs[SHEEP]
            assert env.agents == [DOG, SHEEP] and env.rs < p.radius and env.t < p.max_cycles
            continue
        assert terms[SHEEP] != truncs[SHEEP]  # exactly one of the two flags
        assert env.agents == []
        gap = separation(env.rs, env.theta_s, env.theta_d, p, SCALAR)
        if code == Outcome.CAPTURED:
            assert terms[SHEEP] and gap <= p.capture_distance and rewards[SHEEP] == -10.0
        elif code == Outcome.ESCAPED:
            assert terms[SHEEP] and env.rs >= p.radius and gap > p.capture_distance and rewards[SHEEP] == 10.0
        else:
            assert code == Outcome.TRUNCATED and truncs[SHEEP] and env.t == p.max_cycles
            assert env.rs < p.radius and gap > p.capture_distance and rewards[SHEEP] <= 0.0
        return code


@settings(max_examples=100, deadline=None)
@given(data=st.data(), params=game_params(), seed=st.integers(0, 2**31 - 1))
def test_every_step_and_every_episode_end(data, params, seed):
    start = data.draw(starts(params["radius"]))
    assert check_episode(params, start, seed) in (Outcome.CAPTURED, Outcome.ESCAPED, Outcome.TRUNCATED)


@settings(max_examples=60, deadline=None)
@given(
    params=game_params(),
    rs_fraction=st.floats(0.0, 1.0, exclude_max=True),
    theta_s=st.floats(-math.pi, math.pi),
    theta_d=st.floats(-math.pi, math.pi),
    sheep_u=st.floats(-1.0, 1.0),
    dog_u=st.floats(-1.0, 1.0),
)
def test_extreme_continuous_actions(params, rs_fraction, theta_s, theta_d, sheep_u, dog_u):
    """Continuous actions over the whole closed interval, ±1 included (the
    spaces' own samplers rarely hit the ends)."""
    params = {**params, "sheep_action": "continuous", "dog_action": "continuous"}
    env = dogsheep_v0.parallel_env(**params)
    p = env.params
    env.reset(options={"sheep_r": rs_fraction * p.radius, "sheep_theta": theta_s, "dog_theta": theta_d})
    rs, ts, td = env.rs, env.theta_s, env.theta_d
    obs, rewards, *_ = env.step({DOG: dog_u, SHEEP: np.array([sheep_u], np.float32)})
    assert env.rs >= rs
    moved = np.linalg.norm(position(env.rs, env.theta_s) - position(rs, ts))
    assert math.isclose(moved, p.sheep_speed, rel_tol=1e-9, abs_tol=1e-9 * p.radius)
    assert p.radius * abs(wrap(env.theta_d - td, SCALAR)) <= p.dog_speed * abs(dog_u) * (1 + 1e-9) + 1e-12 * p.radius
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    assert rewards[DOG] == -rewards[SHEEP]
