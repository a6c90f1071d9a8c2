"""Drawing the dog–sheep game with pygame, kept apart from the dynamics.

The :class:`Renderer` only reads the env's state (``rs``, ``theta_s``,
``theta_d``, ``t``, ``last_outcome``); it never changes it. It shows the circle
of radius ``R``, the circle of radius ``r0 = R/η`` (dashed: inside it the sheep
out-turns the dog, paper §4), the dog (red) on the circle, the sheep (blue) with
a ring of the capture distance ``c = dog_size + sheep_size`` around it (the dog
catches the sheep when its centre enters the ring), both trails since the
episode began, and a line of text (step, outcome, η).

Geometry: the world is drawn in the rules' mathematical convention, ``x`` to
the right, ``y`` up, angles counter-clockwise from ``+x``. The screen's ``y``
axis points down, so world points map to pixels as
``(cx + k·x, cy − k·y)``: a counter-clockwise move in the rules is
counter-clockwise on screen, and ``θ = π/2`` is at the top.

pygame (``pygame-ce``) is imported only when a :class:`Renderer` is made, so the
environment runs without it; ``"rgb_array"`` draws on an off-screen surface and
needs no display.
"""

from __future__ import annotations

import math
import os

import numpy as np
from gymnasium.error import DependencyNotInstalled

from ..params import GameParams
from ..rules import Outcome

RENDER_MODES = ("human", "rgb_array")
SCREEN_SIZE = 600  # pixels, square
MARGIN = 24  # pixels between the circle and the edge of the picture
MIN_AGENT_PIXELS = 3  # agents of size 0 stay visible
R0_DASHES = 60

BACKGROUND = (255, 255, 255)
BOUNDARY = (40, 40, 40)
R0_CIRCLE = (160, 160, 160)
DOG = (205, 30, 30)
DOG_TRAIL = (245, 160, 160)
SHEEP = (30, 70, 205)
SHEEP_TRAIL = (160, 180, 245)
CAPTURE_RING = (120, 150, 235)
TEXT = (20, 20, 20)


def import_pygame():
    """pygame, or a :class:`~gymnasium.error.DependencyNotInstalled` that says
    how to install it."""
    # pygame prints a banner on import; it would pollute the CLI's tables and JSON.
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:
        raise DependencyNotInstalled(
            'rendering dogsheep_v0 needs pygame: pip install "dogsheep-marl[render]" (it installs pygame-ce)'
        ) from e
    return pygame


def make_font(pygame):
    """A small font, or ``None`` where pygame's font module is unavailable
    (the picture is then drawn without its line of text)."""
    try:
        pygame.font.init()
        return pygame.font.Font(None, 22)
    except (pygame.error, NotImplementedError, ImportError, OSError):
        return None


def _polar(r: float, angle: float) -> tuple[float, float]:
    return r * math.cos(angle), r * math.sin(angle)


class Renderer:
    """Draws an env's current state and trails, as an RGB array or in a window.

    The env calls :meth:`reset` when an episode starts, :meth:`record` after
    every step, :meth:`draw` from ``render()`` and :meth:`close` from ``close()``.
    """

    def __init__(self, params: GameParams, render_mode: str, render_fps: int):
        if render_mode not in RENDER_MODES:
            raise ValueError(f"invalid render_mode={render_mode!r}: must be one of {list(RENDER_MODES)}")
        self.pygame = import_pygame()
        self.params = params
        self.render_mode = render_mode
        self.render_fps = render_fps
        self.scale = (SCREEN_SIZE / 2 - MARGIN) / params.radius  # pixels per unit
        self.canvas = self.pygame.Surface((SCREEN_SIZE, SCREEN_SIZE))
        self.font = make_font(self.pygame)
        self.window = None
        self.clock = None
        self.dog_trail: list[tuple[float, float]] = []
        self.sheep_trail: list[tuple[float, float]] = []

    # -- what the env calls ------------------------------------------------------------
    def reset(self, env):
        """Start new trails at the env's current positions."""
        self.dog_trail = [_polar(self.params.radius, env.theta_d)]
        self.sheep_trail = [_polar(env.rs, env.theta_s)]

    def record(self, env):
        """Append the env's current positions to the trails."""
        self.dog_trail.append(_polar(self.params.radius, env.theta_d))
        self.sheep_trail.append(_polar(env.rs, env.theta_s))

    def draw(self, env):
        """``"rgb_array"``: the picture as an ``(H, W, 3)`` uint8 array.
        ``"human"``: show it in a window at ``render_fps`` and return ``None``."""
        self._paint(env)
        if self.render_mode == "rgb_array":
            pixels = self.pygame.surfarray.array3d(self.canvas)  # (W, H, 3)
            return np.ascontiguousarray(np.transpose(pixels, (1, 0, 2)))
        if self.window is None:
            self.pygame.display.init()
            self.pygame.display.set_caption("dogsheep_v0")
            self.window = self.pygame.display.set_mode((SCREEN_SIZE, SCREEN_SIZE))
            self.clock = self.pygame.time.Clock()
        self.window.blit(self.canvas, (0, 0))
        self.pygame.event.pump()
        self.pygame.display.flip()
        self.clock.tick(self.render_fps)
        return None

    def close(self):
        """Close the window, if one is open. Only the display is shut down, so
        other renderers in the process keep working."""
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None
            self.clock = None

    # -- the picture -------------------------------------------------------------------
    def to_screen(self, x: float, y: float) -> tuple[int, int]:
        """Pixel coordinates of a world point (``y`` flipped: world ``y`` is up)."""
        centre = SCREEN_SIZE / 2
        return round(centre + self.scale * x), round(centre - self.scale * y)

    def _pixels(self, length: float) -> int:
        return max(MIN_AGENT_PIXELS, round(self.scale * length))

    def _paint(self, env):
        pg, p, canvas = self.pygame, self.params, self.canvas
        centre = self.to_screen(0.0, 0.0)
        canvas.fill(BACKGROUND)
        if p.r0 < p.radius:  # for η ≤ 1 the sheep out-turns the dog everywhere
            self._dashed_circle(p.r0, R0_CIRCLE)
        pg.draw.circle(canvas, BOUNDARY, centre, round(self.scale * p.radius), 2)
        for trail, colour, width in ((self.dog_trail, DOG_TRAIL, 4), (self.sheep_trail, SHEEP_TRAIL, 2)):
            if len(trail) >= 2:
                pg.draw.lines(canvas, colour, False, [self.to_screen(*q) for q in trail], width)
        sheep = self.to_screen(*_polar(env.rs, env.theta_s))
        dog = self.to_screen(*_polar(p.radius, env.theta_d))
        if p.capture_distance > 0:
            pg.draw.circle(canvas, CAPTURE_RING, sheep, round(self.scale * p.capture_distance), 1)
        pg.draw.circle(canvas, SHEEP, sheep, self._pixels(p.sheep_size))
        pg.draw.circle(canvas, DOG, dog, self._pixels(p.dog_size))
        if self.font is not None:
            status = Outcome(int(env.last_outcome)).name.lower()
            line = f"t = {env.t}/{p.max_cycles}   {status}   eta = {p.speed_ratio:g}"
            canvas.blit(self.font.render(line, True, TEXT), (8, 6))

    def _dashed_circle(self, r: float, colour):
        """A circle of radius ``r`` around the centre, as ``R0_DASHES`` dashes."""
        gap = 2 * math.pi / R0_DASHES
        for i in range(R0_DASHES):
            a0 = i * gap
            points = [self.to_screen(*_polar(r, a0 + f * gap / 2)) for f in (0.0, 0.5, 1.0)]
            self.pygame.draw.lines(self.canvas, colour, False, points, 1)
