"""The native vector envs (``dogsheep_marl.envs.vector``): a differential test
against N single envs under Gymnasium's own SyncVectorEnv, and seeding,
autoreset, input checks and Gymnasium's vector tooling."""

import math
import warnings
from functools import partial

import gymnasium
import numpy as np
import pytest
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.vector.utils import batch_space
from gymnasium.wrappers.vector import DictInfoToList, NormalizeObservation, RecordEpisodeStatistics

from dogsheep_marl import rules
from dogsheep_marl.envs.dogsheep import START_KEYS
from dogsheep_marl.envs.single_agent import DogVsSheep, SheepVsDog
from dogsheep_marl.envs.vector import DogVsSheepVector, SheepVsDogVector
from dogsheep_marl.ops import NUMPY
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog, TangentSheep
from dogsheep_marl.rules import Outcome

SHEEP_ID, DOG_ID = "dogsheep_marl:SheepVsDog-v0", "dogsheep_marl:DogVsSheep-v0"
IDS = [SHEEP_ID, DOG_ID]
VECTOR_OF = {SHEEP_ID: SheepVsDogVector, DOG_ID: DogVsSheepVector}

# (view, game parameters): every sheep action set, both dog action sets, both
# spawns, with and without eq. 20, a short max_cycles for truncations.
CONFIGS = {
    "sheep-continuous-continuous-radius": (SHEEP_ID, dict(sheep_action="continuous")),
    "sheep-attenuated-discrete-area": (SHEEP_ID, dict(dog_action="discrete", sheep_spawn="uniform_area")),
    "sheep-fixed-continuous-area-eta3": (SHEEP_ID, dict(sheep_action="fixed", sheep_spawn="uniform_area", speed_ratio=3.0)),
    "sheep-discrete-discrete-radius-short": (
        SHEEP_ID, dict(sheep_action="discrete", n_deflections=7, dog_action="discrete", max_cycles=12),
    ),
    "dog-continuous-continuous-area-short": (
        DOG_ID, dict(sheep_action="continuous", sheep_spawn="uniform_area", max_cycles=40),
    ),
    "dog-attenuated-discrete-radius": (DOG_ID, dict(dog_action="discrete", speed_ratio=1.5)),
    "dog-fixed-discrete-area-no-timeout": (
        DOG_ID, dict(sheep_action="fixed", dog_action="discrete", sheep_spawn="uniform_area", timeout_reward=False),
    ),
    "dog-discrete-continuous-radius-short": (DOG_ID, dict(sheep_action="discrete", n_deflections=9, max_cycles=25)),
}
N_GAMES = 12
N_STEPS = 160


def make_vec(env_id, n, **params):
    return gymnasium.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **params)


class StartsFrom(gymnasium.Wrapper):
    """Game ``i`` of SyncVectorEnv: every reset starts from the start given in
    the reset options (arrays, entry ``i``) or else from game ``i``'s start in
    the vector env, so both play from the same start states, autoresets included."""

    def __init__(self, env, vec, i):
        super().__init__(env)
        self.vec, self.i = vec, i

    def reset(self, *, seed=None, options=None):
        i = self.i
        if options and START_KEYS[0] in options:
            start = {k: float(np.broadcast_to(options[k], (self.vec.num_envs,))[i]) for k in START_KEYS}
        else:
            v = self.vec
            assert v.t[i] == 0, "the vector env must have restarted this game already"
            start = {"sheep_r": float(v.rs[i]), "sheep_theta": float(v.theta_s[i]), "dog_theta": float(v.theta_d[i])}
        return self.env.reset(seed=seed, options=start)


def single_states(sync):
    games = [e.unwrapped.game for e in sync.envs]
    return (np.array([getattr(g, k) for g in games]) for k in ("rs", "theta_s", "theta_d", "t"))


def assert_same(vec, sync, out_v, out_s):
    """Same outputs (observations to float32 rounding, rewards to 1e-12, flags
    and infos exactly, with their dtypes) and the same states (positions to 1e-12)."""
    assert len(out_v) == len(out_s)
    obs_v, obs_s = out_v[0], out_s[0]
    assert obs_v.dtype == obs_s.dtype == np.float32 and obs_v.shape == obs_s.shape == (vec.num_envs, rules.N_OBS)
    np.testing.assert_allclose(obs_v, obs_s, rtol=0, atol=2e-7)
    if len(out_v) == 5:
        for k in (1, 2, 3):
            assert out_v[k].dtype == out_s[k].dtype and out_v[k].shape == (vec.num_envs,), k
        np.testing.assert_allclose(out_v[1], out_s[1], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.signbit(out_v[1]), np.signbit(out_s[1]))  # no -0.0 for 0.0
        np.testing.assert_array_equal(out_v[2], out_s[2])
        np.testing.assert_array_equal(out_v[3], out_s[3])
    assert data_equivalence(out_v[-1], out_s[-1], exact=True), (out_v[-1], out_s[-1])
    rs, ts, td, t = single_states(sync)
    np.testing.assert_allclose(vec.rs, rs, rtol=0, atol=1e-12)
    for mine, theirs in ((vec.theta_s, ts), (vec.theta_d, td)):
        assert np.abs(rules.wrap(mine - theirs, NUMPY)).max() <= 1e-12
    np.testing.assert_array_equal(vec.t, t)


def differential_run(env_id, params, n, steps, seed, start_options=None):
    """Plays the vector env and SyncVectorEnv of ``gymnasium.make`` single envs
    side by side with the same actions; returns the outcomes seen and the number
    of autoresets and whether eq. 20's time-out reward was among the rewards compared."""
    vec = make_vec(env_id, n, **params)
    sync = SyncVectorEnv([partial(lambda i: StartsFrom(gymnasium.make(env_id, **params), vec, i), i) for i in range(n)])
    assert sync.metadata["autoreset_mode"] == vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert vec.action_space == sync.action_space and vec.observation_space == sync.observation_space
    out_v = vec.reset(seed=seed, options=start_options)
    out_s = sync.reset(options=start_options)
    assert_same(vec, sync, out_v, out_s)
    vec.action_space.seed(seed)
    outcomes, autoresets, timeout = set(), 0, False
    for _ in range(steps):
        actions = vec.action_space.sample()
        restarting = vec._autoreset.copy()
        out_v = vec.step(actions)
        out_s = sync.step(actions)
        assert_same(vec, sync, out_v, out_s)
        outcomes |= set(out_v[-1]["outcome"].tolist())
        autoresets += int(restarting.sum())
        timeout |= bool(((out_v[1] != 0) & (np.abs(out_v[1]) != 10)).any())
    return outcomes, autoresets, timeout


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_vector_env_plays_n_single_envs_across_autoresets(name):
    env_id, params = CONFIGS[name]
    outcomes, autoresets, timeout = differential_run(env_id, params, N_GAMES, N_STEPS, seed=sorted(CONFIGS).index(name))
    assert autoresets >= N_GAMES, "the run must cross many autoresets"
    assert timeout == params.get("timeout_reward", True), "eq. 20's reward is compared where it is on"
    assert Outcome.CAPTURED in outcomes or Outcome.ESCAPED in outcomes
    if params.get("max_cycles", 500) <= 40:
        assert Outcome.TRUNCATED in outcomes


def test_the_differential_runs_see_every_outcome():
    """Capture, escape and truncation all occur in (shorter) runs of three of
    the configurations above."""
    seen = set()
    for name in ("sheep-continuous-continuous-radius", "sheep-discrete-discrete-radius-short",
                 "dog-continuous-continuous-area-short"):
        env_id, params = CONFIGS[name]
        seen |= differential_run(env_id, params, 8, 60, seed=1)[0]
    assert {Outcome.CAPTURED, Outcome.ESCAPED, Outcome.TRUNCATED} <= seen


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_from_fixed_start_options_plays_the_single_envs(env_id):
    p = GameParams()
    rng = np.random.default_rng(3)
    options = {
        "sheep_r": rng.uniform(0, p.radius, 6),
        "sheep_theta": rng.uniform(-4, 4, 6),  # beyond (−π, π]: both wrap it
        "dog_theta": 0.5,  # one number for every game
    }
    options["sheep_r"][0] = 0.0
    options["sheep_theta"][1:3] = 4.0, -3.5
    differential_run(env_id, {"sheep_action": "discrete", "n_deflections": 5}, 6, 40, seed=0, start_options=options)
    env = make_vec(env_id, 6)
    env.reset(options=options)
    np.testing.assert_array_equal(env.rs, options["sheep_r"])
    np.testing.assert_array_equal(env.theta_s, rules.wrap(options["sheep_theta"], NUMPY))
    np.testing.assert_array_equal(env.theta_d, np.full(6, 0.5))


@pytest.mark.parametrize("env_id, opponent", [(SHEEP_ID, None), (DOG_ID, None), (DOG_ID, "random")])
def test_one_game_is_the_single_env_under_make_vec_sync_with_the_same_seed(env_id, opponent):
    """With N = 1 the vector env draws what the single env draws from the same
    seed, its random starts (autoresets included) and a stochastic opponent's
    stream: identical to Gymnasium's SyncVectorEnv with no help."""
    params = {"sheep_action": "continuous", "max_cycles": 30}
    if opponent is not None:
        params["opponent"] = opponent
    vec = make_vec(env_id, 1, **params)
    sync = gymnasium.make_vec(env_id, num_envs=1, vectorization_mode="sync", **params)
    out_v, out_s = vec.reset(seed=11), sync.reset(seed=11)
    assert_same(vec, sync, out_v, out_s)
    vec.action_space.seed(0)
    ends = 0
    for _ in range(150):
        a = vec.action_space.sample()
        out_v, out_s = vec.step(a), sync.step(a)
        assert_same(vec, sync, out_v, out_s)
        ends += int(out_v[2][0] or out_v[3][0])
    assert ends >= 3


# -- seeding ------------------------------------------------------------------------------
def rollout(env, seed, steps=80, action_seed=0):
    out = [env.reset(seed=seed)]
    env.action_space.seed(action_seed)
    for _ in range(steps):
        out.append(env.step(env.action_space.sample()))
    return out


@pytest.mark.parametrize("env_id, opponent", [(SHEEP_ID, None), (DOG_ID, None), (DOG_ID, "random")])
def test_reset_seed_is_reproducible(env_id, opponent):
    params = {"sheep_action": "continuous", "max_cycles": 50}
    if opponent:
        params["opponent"] = opponent
    a, b = make_vec(env_id, 5, **params), make_vec(env_id, 5, **params)
    first = rollout(a, seed=4)
    assert data_equivalence(first, rollout(b, seed=4), exact=True)
    assert data_equivalence(first, rollout(a, seed=4), exact=True)  # reseeding the same env
    assert not data_equivalence(first[0], rollout(b, seed=5, steps=0)[0], exact=True)
    # reset() without a seed continues the generator.
    second = a.reset()
    assert not data_equivalence(first[0][0], second[0], exact=True)


def test_random_opponent_is_seeded_by_reset():
    env = make_vec(DOG_ID, 4, opponent="random", sheep_action="continuous")
    env.reset(seed=0, options={"sheep_r": 50.0, "sheep_theta": 0.0, "dog_theta": 2.0})
    first = env.step(np.zeros((4, 1), np.float32))[0]
    env.reset(seed=0, options={"sheep_r": 50.0, "sheep_theta": 0.0, "dog_theta": 2.0})
    again = env.step(np.zeros((4, 1), np.float32))[0]
    env.reset(seed=1, options={"sheep_r": 50.0, "sheep_theta": 0.0, "dog_theta": 2.0})
    other = env.step(np.zeros((4, 1), np.float32))[0]
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    assert len(np.unique(first[:, 3])) == 4, "each game gets its own draw"


@pytest.mark.parametrize("spawn", ["uniform_radius", "uniform_area"])
def test_random_starts_take_three_draws_per_game_in_the_spec_order(spawn):
    p = GameParams(sheep_spawn=spawn)
    env = make_vec(SHEEP_ID, 7, sheep_spawn=spawn)
    env.reset(seed=9)
    u = seeding.np_random(9)[0].random((7, 3))
    rs, ts, td = rules.start_from_uniforms(u[:, 0], u[:, 1], u[:, 2], p, NUMPY)
    np.testing.assert_array_equal(env.rs, rs)
    np.testing.assert_array_equal(env.theta_s, ts)
    np.testing.assert_array_equal(env.theta_d, td)
    np.testing.assert_array_equal(env.r_birth, rs)


def test_seed_lists_are_refused_with_a_reason():
    env = make_vec(SHEEP_ID, 3)
    with pytest.raises(ValueError, match="one int seed"):
        env.reset(seed=[1, 2, 3])


# -- autoreset ------------------------------------------------------------------------------
def test_next_step_autoreset():
    """Game 0 escapes on step 1, games 1 and 2 are truncated on step 2."""
    def make():
        env = make_vec(SHEEP_ID, 3, sheep_action="continuous", max_cycles=2,
                       opponent=lambda obs: np.zeros((len(obs), 1), np.float32))
        env.reset(seed=0, options={"sheep_r": np.array([199.0, 10.0, 0.0]), "sheep_theta": 0.0, "dog_theta": math.pi})
        return env

    env, twin = make(), make()
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    straight = np.zeros((3, 1), np.float32)
    for e in (env, twin):
        obs, reward, terminated, truncated, info = e.step(straight)
        assert terminated.tolist() == [True, False, False] and truncated.tolist() == [False] * 3
        assert reward[0] == 10.0 and info["outcome"].tolist() == [Outcome.ESCAPED, 0, 0]
    # Step 2: game 0 restarts, its action ignored; games 1 and 2 reach max_cycles.
    out = env.step(straight)
    out_twin = twin.step(np.array([[1.0], [0.0], [0.0]], np.float32))
    assert data_equivalence(out, out_twin, exact=True), "game 0's action is ignored"
    obs, reward, terminated, truncated, info = out
    assert reward[0] == 0.0 and not terminated[0] and not truncated[0]
    assert truncated[1:].tolist() == [True, True] and not terminated.any()
    assert info["outcome"].tolist() == [0, Outcome.TRUNCATED, Outcome.TRUNCATED]
    assert info["t"].tolist() == [0, 2, 2] and info["_t"].all()
    assert obs[0, 4] == 0.0 and obs[0, 0] == obs[0, 5], "game 0's new start: t = 0, rs = r_birth"
    assert obs[0, 0] != np.float32(199.0 / 200.0), "a random start (no start= given), not the old one"
    assert info["birth_region"][0] == env.birth_region[0]
    # Step 3: games 1 and 2 restart, game 0 plays its first step.
    obs, reward, terminated, truncated, info = env.step(straight)
    assert info["t"].tolist() == [1, 0, 0] and reward[1:].tolist() == [0.0, 0.0]
    assert not (terminated[1:] | truncated[1:]).any()
    # A reset() between a game's end and its autoreset step cancels the autoreset.
    assert env.step(straight)[3].tolist() == [True, False, False]
    env.reset(options={"sheep_r": 0.0, "sheep_theta": 0.0, "dog_theta": 1.0})
    assert env.step(straight)[-1]["t"].tolist() == [1, 1, 1]


def test_start_argument_is_the_start_of_every_reset_autoresets_included():
    start = {"sheep_r": [199.0, 0.0], "sheep_theta": [0.0, 1.0], "dog_theta": math.pi}
    env = make_vec(SHEEP_ID, 2, sheep_action="continuous", start=start)
    obs0, _ = env.reset(seed=0)
    env.step(np.zeros((2, 1), np.float32))  # game 0 escapes
    obs, *_ = env.step(np.zeros((2, 1), np.float32))
    np.testing.assert_array_equal(obs[0], obs0[0])
    # Reset options win over start=.
    env.reset(options={"sheep_r": 5.0, "sheep_theta": 0.0, "dog_theta": 0.0})
    assert env.rs.tolist() == [5.0, 5.0]


def test_reset_mask_restarts_only_those_games():
    env = make_vec(SHEEP_ID, 3, max_cycles=3)
    env.reset(seed=0, options={"sheep_r": 0.0, "sheep_theta": 0.0, "dog_theta": 2.0})
    for _ in range(3):
        truncated = env.step(np.array([0, 1, 0]))[3]
    assert truncated.all()
    before = env.rs.copy(), env.t.copy()
    mask = np.array([False, True, False])
    obs, info = env.reset(options={"reset_mask": mask, "sheep_r": 42.0, "sheep_theta": 0.0, "dog_theta": 1.0})
    assert env.rs[1] == 42.0 and env.t[1] == 0
    np.testing.assert_array_equal(env.rs[[0, 2]], before[0][[0, 2]])
    np.testing.assert_array_equal(env.t[[0, 2]], before[1][[0, 2]])
    assert info["_outcome"].tolist() == [False, True, False] and obs[1, 0] == np.float32(42.0 / 200.0)
    # Game 1 was reset by hand, so it steps; games 0 and 2 autoreset.
    assert env.step(np.array([0, 1, 0]))[-1]["t"].tolist() == [0, 1, 0]
    with pytest.raises(TypeError, match="numpy array"):
        env.reset(options={"reset_mask": [True, False, True]})
    with pytest.raises(TypeError, match="bool"):
        env.reset(options={"reset_mask": np.ones(3, np.int64)})
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.reset(options={"reset_mask": np.ones(2, np.bool_)})
    with pytest.raises(ValueError, match="at least one True"):
        env.reset(options={"reset_mask": np.zeros(3, np.bool_)})


# -- bad input ---------------------------------------------------------------------------
def error_of(fn):
    with pytest.raises(ValueError) as e:
        fn()
    return str(e.value)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize(
    "kwargs",
    [
        {"speed_ratio": 0.5},
        {"radius": -1},
        {"max_cycles": 0},
        {"sheep_action": "teleport"},
        {"sheep_spawn": "corner"},
        {"no_such_parameter": 1},
        {"opponent": 42},
        {"opponent": "no-such-policy"},
        {"start": {"sheep_r": 1.0}},
        {"start": {"sheep_r": 300.0, "sheep_theta": 0.0, "dog_theta": 0.0}},
    ],
)
def test_bad_constructor_arguments_raise_the_single_envs_errors(env_id, kwargs):
    single = error_of(lambda: gymnasium.make(env_id, **kwargs))
    vector = error_of(lambda: make_vec(env_id, 2, **kwargs))
    if "start" in kwargs:  # the vector env names the game whose start is wrong
        assert ("sheep_r" in vector) and ("sheep_r" in single)
    else:
        assert vector == single


@pytest.mark.parametrize("env_id, wrong", [(SHEEP_ID, TangentSheep), (DOG_ID, ScriptedDog)])
def test_opponents_for_the_wrong_side_or_game_are_refused_as_by_the_single_env(env_id, wrong):
    assert error_of(lambda: make_vec(env_id, 2, opponent=wrong())) == error_of(lambda: gymnasium.make(env_id, opponent=wrong()))
    right = ScriptedDog if env_id == SHEEP_ID else TangentSheep
    other_game = right(GameParams(speed_ratio=3.0))
    assert "env.params" in error_of(lambda: make_vec(env_id, 2, opponent=other_game))


@pytest.mark.parametrize("n", [0, -1, 2.5, True, "4"])
def test_bad_num_envs(n):
    with pytest.raises(ValueError, match="num_envs"):
        SheepVsDogVector(num_envs=n)


def test_render_mode_is_refused_with_a_way_out():
    with pytest.raises(ValueError, match="vectorization_mode='sync'"):
        make_vec(SHEEP_ID, 2, render_mode="rgb_array")


@pytest.mark.parametrize(
    "options, match",
    [
        ({"sheep_r": 1.0, "dog_theta": 0.0}, "give all of"),
        ({"sheep_r": [1.0, 2.0], "sheep_theta": 0.0, "dog_theta": 0.0}, r"shape \(2,\).*expected one number or an array of shape \(3,\)"),
        ({"sheep_r": 1.0, "sheep_theta": np.nan, "dog_theta": 0.0}, "finite"),
        ({"sheep_r": [1.0, 200.0, 2.0], "sheep_theta": 0.0, "dog_theta": 0.0}, r"sheep_r\[1\]=200.0 must be in \[0, radius"),
        ({"sheep_r": -1.0, "sheep_theta": 0.0, "dog_theta": 0.0}, "must be in"),
        ({"sheep_r": True, "sheep_theta": 0.0, "dog_theta": 0.0}, "not bools"),
        ({"sheep_r": "1", "sheep_theta": 0.0, "dog_theta": 0.0}, "real numbers"),
        ([("sheep_r", 1.0)], "must be None or a mapping"),
        ("sheep_r", "must be None or a mapping"),
    ],
)
def test_bad_start_options(options, match):
    env = make_vec(SHEEP_ID, 3)
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


def test_options_without_start_keys_mean_a_random_start():
    env = make_vec(SHEEP_ID, 3)
    a, _ = env.reset(seed=2, options={"something": 1})
    b, _ = env.reset(seed=2, options={})
    np.testing.assert_array_equal(a, b)


BAD_CONTINUOUS = [
    (np.zeros((3, 2), np.float32), r"got shape \(3, 2\), dtype float32; expected a float array of shape \(3, 1\)"),
    (np.zeros((2, 1), np.float32), r"shape \(2, 1\)"),
    (np.zeros((3, 1), np.int64), "dtype int64"),
    (np.array([[0.0], [1.5], [0.0]], np.float32), r"got 1\.5 at index 1; expected .*\[-1, 1\]"),
    (np.array([[0.0], [0.0], [np.nan]]), "at index 2"),
    (np.zeros(3, np.bool_), "dtype bool"),
    (0.5, r"shape \(\)"),
]


def bad_discrete(n):
    return [
        (np.zeros(3, np.float64), r"dtype float64; expected an integer array of shape \(3,\)"),
        (np.zeros((3, 1), np.int64), r"got shape \(3, 1\)"),
        (np.array([0, n, 1]), rf"got {n} at index 1; expected an integer array .*\[0, {n - 1}\]"),
        (np.array([0, -1, 1]), "at index 1"),
        (np.array([True, False, True]), "dtype bool"),
        ([0, 1], r"shape \(2,\)"),
    ]


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("kind", ["continuous", "discrete"])
def test_bad_actions_are_refused_naming_what_was_expected_and_change_nothing(env_id, kind):
    params = {"sheep_action": "continuous" if kind == "continuous" else "fixed",
              "dog_action": "continuous" if kind == "continuous" else "discrete"}
    bad = BAD_CONTINUOUS if kind == "continuous" else bad_discrete(2 if env_id == SHEEP_ID else 3)
    env = make_vec(env_id, 3, opponent="random" if env_id == DOG_ID else None, **params)
    env.reset(seed=0)
    agent = "sheep_0" if env_id == SHEEP_ID else "dog_0"
    state = [x.copy() for x in (env.rs, env.theta_s, env.theta_d, env.t)]
    rng_state = env.opponent.rng.bit_generator.state if env_id == DOG_ID else None
    for action, match in bad:
        with pytest.raises(ValueError, match=match) as e:
            env.step(action)
        assert f"invalid actions for {agent}" in str(e.value)
    for before, after in zip(state, (env.rs, env.theta_s, env.theta_d, env.t)):
        np.testing.assert_array_equal(before, after)
    if rng_state is not None:
        assert env.opponent.rng.bit_generator.state == rng_state, "the opponent's stream is untouched"
    env.step(env.action_space.sample())  # still usable
    # The other accepted forms: (N,) for a Box, a list of ints.
    env.step(np.zeros(3, np.float64) if kind == "continuous" else [0, 1, 1])


def test_step_before_reset_and_bad_opponents():
    env = make_vec(SHEEP_ID, 2)
    with pytest.raises(ValueError, match="before reset"):
        env.step(np.zeros(2, np.int64))
    env = make_vec(SHEEP_ID, 2, opponent=lambda obs: np.full((len(obs), 1), 2.0, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"the opponent .* returned invalid actions: invalid actions for dog_0: got 2\.0 at index 0"):
        env.step(np.zeros(2, np.int64))
    env = make_vec(SHEEP_ID, 2, opponent=lambda obs: np.zeros((1, 1), np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"returned invalid actions.*got shape \(1, 1\)"):
        env.step(np.zeros(2, np.int64))


# -- Gymnasium's tooling ---------------------------------------------------------------------
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("params", [{}, {"sheep_action": "discrete", "n_deflections": 7, "dog_action": "discrete"},
                                    {"sheep_action": "continuous", "sheep_spawn": "uniform_area"}])
def test_make_vec_spaces_and_metadata(env_id, params):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # make_vec warns about a missing or bad autoreset_mode
        env = make_vec(env_id, 4, **params)
        default = gymnasium.make_vec(env_id, num_envs=4, **params)  # the vector entry point is the default
    single = gymnasium.make(env_id, **params)
    assert type(env) is type(default) is VECTOR_OF[env_id]
    assert gymnasium.spec(env_id.split(":")[1]).vector_entry_point == f"dogsheep_marl.envs.vector:{VECTOR_OF[env_id].__name__}"
    assert gymnasium.spec(env_id.split(":")[1]).entry_point.startswith("dogsheep_marl.envs.single_agent:")
    assert isinstance(env.metadata["autoreset_mode"], AutoresetMode)
    assert env.num_envs == 4 and env.spec.kwargs["num_envs"] == 4
    assert env.single_observation_space == single.observation_space
    assert env.single_action_space == single.action_space
    assert env.observation_space == batch_space(single.observation_space, 4)
    assert env.action_space == batch_space(single.action_space, 4)
    assert env.unwrapped.params == single.unwrapped.params
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space
    env.action_space.seed(0)
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs in env.observation_space
        assert reward.dtype == np.float64 and terminated.dtype == truncated.dtype == np.bool_
        assert set(info) == {"outcome", "_outcome", "t", "_t", "birth_region", "_birth_region"}
        assert not (terminated & truncated).any()
    env.close()
    assert env.closed


def test_gymnasium_vector_wrappers_work_and_agree_with_sync():
    params = {"sheep_action": "continuous", "max_cycles": 30}
    n = 4
    vec = RecordEpisodeStatistics(make_vec(SHEEP_ID, n, **params))
    raw = vec.env
    sync = RecordEpisodeStatistics(
        SyncVectorEnv([partial(lambda i: StartsFrom(gymnasium.make(SHEEP_ID, **params), raw, i), i) for i in range(n)])
    )
    vec.reset(seed=0)
    sync.reset()
    vec.action_space.seed(0)
    for _ in range(80):
        a = vec.action_space.sample()
        *_, info_v = vec.step(a)
        *_, info_s = sync.step(a)
        assert ("episode" in info_v) == ("episode" in info_s)
        if "episode" in info_v:
            np.testing.assert_array_equal(info_v["_episode"], info_s["_episode"])
            np.testing.assert_allclose(info_v["episode"]["r"], info_s["episode"]["r"], rtol=0, atol=1e-9)
            np.testing.assert_array_equal(info_v["episode"]["l"], info_s["episode"]["l"])
    assert vec.episode_count == sync.episode_count > n
    # Infos as a list of the single env's info dicts.
    env = DictInfoToList(make_vec(DOG_ID, 3))
    _, infos = env.reset(seed=0)
    assert isinstance(infos, list) and sorted(infos[0]) == ["birth_region", "outcome", "t"]
    single = gymnasium.make(DOG_ID, start={"sheep_r": float(env.unwrapped.rs[1]), "sheep_theta": float(env.unwrapped.theta_s[1]),
                                             "dog_theta": float(env.unwrapped.theta_d[1])})
    assert infos[1] == single.reset()[1]
    # An observation wrapper, which checks the autoreset metadata.
    env = NormalizeObservation(make_vec(SHEEP_ID, 3))
    env.reset(seed=0)
    env.step(env.action_space.sample())


def test_gymnasium_benchmark_runs():
    from gymnasium.utils.performance import benchmark_vector_step

    assert benchmark_vector_step(make_vec(DOG_ID, 16), target_duration=0.2, seed=0) > 0


@pytest.mark.parametrize("view, vector", [(SheepVsDog, SheepVsDogVector), (DogVsSheep, DogVsSheepVector)])
def test_agents_and_default_opponents_are_the_single_views(view, vector):
    env = vector(num_envs=2)
    assert (env.agent, env.opponent_agent) == (view.agent, view.opponent_agent)
    assert type(env.opponent) is view.default_opponent
    assert env.opponent.params == env.params
