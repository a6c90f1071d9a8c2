"""``dogsheep play``: the person's keys and mouse as the rules' actions, the
oracle's escape set, margin and replay, the command line's input, and a short
game played with synthetic key events in a real window under Xvfb, checked on
a screenshot of the X display and against the rules.

The window tests skip, saying why, where Xvfb is missing or cannot start
(``.ci/run`` installs it in CI). Every oracle here is solved at the coarse
resolution, in the session's oracle cache.
"""

from __future__ import annotations

import importlib.util
import math
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from dogsheep_marl import cli, rules
from dogsheep_marl.analysis.oracle import BestDog, DogResponseSolution, solve, solve_best_dog
from dogsheep_marl.evaluation import play
from dogsheep_marl.ops import NUMPY, SCALAR
from dogsheep_marl.params import GameParams
from dogsheep_marl.play import (Controls, Match, escapable_at, oracle_replay, person_action, solve_oracle,
                                wanted_deflection)
from dogsheep_marl.policies import ScriptedDog, TangentSheep
from dogsheep_marl.rules import Outcome

torch.set_num_threads(1)
needs_pygame = pytest.mark.skipif(importlib.util.find_spec("pygame") is None, reason="pygame-ce is not installed")

ETA3 = GameParams(speed_ratio=3.0, sheep_action="continuous")
HALF_PI = math.pi / 2
CCW, CW, NONE = Controls(counter_clockwise=True), Controls(clockwise=True), Controls()


@pytest.fixture(scope="module")
def eta3_oracle():
    """The person as the sheep against eq. 11 at η = 3."""
    return solve_oracle("sheep", ScriptedDog(ETA3), ETA3, "coarse")


def by_the_rules(start, deflections, params):
    """The states ``(rs, θs, θd)`` of a game from ``start`` with the sheep's
    deflections given and the scripted dog, stepped by :func:`rules.step`
    alone (the dog reads the float32 observation, as it does in the env)."""
    dog = ScriptedDog(params)
    rs, ts, td = start
    t, states = 0, [start]
    for delta in deflections:
        obs = np.array(rules.observation(rs, rules.relative_angle(ts, td, SCALAR), t, start[0], params, SCALAR),
                       np.float32)
        s = float(rules.dog_arc_fraction(float(dog(obs[None])[0, 0]), params, SCALAR))
        rs, ts, td, t, code, _ = rules.step(rs, ts, td, t, start[0], delta, s, params, SCALAR)
        states.append((rs, ts, td))
        if code:
            break
    return states


# -- the person's input as actions -------------------------------------------------------------
@pytest.mark.parametrize("sheep_action, expected", [
    ("continuous", {CCW: 1.0, CW: -1.0, NONE: 0.0, Controls(True, True): 0.0, Controls(True, gentle=True): 0.5}),
    ("attenuated", {CCW: 1, CW: 0}),
    ("discrete", {CCW: 180, CW: 0, NONE: 90}),
])
def test_keys_turn_the_sheep_counter_clockwise_or_clockwise_or_run_it_straight_out(sheep_action, expected):
    params = GameParams(sheep_action=sheep_action, n_deflections=181)
    for controls, action in expected.items():
        got = person_action("sheep", controls, 80.0, 0.3, 2.0, params)
        assert np.asarray(got).item() == action, (controls, got)
    # ← is the full counter-clockwise deflection of the rules, +π/2.
    delta = rules.sheep_deflection(np.asarray(person_action("sheep", CCW, 80.0, 0.3, 2.0, ETA3)).item(), 80.0,
                                   rules.relative_angle(0.3, 2.0, SCALAR), ETA3, SCALAR)
    assert delta == pytest.approx(HALF_PI)


def test_the_mouse_heads_the_sheep_for_the_pointer_but_never_back_inwards():
    rs, ts = 100.0, 0.0  # the sheep at (100, 0)
    assert wanted_deflection(Controls(pointer=(190.0, 0.0)), rs, ts) == pytest.approx(0.0)
    assert wanted_deflection(Controls(pointer=(150.0, 50.0)), rs, ts) == pytest.approx(math.pi / 4)
    assert wanted_deflection(Controls(pointer=(150.0, -50.0)), rs, ts) == pytest.approx(-math.pi / 4)
    assert wanted_deflection(Controls(pointer=(100.0, 50.0)), rs, ts) == pytest.approx(HALF_PI)
    assert wanted_deflection(Controls(pointer=(60.0, -5.0)), rs, ts) == pytest.approx(-HALF_PI)  # inwards: clipped
    # The step the rules take with it brings the sheep nearer the pointer.
    pointer = (150.0, 50.0)
    r1, t1 = rules.move_sheep(rs, ts, wanted_deflection(Controls(pointer=pointer), rs, ts), ETA3, SCALAR)
    assert math.dist((r1 * math.cos(t1), r1 * math.sin(t1)), pointer) < math.dist((rs, 0.0), pointer) - 0.99 * ETA3.sheep_speed


def test_keys_and_mouse_run_the_dog_along_the_circle():
    params, discrete = GameParams(), GameParams(dog_action="discrete")
    for controls, s, code in ((CCW, 1.0, 1), (CW, -1.0, 2), (NONE, 0.0, 0), (Controls(clockwise=True, gentle=True), -0.5, 2)):
        assert person_action("dog", controls, 50.0, 0.0, 1.0, params).tolist() == [s]
        assert person_action("dog", controls, 50.0, 0.0, 1.0, discrete) == code
    # The mouse: eq. 11 with the pointer as its target, R·Δθ/Vd clipped to [-1, 1].
    theta_d = 1.0
    near = (300 * math.cos(theta_d + 0.04), 300 * math.sin(theta_d + 0.04))
    assert person_action("dog", Controls(pointer=near), 50.0, 0.0, theta_d, params)[0] == pytest.approx(0.04 * 200 / 16)
    behind = (math.cos(theta_d - 2.0), math.sin(theta_d - 2.0))
    assert person_action("dog", Controls(pointer=behind), 50.0, 0.0, theta_d, params)[0] == -1.0
    assert person_action("dog", Controls(pointer=behind), 50.0, 0.0, theta_d, discrete) == 2


def test_a_match_steered_by_controls_is_the_game_of_the_rules():
    start = (60.0, 0.5, -2.0)
    match = Match("sheep", ScriptedDog(ETA3), ETA3, start=start)
    schedule = [CCW] * 8 + [CW] * 4 + [Controls(counter_clockwise=True, gentle=True)] * 3
    for controls in schedule:
        match.step_with(controls)
    while not match.done:
        match.step_with(NONE)
    deflections = [HALF_PI] * 8 + [-HALF_PI] * 4 + [HALF_PI / 2] * 3 + [0.0] * (match.steps - len(schedule))
    np.testing.assert_allclose(match.states, by_the_rules(start, deflections, ETA3), rtol=0, atol=1e-6)
    assert match.outcome in (Outcome.CAPTURED, Outcome.ESCAPED)


# -- the oracle: escape set, margin, replay ------------------------------------------------------
def test_the_escape_set_is_the_margins_sign_with_the_dog_where_it_is(eta3_oracle):
    tables = eta3_oracle.tables
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-210, 210, (2, 4000))
    theta_d = 2.2
    got = escapable_at(tables, x, y, theta_d)
    rs = np.hypot(x, y)
    inside = rs < ETA3.radius
    assert not got[~inside].any()
    dtheta = rules.relative_angle(np.arctan2(y, x), theta_d, NUMPY)
    np.testing.assert_array_equal(got[inside], tables.value(rs[inside], dtheta[inside]) > 0)
    assert 0.2 < got[inside].mean() < 0.95  # a region, not everything or nothing
    # It turns with the dog: the same set, rotated by the dog's move.
    turn = 0.7
    xr, yr = x * math.cos(turn) - y * math.sin(turn), x * math.sin(turn) + y * math.cos(turn)
    assert np.mean(escapable_at(tables, xr, yr, theta_d + turn) == got) > 0.999
    # And it depends on where the dog is.
    assert np.mean(escapable_at(tables, x, y, theta_d + math.pi) != got) > 0.1


def test_the_oracle_replay_is_the_oracle_from_the_same_start_and_the_margin_predicts_it(eta3_oracle):
    dog = ScriptedDog(ETA3)
    for seed in range(6):
        match = Match("sheep", dog, ETA3, seed=seed)
        while not match.done:
            match.step_with(CW)
        replay = oracle_replay(eta3_oracle, match)
        assert replay.start == match.start
        rs, ts, td = (np.array([v]) for v in match.start)
        expected = play(eta3_oracle.player, dog, ETA3, (rs, ts, td))
        assert (replay.outcome, replay.steps) == (expected["outcome"][0], expected["length"][0])
        margin = eta3_oracle.margin(*match.start)
        if abs(margin) > 5:
            assert (margin > 0) == (replay.outcome == Outcome.ESCAPED), (seed, margin, replay.outcome)


def test_the_oracle_plays_the_persons_side_against_each_kind_of_opponent():
    params = GameParams(speed_ratio=2.0, sheep_action="attenuated")
    best = solve_best_dog(params, resolution="coarse").dog_policy()
    assert isinstance(best, BestDog)
    assert solve_oracle("sheep", best, params, "coarse").tables is best.solution  # the min-max dog's own solve
    scripted = solve_oracle("sheep", ScriptedDog(params), params, "coarse")
    assert scripted.tables.key == solve(params, resolution="coarse").key
    as_dog = solve_oracle("dog", TangentSheep(params), params, "coarse")
    assert isinstance(as_dog.tables, DogResponseSolution) and as_dog.player.agent == "dog"
    match = Match("dog", TangentSheep(params), params, seed=1)
    replay = oracle_replay(as_dog, match)
    expected = play(TangentSheep(params), as_dog.player, params, tuple(np.array([v]) for v in match.start))
    assert replay.outcome == expected["outcome"][0]


# -- the command line ----------------------------------------------------------------------------
@pytest.mark.parametrize("argv, message", [
    (["--speed-ratio", "-1"], "invalid speed_ratio=-1.0: must be a finite number > 0"),
    (["--steps-per-second", "0"], "invalid --steps-per-second 0.0: must be a finite number > 0"),
    (["--record", "game.mp4"], "invalid --record 'game.mp4': must be a path ending in .gif"),
    (["--dog", "wolf"], "unknown dog 'wolf'; known: ['scripted', 'best', 'checkpoint:PATH']"),
    (["--sheep", "tangent"], "invalid --sheep 'tangent': you play the sheep (--you sheep); name your opponent with --dog"),
    (["--you", "dog", "--dog", "best"], "invalid --dog 'best': you play the dog (--you dog); name your opponent with --sheep"),
    (["--you", "dog", "--sheep", "goat"], "unknown sheep 'goat'; known: ["),
])
def test_bad_input_is_one_line_naming_what_is_wrong_and_what_is_allowed(argv, message, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["play", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(err) == 1, err
    assert err[0].startswith("dogsheep: error: ") and message in err[0], err


def test_an_unknown_side_is_argparses_one_line_error(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["play", "--you", "cow"])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2
    assert "argument --you: invalid choice: 'cow' (choose from" in err[-1] and "sheep" in err[-1] and "dog" in err[-1]


@needs_pygame
@pytest.mark.parametrize("driver", [None, "x11"])
def test_no_display_is_a_clear_error_before_the_oracle_is_solved(driver):
    """Without a display (SDL then falls back to drawing off-screen) or with X11
    asked for and no server, in a fresh interpreter (a failed X11 start stays
    failed in SDL's process)."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    if driver:
        env["SDL_VIDEODRIVER"] = driver
    done = subprocess.run([sys.executable, "-m", "dogsheep_marl", "play", "--speed-ratio", "3.7"],  # a game no
                          capture_output=True, text=True, env=env, timeout=60)  # test solves: seconds if it did
    err = [line for line in done.stderr.splitlines() if line.startswith("dogsheep")]
    assert done.returncode == 2 and len(err) == 1, done.stderr
    assert err[0].startswith("dogsheep: error: no display to open the play window on") and "desktop" in err[0]


# -- a real window under Xvfb --------------------------------------------------------------------
@pytest.fixture(scope="module")
def xvfb():
    """A virtual X display (``:N``) for the module, or a skip saying why there is none."""
    if importlib.util.find_spec("pygame") is None:
        pytest.skip("pygame-ce is not installed")
    if shutil.which("Xvfb") is None:
        pytest.skip("no display can be made: Xvfb is not installed (apt-get install xvfb; .ci/run does it in CI)")
    read, write = os.pipe()
    server = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1024x640x24", "-nolisten", "tcp",
                               "-noreset"], pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.close(write)
    # Xvfb writes its display number once it listens, and may write it again later: a
    # write it cannot make is fatal to it, so the pipe stays open while it runs.
    number = os.read(read, 16).decode().strip()
    display = f":{number}"
    try:
        if not number or not _accepts_clients(display):
            server.kill()
            why = server.communicate()[1].decode().strip()[-300:]
            pytest.skip(f"no display can be made: Xvfb did not start ({why})")
        yield display
    finally:
        if server.poll() is None:
            server.terminate()
            server.wait(timeout=10)
        os.close(read)


def _accepts_clients(display: str, seconds: float = 10.0) -> bool:
    """Whether the X server takes a connection within ``seconds``."""
    from PIL import ImageGrab

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            ImageGrab.grab(bbox=(0, 0, 1, 1), xdisplay=display)
            return True
        except OSError:
            time.sleep(0.05)
    return False


@pytest.fixture
def window_env(xvfb, monkeypatch):
    """pygame on the Xvfb display, the window at the screen's top left; the display shut after."""
    from dogsheep_marl.envs.rendering import import_pygame

    monkeypatch.setenv("DISPLAY", xvfb)
    monkeypatch.setenv("SDL_VIDEODRIVER", "x11")
    monkeypatch.setenv("SDL_VIDEO_WINDOW_POS", "0,0")
    pygame = import_pygame()
    yield pygame
    pygame.display.quit()


def key(pygame, kind, code):
    pygame.event.post(pygame.event.Event(kind, key=code, mod=0, unicode="", scancode=0))


def screenshot(display):
    """The window's pixels as the X server shows them, ``(H, W, 3)``."""
    from PIL import ImageGrab

    from dogsheep_marl.play_window import WINDOW_SIZE

    return np.asarray(ImageGrab.grab(bbox=(0, 0, *WINDOW_SIZE), xdisplay=display).convert("RGB"))


def pixels_of(picture, colour):
    return np.nonzero(np.all(picture == np.array(colour, np.uint8), axis=-1))


def test_a_game_played_with_keys_in_a_real_window(window_env, xvfb, eta3_oracle, tmp_path):
    pygame = window_env
    from dogsheep_marl.envs import rendering
    from dogsheep_marl.play_window import ESCAPE_SET, ORACLE_SHEEP, REPLAY_STEPS_PER_FRAME, WINDOW_SIZE, PlayWindow

    start, turning = (90.0, 0.0, 2.5), 6
    gif = tmp_path / "game.gif"
    window = PlayWindow("sheep", ScriptedDog(ETA3), "the scripted dog", eta3_oracle, ETA3, start=start,
                        record=str(gif), say=lambda line: None)
    window.open()
    window.frame()
    assert window.match.steps == 0  # it waits for the first key
    key(pygame, pygame.KEYDOWN, pygame.K_LEFT)
    for _ in range(turning):
        window.frame()
    key(pygame, pygame.KEYUP, pygame.K_LEFT)
    for _ in range(4):
        window.frame()
    assert window.match.steps == turning + 4

    # What the X display shows: the circle, both agents, the escape set with the dog where it is.
    shot, renderer = screenshot(xvfb), window.renderer
    np.testing.assert_array_equal(shot, window.draw())  # the window shows what it drew
    shot = shot[:, :rendering.SCREEN_SIZE]  # the game's picture, left of the panel
    rs, ts, td = window.match.state
    centre, radius_px = rendering.SCREEN_SIZE / 2, renderer.scale * ETA3.radius
    # The circle: dark at every angle, where the dog and its trail do not cover it; the
    # rows of text are left out.
    covering = {rendering.BOUNDARY, rendering.DOG, rendering.DOG_TRAIL}
    seen = []
    for a in np.linspace(0, 2 * np.pi, 360, endpoint=False):
        ring = [(round(centre - (radius_px + d) * math.sin(a)), round(centre + (radius_px + d) * math.cos(a)))
                for d in (-2, -1, 0, 1, 2)]
        if 70 < ring[2][0] < rendering.SCREEN_SIZE - 70:
            seen.append(any(tuple(shot[r, c]) in covering for r, c in ring))
    assert len(seen) > 200 and all(seen)
    for colour, (r, a) in ((rendering.DOG, (ETA3.radius, td)), (rendering.SHEEP, (rs, ts))):
        rows, cols = pixels_of(shot, colour)
        assert rows.size > 20, colour
        assert math.dist((cols.mean(), rows.mean()), renderer.to_screen(r * math.cos(a), r * math.sin(a))) < 2.0
    px = np.arange(rendering.SCREEN_SIZE) + 0.5
    x, y = window.to_world(px[None, :], px[:, None])
    truth = escapable_at(eta3_oracle.tables, x, y, td)
    shaded = np.all(shot == np.array(ESCAPE_SET, np.uint8), axis=-1)
    plain = np.all(shot == np.array(rendering.BACKGROUND, np.uint8), axis=-1)
    open_disk = (np.hypot(x, y) < ETA3.radius - 3 / renderer.scale) & (shaded | plain)
    assert 0.1 < shaded[open_disk].mean() < 0.9
    assert np.mean(shaded[open_disk] == truth[open_disk]) > 0.98

    # Played to the end, then the oracle's replay from the same start, drawn in green.
    for _ in range(200):
        if window.phase == "over":
            break
        window.frame()
    assert window.phase == "over"
    match, replay = window.match, window.replay
    assert replay.start == start and replay.done
    deflections = [HALF_PI] * turning + [0.0] * (match.steps - turning)
    np.testing.assert_allclose(match.states, by_the_rules(start, deflections, ETA3), rtol=0, atol=1e-6)
    assert match.states[turning][1] > start[1] + 0.3  # ← ran it counter-clockwise
    assert match.states[-1][1] == pytest.approx(match.states[turning][1], abs=1e-12)  # then straight out
    rows, cols = pixels_of(screenshot(xvfb)[:, :rendering.SCREEN_SIZE], ORACLE_SHEEP)
    assert rows.size > 50
    path = np.array([renderer.to_screen(r * math.cos(a), r * math.sin(a)) for r, a, _ in replay.states])
    nearest = np.min(np.hypot(cols[:, None] - path[None, :, 0], rows[:, None] - path[None, :, 1]), axis=1)
    assert np.percentile(nearest, 95) < 8  # the green pixels lie on the oracle's path (its rings included)

    # The recording: the start, every step, and the replay.
    from PIL import Image

    with Image.open(gif) as image:
        replay_frames = math.ceil((len(replay.states) - 1) / REPLAY_STEPS_PER_FRAME)
        assert image.n_frames == 1 + match.steps + replay_frames
        assert image.size == WINDOW_SIZE


def test_dogsheep_play_speed_ratio_3_from_the_command_line(window_env, tmp_path, monkeypatch, capsys):
    """The command a new user runs, in the window, stepped by a held key and
    quit after a few frames: the game so far is recorded."""
    pygame = window_env
    from dogsheep_marl import play_window

    frames, real_frame = [], play_window.PlayWindow.frame

    def frame(self):
        frames.append(self.match.steps)
        if len(frames) == 1:
            key(pygame, pygame.KEYDOWN, pygame.K_RIGHT)
        if len(frames) == 8:
            pygame.event.post(pygame.event.Event(pygame.QUIT))
        return real_frame(self)

    monkeypatch.setattr(play_window.PlayWindow, "frame", frame)
    gif = tmp_path / "first.gif"
    assert cli.main(["play", "--speed-ratio", "3", "--resolution", "coarse", "--steps-per-second", "60",
                     "--record", str(gif)]) == 0
    assert frames == list(range(8))  # one step a frame until the quit
    assert pygame.display.get_surface() is None  # the window is closed
    out = capsys.readouterr().out
    assert f"wrote {gif}: 8 frames (you: stopped after 7 steps)" in out
    assert gif.exists()

