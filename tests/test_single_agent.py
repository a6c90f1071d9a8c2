"""The single-agent Gymnasium views: one agent learns, the other plays a fixed policy."""

import math
import os
import subprocess
import sys
import textwrap
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from dogsheep_marl import dogsheep_v0
from dogsheep_marl.envs.single_agent import DogVsSheep, SheepVsDog
from dogsheep_marl.params import DOG_ACTION_SETS, SHEEP_ACTION_SETS, GameParams
from dogsheep_marl.policies import ScriptedDog, TangentSheep

VIEWS = [("dogsheep_marl:SheepVsDog-v0", SheepVsDog), ("dogsheep_marl:DogVsSheep-v0", DogVsSheep)]
ACTION_SETS = [(s, d) for s in SHEEP_ACTION_SETS for d in DOG_ACTION_SETS]


@pytest.fixture(autouse=True)
def headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "1")


def test_gymnasium_make_works_from_a_fresh_interpreter():
    code = textwrap.dedent("""
        import gymnasium
        for name, agent in (("SheepVsDog-v0", "sheep_0"), ("DogVsSheep-v0", "dog_0")):
            env = gymnasium.make("dogsheep_marl:" + name, speed_ratio=3)
            game = env.unwrapped
            assert game.agent == agent and game.params.speed_ratio == 3.0
            obs, info = env.reset(seed=0)
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert obs in env.observation_space and isinstance(reward, float)
            print(name, type(game).__name__, env.action_space)
    """)
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "SheepVsDog-v0 SheepVsDog Discrete(2)" in done.stdout
    assert "DogVsSheep-v0 DogVsSheep Box(-1.0, 1.0, (1,), float32)" in done.stdout


@pytest.mark.parametrize("name, _", VIEWS)
@pytest.mark.parametrize("sheep_action, dog_action", ACTION_SETS)
def test_check_env_passes_for_every_action_set(name, _, sheep_action, dog_action):
    env = gymnasium.make(name, sheep_action=sheep_action, dog_action=dog_action, n_deflections=7)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_check_env_passes_against_a_random_sheep_seeded_by_reset():
    env = gymnasium.make("dogsheep_marl:DogVsSheep-v0", opponent="random", sheep_action="continuous")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


@pytest.mark.parametrize("name, view", VIEWS)
def test_spaces_and_metadata_are_the_games(name, view):
    params = {"sheep_action": "discrete", "n_deflections": 9, "dog_action": "discrete"}
    env = view(**params)
    game = dogsheep_v0.parallel_env(**params)
    assert env.observation_space == game.observation_space(env.agent)
    assert env.action_space == game.action_space(env.agent)
    assert env.metadata["render_modes"] == game.metadata["render_modes"]
    assert env.metadata["render_fps"] == game.metadata["render_fps"]
    assert gymnasium.spec(name.split(":")[1]).entry_point == f"dogsheep_marl.envs.single_agent:{view.__name__}"


def play_both(view, opponent, own_actions, seed, **params):
    """The view's episode and the same episode played on the PettingZoo game
    with ``opponent`` acting by hand: lists of (obs, reward, terminated, truncated, info)."""
    env = view(**params)
    game = dogsheep_v0.parallel_env(**params)
    obs, _ = env.reset(seed=seed)
    observations, _ = game.reset(seed=seed)
    by_view, by_hand = [], []
    for own in own_actions:
        by_view.append(env.step(own))
        theirs = opponent(observations[env.opponent_agent][None])[0]
        observations, rewards, terms, truncs, infos = game.step({env.agent: own, env.opponent_agent: theirs})
        a = env.agent
        by_hand.append((observations[a], rewards[a], terms[a], truncs[a], infos[a]))
        if terms[a] or truncs[a]:
            break
    return by_view, by_hand


def assert_same_episode(by_view, by_hand):
    assert len(by_view) == len(by_hand)
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in zip(by_view, by_hand):
        assert np.array_equal(o1, o2) and r1 == r2 and te1 == te2 and tr1 == tr2 and i1 == i2


def test_default_opponent_of_the_sheep_is_the_scripted_dog():
    params = {"sheep_action": "continuous", "speed_ratio": 3.0}
    rng = np.random.default_rng(1)
    own = [rng.uniform(-1, 1, (1,)).astype(np.float32) for _ in range(60)]
    by_view, by_hand = play_both(SheepVsDog, ScriptedDog(GameParams(**params)), own, seed=4, **params)
    assert_same_episode(by_view, by_hand)
    # A different dog would have played a different episode.
    _, other = play_both(SheepVsDog, lambda obs: np.ones((1, 1), np.float32), own, seed=4, **params)
    assert not all(np.array_equal(a[0], b[0]) for a, b in zip(by_view, other))


@pytest.mark.parametrize("sheep_action", SHEEP_ACTION_SETS)
def test_default_opponent_of_the_dog_is_the_tangent_sheep(sheep_action):
    params = {"sheep_action": sheep_action, "dog_action": "discrete"}
    own = [int(k) for k in np.random.default_rng(2).integers(0, 3, 60)]
    by_view, by_hand = play_both(DogVsSheep, TangentSheep(GameParams(**params)), own, seed=5, **params)
    assert_same_episode(by_view, by_hand)


def test_a_given_opponent_sees_each_observation_and_its_action_is_played():
    seen = []

    def always_counter_clockwise(obs):
        seen.append(obs.copy())
        return np.ones((len(obs), 1), np.float32)

    env = SheepVsDog(opponent=always_counter_clockwise)
    obs, _ = env.reset(options={"sheep_r": 0.0, "sheep_theta": 0.0, "dog_theta": 1.0})
    shown = [obs]
    for _ in range(5):
        shown.append(env.step(1)[0])
    assert len(seen) == 5
    assert all(s.shape == (1, 7) and np.array_equal(s[0], o) for s, o in zip(seen, shown))
    p = env.params
    assert env.game.theta_d == pytest.approx(1.0 + 5 * p.dog_speed / p.radius, abs=1e-12)


def test_opponent_by_name_the_straight_sheep_runs_straight_out():
    env = DogVsSheep(opponent="straight", sheep_action="continuous")
    env.reset(options={"sheep_r": 50.0, "sheep_theta": 0.7, "dog_theta": -2.5})
    for _ in range(4):
        env.step(np.array([0.0], np.float32))
    assert env.game.theta_s == 0.7
    assert env.game.rs == pytest.approx(50.0 + 4 * env.params.sheep_speed, abs=1e-12)


def test_rewards_are_the_agents_own():
    # The sheep one straight step from the circle, against a dog far away: it escapes.
    start = {"sheep_r": 196.0, "sheep_theta": 0.0, "dog_theta": math.pi}
    sheep = SheepVsDog(opponent="scripted", sheep_action="discrete", n_deflections=3)
    sheep.reset(options=start)
    obs, reward, terminated, truncated, info = sheep.step(1)  # deflection 0
    assert (reward, terminated, truncated, info["outcome"]) == (10.0, True, False, 2)
    dog = DogVsSheep(opponent="straight", sheep_action="discrete", n_deflections=3)
    dog.reset(options=start)
    assert dog.step(np.array([0.0], np.float32))[1:4] == (-10.0, True, False)
    # A sheep born beside the dog is caught: +10 for the dog.
    dog.reset(options={"sheep_r": 199.0, "sheep_theta": 0.0, "dog_theta": 0.0})
    _, reward, terminated, _, info = dog.step(np.array([0.0], np.float32))
    assert (reward, terminated, info["outcome"]) == (10.0, True, 1)
    with pytest.raises(ValueError, match="finished episode"):
        dog.step(np.array([0.0], np.float32))


def test_reset_seed_makes_episodes_reproducible_including_a_random_opponent():
    def episode(seed):
        env = DogVsSheep(opponent="random", sheep_action="continuous")
        env.reset(seed=seed)
        return [env.step(np.array([0.3], np.float32))[0] for _ in range(10)]

    first, again, other = episode(11), episode(11), episode(12)
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not all(np.array_equal(a, b) for a, b in zip(first, other))


def test_render_delegates_to_the_game():
    env = SheepVsDog(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8
    env.close()


def test_human_mode_opens_its_window_on_reset():
    pygame = pytest.importorskip("pygame")
    env = DogVsSheep(render_mode="human")
    env.reset(seed=0)
    assert pygame.display.get_surface().get_size() == (600, 600)
    env.step(np.array([1.0], np.float32))
    assert env.render() is None
    env.close()
    assert not pygame.display.get_init()


@pytest.mark.parametrize("view, opponent, match", [
    (SheepVsDog, 42, "must be a policy name or a callable"),
    (SheepVsDog, "tangent", "plays the sheep, but this view needs a dog"),
    (DogVsSheep, ScriptedDog(), "plays the dog, but this view needs a sheep"),
    (SheepVsDog, "wolf", "unknown policy 'wolf'"),
    (SheepVsDog, ScriptedDog(GameParams(radius=100.0)), "made for"),
    (DogVsSheep, "straight", "needs the deflection 0"),  # the default two-action sheep
])
def test_bad_opponents_are_refused_when_made(view, opponent, match):
    with pytest.raises(ValueError, match=match):
        view(opponent=opponent)


@pytest.mark.parametrize("opponent, match", [
    (lambda obs: np.float32(0.5), "must return a batch of one action"),
    (lambda obs: np.zeros((2, 1), np.float32), "must return a batch of one action"),
    (lambda obs: np.full((1, 1), 3.0, np.float32), "returned an invalid action.*dog_0"),
])
def test_bad_opponent_actions_are_refused_with_the_state_unchanged(opponent, match):
    env = SheepVsDog(opponent=opponent)
    env.reset(seed=0)
    before = env.game.state()
    with pytest.raises(ValueError, match=match):
        env.step(0)
    assert np.array_equal(env.game.state(), before)


@pytest.mark.parametrize("kwargs, match", [
    ({"speed_ratio": -1.0}, "speed_ratio"),
    ({"sheep_action": "teleport"}, "sheep_action"),
    ({"wind": 3}, "unknown parameter"),
    ({"render_mode": "ansi"}, "render_mode"),
])
@pytest.mark.parametrize("name, _", VIEWS)
def test_bad_arguments_are_value_errors(name, _, kwargs, match):
    with pytest.raises(ValueError, match=match):
        gymnasium.make(name, **kwargs)


def test_own_invalid_action_is_refused_before_the_opponent_acts():
    calls = []

    def dog(obs):
        calls.append(obs)
        return np.zeros((1, 1), np.float32)

    env = SheepVsDog(opponent=dog)
    with pytest.raises(ValueError, match="before reset"):
        env.step(0)
    env.reset(seed=0)
    before = env.game.state()
    with pytest.raises(ValueError, match="sheep_0"):
        env.step(2)
    assert calls == [] and np.array_equal(env.game.state(), before)
