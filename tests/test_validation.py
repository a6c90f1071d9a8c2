"""What the game refuses, and how (spec, *Parameters*, *Actions*, *Start of an
episode*): every bad parameter, every kind of bad action, bad start options."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from dogsheep_marl import GameParams, dogsheep_v0
from dogsheep_marl.params import PARAM_NAMES

DOG, SHEEP = "dog_0", "sheep_0"
NAN, INF = float("nan"), float("inf")


# -- parameters ------------------------------------------------------------------------------
BAD_PARAMS = [
    *[({name: v}, name) for name in ("radius", "dog_speed") for v in (0, -1.0, NAN, INF, "1", None, True)],
    *[({"speed_ratio": v}, "speed_ratio") for v in (0, -2.0, NAN, INF, "2", True)],
    ({"speed_ratio": 1.0}, "speed_ratio"),  # eq. 20 needs ln(η) > 0 while timeout_reward is on
    ({"speed_ratio": 0.5}, "speed_ratio"),
    *[({name: v}, name) for name in ("dog_size", "sheep_size") for v in (-1.0, NAN, INF, "1", None)],
    ({"dog_size": 100.0, "sheep_size": 100.0}, "dog_size + sheep_size"),  # c = R
    ({"radius": 15.0}, "dog_size + sheep_size"),  # default c = 20 > R
    *[({"max_cycles": v}, "max_cycles") for v in (0, -5, 1.5, 10.0, True, "500", None)],
    *[({"n_deflections": v}, "n_deflections") for v in (1, 0, 2.0, True, "181")],
    *[({"fixed_deflection": v}, "fixed_deflection") for v in (0.0, -0.1, math.pi / 2 + 1e-9, 2.0, NAN, INF, "x")],
    *[({"timeout_reward": v}, "timeout_reward") for v in (1, 0, "yes", None)],
    *[({"timeout_scale": v}, "timeout_scale") for v in (-0.1, NAN, INF, "x")],
    *[({name: v}, name) for name in ("sheep_action", "dog_action", "sheep_spawn") for v in ("nope", None, 1)],
]


@pytest.mark.parametrize("kwargs, name", BAD_PARAMS, ids=[repr(k) for k, _ in BAD_PARAMS])
@pytest.mark.parametrize("make", [GameParams, dogsheep_v0.parallel_env, dogsheep_v0.env, dogsheep_v0.raw_env])
def test_bad_parameter_is_named(make, kwargs, name):
    with pytest.raises(ValueError, match=re.escape(f"invalid {name}=")):
        make(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"speed_ratio": 0.5, "timeout_reward": False},  # no logarithm to take
        {"speed_ratio": 1.0, "timeout_reward": False},
        {"dog_size": 0, "sheep_size": 0},
        {"fixed_deflection": math.pi / 2},
        {"n_deflections": 2, "max_cycles": 1},
        {"radius": 21, "dog_speed": 1, "timeout_scale": 0},
    ],
)
def test_edge_of_valid_parameters(kwargs):
    p = GameParams(**kwargs)
    assert dogsheep_v0.parallel_env(**kwargs).params == p
    assert all(type(getattr(p, n)) is float for n in ("radius", "dog_speed", "speed_ratio", "dog_size", "sheep_size"))


def test_numpy_scalars_are_accepted_and_stored_as_python_numbers():
    p = GameParams(speed_ratio=np.float32(2.5), max_cycles=np.int64(300), n_deflections=np.int32(7),
                   timeout_reward=np.bool_(True))
    assert (p.speed_ratio, p.max_cycles, p.n_deflections, p.timeout_reward) == (2.5, 300, 7, True)
    assert (type(p.speed_ratio), type(p.max_cycles), type(p.timeout_reward)) == (float, int, bool)


def test_derived_parameters():
    p = GameParams(radius=300, dog_speed=12, speed_ratio=3, dog_size=4, sheep_size=6)
    assert (p.sheep_speed, p.capture_distance, p.r0) == (4.0, 10.0, 100.0)


@pytest.mark.parametrize("name", ["foo", "sheep_speed", "capture_distance", "r0", "seed"])
def test_unknown_keyword_is_named(name):
    """Derived quantities are not parameters either: ``vs`` follows from ``Vd`` and ``η``."""
    for make in (dogsheep_v0.parallel_env, dogsheep_v0.env):
        with pytest.raises(ValueError, match=f"unknown parameter.*'{name}'"):
            make(**{name: 1.0})


def test_every_parameter_is_a_keyword():
    env = dogsheep_v0.parallel_env(**GameParams().as_dict())
    assert env.params == GameParams()
    assert set(GameParams().as_dict()) == set(PARAM_NAMES)


def test_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode='ansi'"):
        dogsheep_v0.parallel_env(render_mode="ansi")


# -- actions ---------------------------------------------------------------------------------
VALID = {"continuous": np.array([0.5], np.float32), "discrete": 1, "attenuated": 1, "fixed": 0}
BAD_CONTINUOUS = {
    "above": 1.0001,
    "below": np.float32(-1.5),
    "nan": NAN,
    "inf": np.array([INF]),
    "-inf": -INF,
    "nan_array": np.array([NAN], np.float32),
    "shape_2": np.array([0.1, 0.2], np.float32),
    "shape_1x1": np.array([[0.1]], np.float32),
    "shape_0": np.zeros(0, np.float32),
    "bool": True,
    "np_bool": np.bool_(False),
    "int_array": np.array([0]),
    "bool_array": np.array([True]),
    "complex": 0.5j,
    "string": "0.5",
    "none": None,
    "list": [0.5],
}
BAD_DISCRETE = {
    "above": 3,
    "far_above": 10**6,
    "below": -1,
    "np_below": np.int64(-1),
    "nan": NAN,
    "inf": INF,
    "float": 1.0,
    "np_float": np.float32(1),
    "bool": True,
    "np_bool": np.bool_(True),
    "shape_1": np.array([1]),
    "float_array": np.array(1.0),
    "string": "1",
    "none": None,
}


def bad_actions(kind: str, n: int):
    """The invalid actions for an action set, with ``n`` actions if discrete."""
    if kind == "continuous":
        return BAD_CONTINUOUS
    bad = dict(BAD_DISCRETE)
    bad["above"] = n
    return bad


def snapshot(env):
    return (env.rs, env.theta_s, env.theta_d, env.t, env.r_birth, list(env.agents), env.state().tobytes())


def refuses(env, actions, agent):
    """The step raises a ValueError naming ``agent`` and leaves the state as it was."""
    before = snapshot(env)
    with pytest.raises(ValueError, match=agent):
        env.step(actions)
    assert snapshot(env) == before


ACTION_SETS = [
    ({"sheep_action": s, "dog_action": d}, s, d)
    for s in ("attenuated", "fixed", "discrete", "continuous")
    for d in ("continuous", "discrete")
]


@pytest.mark.parametrize("params, sheep_kind, dog_kind", ACTION_SETS, ids=[f"{s}-{d}" for _, s, d in ACTION_SETS])
def test_invalid_actions_refused_state_unchanged(params, sheep_kind, dog_kind):
    env = dogsheep_v0.parallel_env(**params)
    env.reset(options={"sheep_r": 50.0, "sheep_theta": 0.4, "dog_theta": -2.0})
    env.step({DOG: VALID[dog_kind], SHEEP: VALID[sheep_kind]})  # mid-episode, t = 1
    n_sheep = env.action_space(SHEEP).n if sheep_kind != "continuous" else 0
    for bad in bad_actions(dog_kind, 3).values():
        refuses(env, {DOG: bad, SHEEP: VALID[sheep_kind]}, DOG)
    for bad in bad_actions(sheep_kind, n_sheep).values():
        refuses(env, {DOG: VALID[dog_kind], SHEEP: bad}, SHEEP)
    refuses(env, {SHEEP: VALID[sheep_kind]}, DOG)
    refuses(env, {DOG: VALID[dog_kind]}, SHEEP)
    refuses(env, {DOG: VALID[dog_kind], SHEEP: VALID[sheep_kind], "wolf_0": 0}, "wolf_0")
    refuses(env, {DOG: VALID[dog_kind], "sheep_1": VALID[sheep_kind]}, "sheep_1")
    # The refusals consumed nothing: the next valid step matches a twin's that had none.
    twin = dogsheep_v0.parallel_env(**params)
    twin.reset(options={"sheep_r": 50.0, "sheep_theta": 0.4, "dog_theta": -2.0})
    twin.step({DOG: VALID[dog_kind], SHEEP: VALID[sheep_kind]})
    for e in (env, twin):
        e.step({DOG: VALID[dog_kind], SHEEP: VALID[sheep_kind]})
    assert snapshot(env) == snapshot(twin)


@pytest.mark.parametrize(
    "action",
    [0.5, 1, -1, np.float64(0.25), np.float32(-1.0), np.float16(0.5), np.array(0.5), np.array([1.0]), np.int64(0)],
)
def test_accepted_continuous_actions(action):
    env = dogsheep_v0.parallel_env(sheep_action="continuous")
    env.reset(options={"sheep_r": 50.0, "sheep_theta": 0.4, "dog_theta": -2.0})
    env.step({DOG: action, SHEEP: action})
    assert env.t == 1


@pytest.mark.parametrize("action", [0, 2, np.int64(1), np.int8(2), np.uint8(0), np.array(1)])
def test_accepted_discrete_actions(action):
    env = dogsheep_v0.parallel_env(sheep_action="discrete", n_deflections=3, dog_action="discrete")
    env.reset(options={"sheep_r": 50.0, "sheep_theta": 0.4, "dog_theta": -2.0})
    env.step({DOG: action, SHEEP: action})
    assert env.t == 1


def test_step_after_the_end_is_refused():
    env = dogsheep_v0.parallel_env(max_cycles=1)
    env.reset(seed=0, options={"sheep_r": 0.0, "sheep_theta": 0.0, "dog_theta": math.pi})
    env.step({DOG: 0.0, SHEEP: 1})
    assert env.agents == []
    with pytest.raises(ValueError, match="reset"):
        env.step({DOG: 0.0, SHEEP: 1})


def test_aec_env_refuses_with_value_error():
    """The AEC view has no out-of-bounds wrapper: the game's own ValueError
    reaches the user, naming the agent."""
    env = dogsheep_v0.env()
    env.reset(seed=0)
    env.step(np.array([0.0], np.float32))  # dog_0 acts first
    with pytest.raises(ValueError, match=SHEEP):
        env.step(2)


# -- start options ---------------------------------------------------------------------------
@pytest.mark.parametrize("options", [None, {}, {"options": 1}, {"sheep": 3, "seed": 9}])
def test_options_without_start_keys_start_randomly(options):
    """What PettingZoo's and Gymnasium's checkers pass: a random start, drawn
    from the seeded generator as if no options were given."""
    reference = dogsheep_v0.parallel_env()
    reference.reset(seed=11)
    env = dogsheep_v0.parallel_env()
    env.reset(seed=11, options=options)
    assert snapshot(env) == snapshot(reference)
    env.reset(options=options)
    reference.reset()
    assert snapshot(env) == snapshot(reference)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"sheep_r": 10.0}, "sheep_theta"),
        ({"sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r"),
        ({"sheep_r": 10.0, "dog_theta": 0.0, "other": 1}, "sheep_theta"),
        ({"sheep_r": 200.0, "sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r"),
        ({"sheep_r": -1e-9, "sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r"),
        ({"sheep_r": NAN, "sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r"),
        ({"sheep_r": 1.0, "sheep_theta": INF, "dog_theta": 0.0}, "sheep_theta"),
        ({"sheep_r": 1.0, "sheep_theta": 0.0, "dog_theta": NAN}, "dog_theta"),
        ({"sheep_r": 1.0, "sheep_theta": "north", "dog_theta": 0.0}, "sheep_theta"),
        ({"sheep_r": None, "sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r"),
        ({"sheep_r": True, "sheep_theta": 0.0, "dog_theta": 0.0}, "sheep_r.*bool"),
    ],
)
def test_bad_start_options(options, match):
    env = dogsheep_v0.parallel_env()
    env.reset(seed=0)
    before = snapshot(env)
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)
    assert snapshot(env) == before
    with pytest.raises(ValueError, match=match):
        dogsheep_v0.parallel_env(start=options)


def test_start_option_is_used_and_wrapped():
    """Angles are taken modulo 2π, into (−π, π]."""
    env = dogsheep_v0.parallel_env(start={"sheep_r": 3, "sheep_theta": 3 * math.pi / 2, "dog_theta": -math.pi})
    for seed in (0, None, 1):
        env.reset(seed=seed)
        assert (env.rs, env.theta_s, env.theta_d) == (3.0, pytest.approx(-math.pi / 2), math.pi)
    env.reset(options={"sheep_r": 0.0, "sheep_theta": 7.0, "dog_theta": 1.0})
    assert (env.rs, env.theta_s, env.theta_d) == (0.0, pytest.approx(7.0 - 2 * math.pi), 1.0)
    with pytest.raises(ValueError, match="start="):
        dogsheep_v0.parallel_env(start={})


@pytest.mark.parametrize("start", [5, 2.5, "sheep_r", [1.0, 0.0, 0.0], (1.0, 0.0, 0.0), True])
def test_a_start_that_is_not_a_mapping_is_a_clear_value_error(start):
    """Not a TypeError from deep inside: the error names ``start``, what was given and what is allowed."""
    pattern = re.escape(f"invalid start={start!r} (type {type(start).__name__})") + ".*mapping.*sheep_r.*sheep_theta.*dog_theta"
    for make in (dogsheep_v0.parallel_env, dogsheep_v0.env):
        with pytest.raises(ValueError, match=pattern):
            make(start=start)
    env = dogsheep_v0.parallel_env()
    with pytest.raises(ValueError, match=re.escape(f"invalid reset options={start!r}")):
        env.reset(options=start)
