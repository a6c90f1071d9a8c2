"""The window of ``dogsheep play``: the picture, the keyboard and the mouse.

The game itself is :mod:`dogsheep_marl.play` (a :class:`~dogsheep_marl.play.Match`
stepped with the person's :class:`~dogsheep_marl.play.Controls`); this module
only reads events into controls and draws. The picture is the environment's
own (:class:`~dogsheep_marl.envs.rendering.Renderer`: the circle, ``r0``
dashed, both agents, their trails, a line of text), with, on its background:

- the **escape set** shaded pale green: the positions from which the sheep
  escapes with the dog where it is and the person's side played by the oracle
  (:func:`~dogsheep_marl.play.escapable_at`, computed once at every pixel
  with the dog at angle 0 and turned with the dog);
- the oracle's **margin now**, in the panel of text on the right (with the keys);
- at the end, the oracle's game from the same start
  (:func:`~dogsheep_marl.play.oracle_replay`), replayed over the person's
  path: the oracle's sheep path in green, its sheep and dog as green rings.

Keys are tracked from the events (``KEYDOWN``/``KEYUP``), not from
``pygame.key.get_pressed``, so a key tapped between two steps still counts for
one step and synthetic events (``pygame.event.post``) drive it like real ones.
One frame is one step of the game; :meth:`PlayWindow.run` paces them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .envs.rendering import BACKGROUND, SCREEN_SIZE, TEXT, Renderer, make_font, import_pygame
from .errors import ConfigError
from .play import Controls, Match, Oracle, describe_end, escapable_at, oracle_replay
from .recording import save_gif

ESCAPE_SET = (214, 240, 214)
ORACLE_SHEEP = (20, 150, 60)
ORACLE_DOG = (10, 90, 40)
REPLAY_STEPS_PER_FRAME = 3
IDLE_FPS = 30  # frames per second while no game runs (waiting, paused, over)
PANEL_WIDTH = 360  # pixels of text right of the game's picture
WINDOW_SIZE = (SCREEN_SIZE + PANEL_WIDTH, SCREEN_SIZE)
LINE_HEIGHT = 20
SWATCH = 14  # pixels per side of the panel's colour keys

READY, PLAYING, PAUSED, REPLAY, OVER = "ready", "playing", "paused", "replay", "over"
KEYS_HELP = {
    "sheep": ["<- or A: run counter-clockwise round", "  the centre; -> or D: clockwise;",
              "  neither: straight out", "Shift: half the turn",
              "mouse button held: run for the pointer", "  (never back towards the centre)"],
    "dog": ["<- or A: run counter-clockwise;", "  -> or D: clockwise; neither: stand", "Shift: half speed",
            "mouse button held: run for the", "  pointer's angle (eq. 11)"],
}
GAME_KEYS = ["P or Space: pause", "R or Enter: a new game", "Esc or Q: quit"]
LEGEND = [(ESCAPE_SET, "escape set, the dog where it is"), (ORACLE_SHEEP, "the oracle's game (at the end)")]


class PlayWindow:
    """A person plays ``role`` against ``opponent`` (named ``opponent_name``
    on screen) in a pygame window, with the ``oracle``'s escape set, margin
    and replay. ``record``: a ``.gif`` path each finished game is written to
    (later games numbered: ``game-2.gif``, ...). ``start`` fixes the first
    game's start; each new game (R) draws the next seed's."""

    def __init__(self, role: str, opponent, opponent_name: str, oracle: Oracle, params, seed: int = 0,
                 steps_per_second: float = 12.0, record: str | None = None, start=None, say=print):
        self.pygame = import_pygame()
        self.role, self.opponent, self.opponent_name, self.oracle = role, opponent, opponent_name, oracle
        self.params, self.steps_per_second, self.record, self.say = params, steps_per_second, record, say
        self.renderer = Renderer(params, "rgb_array", render_fps=round(steps_per_second))
        self.font = make_font(self.pygame)
        self.window = None
        self.games = 0
        self._escape_set = self._escape_set_picture()
        self.new_game(seed, start)

    # -- the game ----------------------------------------------------------------------------
    def new_game(self, seed: int, start=None):
        """A fresh match from ``start`` (or seed ``seed``'s), waiting for the first input;
        the game before it is written first if it was recorded and left before its end."""
        if self.games:
            self._save()
        self.seed = seed
        self.match = Match(self.role, self.opponent, self.params, start=start, seed=seed)
        self.renderer.reset(self.match.env)
        self.replay, self.replay_shown = None, 0
        self.phase = READY
        self.frames = []
        self.games += 1
        self._held, self._tapped, self._shift, self._pointer = set(), set(), False, None

    def controls(self) -> Controls:
        """The person's input now: keys held or tapped since the last step, the pointer while a button is held."""
        keys = self._held | self._tapped
        return Controls("ccw" in keys, "cw" in keys, self._shift,
                        None if self._pointer is None else self.to_world(*self._pointer))

    def handle(self, event) -> bool:
        """Apply one pygame event; ``False`` when it asks to quit."""
        pg = self.pygame
        if event.type == pg.QUIT:
            return False
        if event.type in (pg.KEYDOWN, pg.KEYUP):
            down = event.type == pg.KEYDOWN
            side = {pg.K_LEFT: "ccw", pg.K_a: "ccw", pg.K_RIGHT: "cw", pg.K_d: "cw"}.get(event.key)
            if side is not None and down:
                self._held.add(side)
                self._tapped.add(side)
            elif side is not None:
                self._held.discard(side)
            elif event.key in (pg.K_LSHIFT, pg.K_RSHIFT):
                self._shift = down
            elif down and event.key in (pg.K_ESCAPE, pg.K_q):
                return False
            elif down and event.key in (pg.K_r, pg.K_RETURN):
                self.new_game(self.seed + 1)
            elif down and event.key in (pg.K_p, pg.K_SPACE):
                self.phase = {PLAYING: PAUSED, PAUSED: PLAYING}.get(self.phase, self.phase)
        elif event.type == pg.MOUSEBUTTONDOWN:
            self._pointer = event.pos
        elif event.type == pg.MOUSEBUTTONUP:
            self._pointer = None
        elif event.type == pg.MOUSEMOTION and self._pointer is not None:
            self._pointer = event.pos
        return True

    def frame(self) -> bool:
        """Read the events, advance the game one step (or the replay a few),
        draw; ``False`` once the person asks to quit."""
        for event in self.pygame.event.get():
            if not self.handle(event):
                return False
        controls = self.controls()
        if self.phase == READY and controls.steering:
            if self.record:
                self.frames.append(self.draw())  # the start
            self.phase = PLAYING
        if self.phase == PLAYING:
            self.match.step_with(controls)
            self._tapped.clear()
            self.renderer.record(self.match.env)
            if self.match.done:
                self.replay, self.replay_shown, self.phase = oracle_replay(self.oracle, self.match), 1, REPLAY
        elif self.phase == REPLAY:
            self.replay_shown = min(len(self.replay.states), self.replay_shown + REPLAY_STEPS_PER_FRAME)
        picture = self.draw()
        if self.record and self.phase in (PLAYING, REPLAY):
            self.frames.append(picture)
        if self.phase == REPLAY and self.replay_shown == len(self.replay.states):
            self.phase = OVER
            self._save()
        return True

    def run(self):
        """Open the window and play until the person quits."""
        self.open()
        clock = self.pygame.time.Clock()
        try:
            while self.frame():
                clock.tick(self.steps_per_second if self.phase in (PLAYING, REPLAY) else IDLE_FPS)
        finally:
            self._save()  # a game left before its end, as far as it went
            self.close()

    def _save(self):
        """Write the recorded frames of the game, if it has any steps not yet written."""
        if self.record and self.frames and self.match.steps:
            path = Path(self.record)
            if self.games > 1:
                path = path.with_name(f"{path.stem}-{self.games}{path.suffix}")
            save_gif(self.frames, str(path), fps=round(self.steps_per_second))
            self.say(f"wrote {path}: {len(self.frames)} frames (you: {describe_end(self.match)})")
            self.frames = []

    # -- the window --------------------------------------------------------------------------
    def open(self):
        """Open the window (:func:`check_display` says why it cannot)."""
        check_display()
        try:
            self.window = self.pygame.display.set_mode(WINDOW_SIZE)
        except self.pygame.error as err:
            raise _no_display(err) from None
        self.pygame.display.set_caption(f"dogsheep play: you are the {self.role}")

    def close(self):
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None

    def to_world(self, px: float, py: float) -> tuple[float, float]:
        """The world point under pixel ``(px, py)`` (the inverse of ``Renderer.to_screen``)."""
        centre = SCREEN_SIZE / 2
        return (px - centre) / self.renderer.scale, (centre - py) / self.renderer.scale

    def _escape_set_picture(self):
        """The escape set with the dog at angle 0, pale green on the background, one
        pixel per pixel (its centre); :meth:`draw` turns it to the dog's angle. The set
        turns with the dog (the game is the same under rotating the whole picture, so
        the margin depends on ``Δθ`` only), so it is computed once, when the window is made."""
        pixels = np.arange(SCREEN_SIZE) + 0.5
        x, y = self.to_world(pixels[None, :], pixels[:, None])
        picture = np.full((SCREEN_SIZE, SCREEN_SIZE, 3), BACKGROUND, np.uint8)
        picture[escapable_at(self.oracle.tables, x, y, 0.0)] = ESCAPE_SET
        return self.pygame.image.frombuffer(picture.tobytes(), (SCREEN_SIZE, SCREEN_SIZE), "RGB")

    def draw(self) -> np.ndarray:
        """Draw the window's picture (in the window, if open) and return it, ``(H, W, 3)``
        uint8: left, the escape set turned to the dog's angle under the renderer's
        picture (whose background is see-through), then the oracle's replay; right,
        the panel of text."""
        pg, match = self.pygame, self.match
        rendered = pg.image.frombuffer(self.renderer.draw(match.env).tobytes(), (SCREEN_SIZE, SCREEN_SIZE), "RGB")
        rendered.set_colorkey(BACKGROUND)
        game = pg.Surface((SCREEN_SIZE, SCREEN_SIZE))
        game.fill(BACKGROUND)
        # pygame turns counter-clockwise on the screen, as a positive angle turns in the world.
        shading = pg.transform.rotate(self._escape_set, math.degrees(match.env.theta_d))
        game.blit(shading, shading.get_rect(center=(SCREEN_SIZE // 2, SCREEN_SIZE // 2)))
        game.blit(rendered, (0, 0))
        if self.replay is not None:
            self._draw_replay(game)
        surface = pg.Surface(WINDOW_SIZE)
        surface.fill(BACKGROUND)
        surface.blit(game, (0, 0))
        pg.draw.line(surface, TEXT, (SCREEN_SIZE, 0), (SCREEN_SIZE, SCREEN_SIZE), 1)
        if self.font is not None:
            self._draw_panel(surface)
        if self.window is not None:
            self.window.blit(surface, (0, 0))
            pg.display.flip()
        width, height = WINDOW_SIZE
        return np.frombuffer(pg.image.tobytes(surface, "RGB"), np.uint8).reshape(height, width, 3).copy()

    def _draw_replay(self, game):
        pg, r = self.pygame, self.renderer
        states = self.replay.states[:self.replay_shown]
        path = [r.to_screen(rs * math.cos(ts), rs * math.sin(ts)) for rs, ts, _ in states]
        if len(path) >= 2:
            pg.draw.lines(game, ORACLE_SHEEP, False, path, 3)
        td = states[-1][2]
        pg.draw.circle(game, ORACLE_SHEEP, path[-1], 7, 2)
        pg.draw.circle(game, ORACLE_DOG, r.to_screen(self.params.radius * math.cos(td),
                                                     self.params.radius * math.sin(td)), 9, 3)

    def _draw_panel(self, surface):
        left, y = SCREEN_SIZE + 12, 10
        for line in self._lines():
            if line:
                surface.blit(self.font.render(line, True, TEXT), (left, y))
            y += LINE_HEIGHT
        for colour, label in LEGEND:
            self.pygame.draw.rect(surface, colour, (left, y + 2, SWATCH, SWATCH))
            surface.blit(self.font.render(label, True, TEXT), (left + SWATCH + 8, y))
            y += LINE_HEIGHT

    def _lines(self) -> list[str]:
        """The panel's text: who plays whom, the oracle's margin now (at the start,
        once the game is over), the keys or the result."""
        match, oracle = self.match, self.oracle
        rs, ts, td = match.start if match.done else match.state
        margin = oracle.margin(rs, ts, td)
        if self.role == "sheep":
            verdict = ["escapable: the oracle gets out"] if margin > 0 else ["not escapable: the dog catches",
                                                                             "  even the oracle"]
        else:
            verdict = ["the sheep gets out whatever you do"] if margin > 0 else ["you can catch it"]
        lines = [f"You are the {self.role}, against", f"  {self.opponent_name}.", "",
                 f"Oracle's margin {'at the start' if match.done else 'now'}: {margin:+.1f}",
                 *(f"  {line}" for line in verdict), ""]
        if self.phase in (REPLAY, OVER):
            lines += [f"You: {describe_end(match)}.", "The oracle, in green:", f"  {describe_end(self.replay)}."]
        elif self.phase == PAUSED:
            lines += ["Paused."]
        else:
            lines += (["Steer to start."] if self.phase == READY else []) + KEYS_HELP[self.role]
        return lines + [""] + GAME_KEYS + [""]


HEADLESS_DRIVERS = ("offscreen", "dummy")  # SDL's video drivers that show nothing


def check_display():
    """Start pygame's display, or raise a :class:`ConfigError` saying there is
    none to open the window on (checked before the oracle is solved). Where no
    display is found SDL falls back to a driver that draws off-screen: a window
    nobody could see or steer, refused too."""
    pygame = import_pygame()
    try:
        pygame.display.init()
    except pygame.error as err:
        raise _no_display(err) from None
    if pygame.display.get_driver() in HEADLESS_DRIVERS:
        driver = pygame.display.get_driver()
        pygame.display.quit()
        raise _no_display(f"only its {driver!r} video driver, which shows nothing")


def _no_display(err) -> ConfigError:
    return ConfigError(f"no display to open the play window on (pygame: {err}); run dogsheep play on a machine "
                       "with a desktop, or over ssh -X from one")
