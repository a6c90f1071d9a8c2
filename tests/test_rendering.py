"""Rendering: what the picture shows, where, and that pygame stays out of the way
until it is asked for."""

import importlib.util
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from dogsheep_marl import dogsheep_v0
from dogsheep_marl.envs import rendering
from dogsheep_marl.envs.dogsheep import DOG, SHEEP
from dogsheep_marl.envs.rendering import MARGIN, SCREEN_SIZE
from dogsheep_marl.params import GameParams

# Found, not imported: importing pygame here would leak into other tests' process.
needs_pygame = pytest.mark.skipif(importlib.util.find_spec("pygame") is None, reason="pygame-ce is not installed")

CENTRE = SCREEN_SIZE / 2
SCALE = (SCREEN_SIZE / 2 - MARGIN) / GameParams().radius  # pixels per unit at the default radius


@pytest.fixture(autouse=True)
def headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")


def run_python(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter, headless; fail with its stderr."""
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "PYGAME_HIDE_SUPPORT_PROMPT": "1"}
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env, timeout=60
    )
    assert done.returncode == 0, done.stderr
    return done


def make_env(options=None, **params):
    """An rgb_array env reset to ``options`` (a fixed start) or seed 0."""
    env = dogsheep_v0.parallel_env(render_mode="rgb_array", **params)
    env.reset(seed=0, options=options)
    return env


def pixels_of(frame, colour):
    """``(rows, cols)`` of the pixels that have exactly ``colour``."""
    return np.nonzero(np.all(frame == np.array(colour, np.uint8), axis=-1))


def centroid(frame, colour):
    rows, cols = pixels_of(frame, colour)
    assert rows.size > 0, f"no pixel of colour {colour}"
    return cols.mean(), rows.mean()  # (x, y) in pixels


def world_to_pixels(r, angle):
    """Where the maths convention puts a world point: x right, y up."""
    return CENTRE + SCALE * r * math.cos(angle), CENTRE - SCALE * r * math.sin(angle)


@needs_pygame
def test_rgb_array_is_an_h_w_3_uint8_picture():
    frame = make_env().render()
    assert frame.shape == (SCREEN_SIZE, SCREEN_SIZE, 3)
    assert frame.dtype == np.uint8
    assert frame.flags["C_CONTIGUOUS"]


@needs_pygame
@pytest.mark.parametrize("sheep_theta, dog_theta", [(math.pi / 2, 0.0), (-3 * math.pi / 4, 2.0), (0.3, -math.pi / 2)])
def test_agents_are_drawn_where_the_maths_convention_puts_them(sheep_theta, dog_theta):
    """x to the right, y up, angles counter-clockwise: θ = π/2 is at the top."""
    rs = 80.0
    frame = make_env({"sheep_r": rs, "sheep_theta": sheep_theta, "dog_theta": dog_theta}).render()
    sx, sy = centroid(frame, rendering.SHEEP)
    dx, dy = centroid(frame, rendering.DOG)
    assert (sx, sy) == pytest.approx(world_to_pixels(rs, sheep_theta), abs=1.0)
    assert (dx, dy) == pytest.approx(world_to_pixels(GameParams().radius, dog_theta), abs=1.0)


@needs_pygame
def test_capture_ring_surrounds_the_sheep_at_the_capture_distance():
    rs, theta = 60.0, 1.0
    frame = make_env({"sheep_r": rs, "sheep_theta": theta, "dog_theta": -2.0}).render()
    rows, cols = pixels_of(frame, rendering.CAPTURE_RING)
    sx, sy = world_to_pixels(rs, theta)
    distance = np.hypot(cols - sx, rows - sy)
    assert distance.size > 20
    assert np.all(np.abs(distance - SCALE * GameParams().capture_distance) <= 1.5)


def r0_circle_distances(frame):
    """Distances from the centre of the r0 circle's pixels inside the disk
    (the antialiased status line may share its grey)."""
    rows, cols = pixels_of(frame, rendering.R0_CIRCLE)
    distance = np.hypot(cols - CENTRE, rows - CENTRE)
    return distance[distance < SCALE * GameParams().radius]


@needs_pygame
def test_r0_circle_is_drawn_at_r_over_eta_and_only_when_inside_the_circle():
    distance = r0_circle_distances(make_env(speed_ratio=2.5).render())
    assert distance.size > 100
    assert np.all(np.abs(distance - SCALE * GameParams().radius / 2.5) <= 1.5)
    # η < 1 (allowed without the time-out reward): r0 lies outside the circle.
    assert r0_circle_distances(make_env(speed_ratio=0.8, timeout_reward=False).render()).size == 0


@needs_pygame
def test_frames_follow_the_agents_and_trails_restart_on_reset():
    start = {"sheep_r": 20.0, "sheep_theta": 0.0, "dog_theta": math.pi}
    env = make_env(start, sheep_action="continuous")
    first = env.render()
    assert pixels_of(first, rendering.SHEEP_TRAIL)[0].size == 0
    for _ in range(10):  # the sheep runs straight out along +x, the dog counter-clockwise
        env.step({DOG: np.array([1.0], np.float32), SHEEP: np.array([0.0], np.float32)})
    later = env.render()
    assert not np.array_equal(first, later)
    (x0, y0), (x1, y1) = centroid(first, rendering.SHEEP), centroid(later, rendering.SHEEP)
    assert x1 - x0 == pytest.approx(SCALE * 10 * GameParams().sheep_speed, abs=1.0)
    assert y1 == pytest.approx(y0, abs=0.5)
    # Counter-clockwise from θ = π on screen is downwards (y flipped).
    assert centroid(later, rendering.DOG)[1] > centroid(first, rendering.DOG)[1]
    assert pixels_of(later, rendering.SHEEP_TRAIL)[0].size > 0
    assert pixels_of(later, rendering.DOG_TRAIL)[0].size > 0
    env.reset(options=start)
    assert np.array_equal(env.render(), first)


@needs_pygame
def test_drawing_only_reads_the_state():
    env = make_env()
    before = (env.rs, env.theta_s, env.theta_d, env.t, env.r_birth, env.last_outcome)
    env.render()
    env.render()
    assert (env.rs, env.theta_s, env.theta_d, env.t, env.r_birth, env.last_outcome) == before


@needs_pygame
def test_status_line_is_drawn_and_its_absence_without_a_font_is_harmless(monkeypatch):
    import pygame

    corner = (slice(0, 24), slice(0, 200))
    with_font = make_env().render()
    assert np.any(with_font[corner] != rendering.BACKGROUND)

    def no_font():
        raise pygame.error("font module unavailable")

    monkeypatch.setattr(pygame.font, "init", no_font)
    without_font = make_env().render()
    assert np.all(without_font[corner] == rendering.BACKGROUND)


@pytest.mark.parametrize("make", [
    lambda: dogsheep_v0.parallel_env(render_mode="rgb"),
    lambda: rendering.Renderer(GameParams(), "ansi", 20),
])
def test_invalid_render_mode_is_a_value_error(make):
    with pytest.raises(ValueError, match="render_mode"):
        make()


def test_no_pygame_without_a_render_mode():
    run_python("""
        import sys
        import warnings
        from dogsheep_marl import dogsheep_v0
        from dogsheep_marl.envs import single_agent
        from dogsheep_marl.policies import ScriptedDog
        env = dogsheep_v0.parallel_env()
        obs, _ = env.reset(seed=0)
        env.step({"dog_0": ScriptedDog()(obs["dog_0"][None])[0], "sheep_0": 1})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert env.render() is None
        view = single_agent.SheepVsDog()
        view.reset(seed=0)
        view.step(0)
        view.render()
        env.close()
        view.close()
        assert "pygame" not in sys.modules, "pygame was imported"
    """)


def test_missing_pygame_says_how_to_install_it():
    run_python("""
        import sys
        sys.modules["pygame"] = None  # makes `import pygame` fail
        from gymnasium.error import DependencyNotInstalled
        from dogsheep_marl import dogsheep_v0
        env = dogsheep_v0.parallel_env(render_mode="rgb_array")
        env.reset(seed=0)
        try:
            env.render()
        except DependencyNotInstalled as e:
            assert 'pip install "dogsheep-marl[render]"' in str(e), e
        else:
            raise AssertionError("render() without pygame did not fail")
    """)


@needs_pygame
def test_human_mode_shows_the_picture_in_a_window_at_render_fps():
    run_python("""
        import time
        import numpy as np
        import pygame
        from dogsheep_marl import dogsheep_v0
        start = {"sheep_r": 30.0, "sheep_theta": 0.5, "dog_theta": 2.0}
        human = dogsheep_v0.parallel_env(render_mode="human", sheep_action="continuous")
        twin = dogsheep_v0.parallel_env(render_mode="rgb_array", sheep_action="continuous")
        for env in (human, twin):
            env.reset(options=start)
        assert human.render() is None  # trails start at the first render()
        twin.render()
        window = pygame.display.get_surface()
        assert window.get_size() == (600, 600)
        t0 = time.perf_counter()
        for _ in range(5):  # in human mode, each step redraws the window
            for env in (human, twin):
                env.step({"dog_0": np.array([0.5], np.float32), "sheep_0": np.array([0.2], np.float32)})
        elapsed = time.perf_counter() - t0
        fps = human.metadata["render_fps"]
        assert elapsed >= 0.8 * 5 / fps, elapsed
        shown = np.transpose(pygame.surfarray.array3d(window), (1, 0, 2))
        assert np.array_equal(shown, twin.render())
        human.close()
        assert not pygame.display.get_init()
        human.close()  # closing twice is allowed
    """)
