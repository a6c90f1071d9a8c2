"""A person plays the dog–sheep game (``dogsheep play``): the game logic, apart from its window.

Nothing here imports pygame, so all of it runs and is tested without a display;
:mod:`dogsheep_marl.play_window` draws it and reads the keyboard and mouse.

**The person's input** is a :class:`Controls`: whether "counter-clockwise"
(← or A) and "clockwise" (→ or D) are held, whether Shift is (half the turn or
speed), and where the mouse pointer is while a button is held, in world
coordinates. :func:`person_action` turns it into an action of the person's
side, in the game's action set:

- the **sheep** decides a deflection ``δ`` (docs/rules.md, *Actions*): ← is
  ``+π/2`` (running counter-clockwise round the centre), → is ``−π/2``, none
  is ``0`` (straight out), Shift halves it; with the mouse, the heading
  towards the pointer, as near as ``|δ| ≤ π/2`` allows (the sheep never turns
  back towards the centre). :func:`~dogsheep_marl.policies.deflection_to_action`
  gives the action of the action set nearest it, as for every named sheep;
- the **dog** runs the arc fraction ``s``: ← is ``+1`` (counter-clockwise), →
  is ``−1``, none stands, Shift halves it (the discrete dog has no half step);
  with the mouse, eq. 11 with the pointer as its target, so the dog runs
  towards the pointer's angle and stops on it.

**The oracle** (:func:`solve_oracle`) is the person's side played perfectly
against the same opponent, by :mod:`dogsheep_marl.analysis.oracle`:

- the person is the sheep: the best sheep against the opponent dog
  (:func:`~dogsheep_marl.analysis.oracle.solve`; against the min-max dog,
  its own solution);
- the person is the dog: the best dog against the opponent sheep
  (:func:`~dogsheep_marl.analysis.oracle.solve_dog_response`).

Its margin tables give, in both cases, the sheep's margin when the person's
side plays perfectly from a state: positive, the sheep escapes. Its sign at
every position of the sheep, with the dog where it is, is the **escape set**
the window shades (:func:`escapable_at`); at the end, :func:`oracle_replay`
plays the oracle in the person's place from the same start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import dogsheep_v0, rules
from .analysis.oracle import BestDog, MarginTables, dog_from_policy, solve, solve_dog_response
from .ops import NUMPY, SCALAR
from .params import GameParams
from .policies import HALF_PI, Policy, ScriptedDog, deflection_to_action, scripted_dog_discrete, scripted_dog_fraction
from .rules import Outcome

ROLES = ("sheep", "dog")
GENTLE = 0.5  # the share of the full turn (sheep) or speed (dog) while Shift is held
POINTER_DEAD_ZONE = 1e-9  # a pointer this close to the sheep (units) gives no heading: straight out


@dataclass(frozen=True)
class Controls:
    """The person's input at one step: keys held and the pointer (world
    coordinates, ``None`` unless a mouse button is held)."""

    counter_clockwise: bool = False
    clockwise: bool = False
    gentle: bool = False
    pointer: tuple[float, float] | None = None

    @property
    def steering(self) -> bool:
        """Whether the person asks for anything but the default move (what starts a game)."""
        return self.counter_clockwise or self.clockwise or self.pointer is not None

    def turn(self) -> float:
        """``+1`` counter-clockwise, ``−1`` clockwise, ``0`` for neither or both; halved with Shift."""
        side = int(self.counter_clockwise) - int(self.clockwise)
        return side * (GENTLE if self.gentle else 1.0)


def wanted_deflection(controls: Controls, rs: float, theta_s: float) -> float:
    """The deflection ``δ ∈ [−π/2, π/2]`` the person asks of the sheep at ``(rs, θs)``."""
    if controls.pointer is None:
        return controls.turn() * HALF_PI
    px, py = controls.pointer
    dx, dy = px - rs * math.cos(theta_s), py - rs * math.sin(theta_s)
    if math.hypot(dx, dy) <= POINTER_DEAD_ZONE:
        return 0.0
    return min(HALF_PI, max(-HALF_PI, rules.wrap(math.atan2(dy, dx) - theta_s, SCALAR)))


def sheep_action(controls: Controls, rs: float, theta_s: float, theta_d: float, params: GameParams):
    """The sheep's action (of ``params.sheep_action``) nearest :func:`wanted_deflection`."""
    delta = wanted_deflection(controls, rs, theta_s)
    dtheta = rules.relative_angle(theta_s, theta_d, SCALAR)
    return deflection_to_action(np.array([delta]), np.array([rs]), np.array([dtheta]), params, NUMPY)[0]


def dog_action(controls: Controls, theta_d: float, params: GameParams):
    """The dog's action (of ``params.dog_action``): the keys' arc fraction, or
    eq. 11 towards the pointer's polar angle."""
    if controls.pointer is not None:
        towards = rules.wrap(math.atan2(controls.pointer[1], controls.pointer[0]) - theta_d, SCALAR)
        if params.dog_action == "discrete":
            return int(scripted_dog_discrete(towards, params, SCALAR))
        s = scripted_dog_fraction(towards, params, SCALAR)
    else:
        s = controls.turn()
    if params.dog_action == "discrete":
        return 0 if s == 0 else 1 if s > 0 else 2  # stay, +1, −1 (docs/rules.md)
    return np.array([s], np.float32)


def person_action(role: str, controls: Controls, rs: float, theta_s: float, theta_d: float, params: GameParams):
    """The action of the person's side (``role``) for ``controls`` at the state ``(rs, θs, θd)``."""
    if role == "sheep":
        return sheep_action(controls, rs, theta_s, theta_d, params)
    return dog_action(controls, theta_d, params)


def check_role(role: str) -> str:
    if role not in ROLES:
        raise ValueError(f"invalid role {role!r}: must be one of {list(ROLES)}")
    return role


@dataclass(frozen=True)
class Oracle:
    """The person's side played perfectly against the opponent: ``tables``,
    the sheep's margin (positive: it escapes), and ``player``, that side as a
    policy."""

    role: str
    tables: MarginTables
    player: Policy

    def margin(self, rs: float, theta_s: float, theta_d: float) -> float:
        """The margin (distance units) of the state ``(rs, θs, θd)``; ``rs`` is
        clipped to ``R`` (an escaped sheep's last state lies beyond it)."""
        rs = min(rs, self.tables.params.radius)
        return float(self.tables.value(rs, rules.relative_angle(theta_s, theta_d, SCALAR)))


def solve_oracle(role: str, opponent: Policy, params: GameParams, resolution=None) -> Oracle:
    """The :class:`Oracle` of the person's side ``role`` against ``opponent``
    (module docstring). A dog that reads the time features (a learned one) is
    solved with them frozen at the first step (:func:`dog_from_policy`), and
    so is a sheep (:func:`solve_dog_response`)."""
    if check_role(role) == "dog":
        tables = solve_dog_response(params, opponent, resolution=resolution)
        return Oracle(role, tables, tables.dog_policy())
    if isinstance(opponent, BestDog):
        tables = opponent.solution  # the min-max dog's own solve: the sheep's best response to it
    elif isinstance(opponent, ScriptedDog):
        tables = solve(params, resolution=resolution)
    else:
        tables = solve(params, dog=dog_from_policy(opponent, params), resolution=resolution)
    return Oracle(role, tables, tables.policy())


def escapable_at(tables: MarginTables, x, y, theta_d: float) -> np.ndarray:
    """Whether a sheep standing at the world points ``(x, y)`` escapes with the
    dog at ``θd``: the margin's sign there (``False`` outside the circle)."""
    x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
    rs = np.hypot(x, y)
    inside = rs < tables.params.radius
    out = np.zeros(rs.shape, bool)
    dtheta = rules.relative_angle(np.arctan2(y[inside], x[inside]), theta_d, NUMPY)
    out[inside] = tables.escapable(rs[inside], dtheta)
    return out


class Match:
    """One game: the person's side (``role``) acts through :meth:`step`, the
    ``opponent`` policy through its observations, in a ``dogsheep_v0`` env
    (whose state a :class:`~dogsheep_marl.envs.rendering.Renderer` reads).
    ``start`` fixes ``(rs, θs, θd)``; otherwise ``seed`` draws it. A random
    opponent is seeded with ``seed`` too, so a replay from the same start and
    seed draws the same numbers.

    ``states`` holds every ``(rs, θs, θd)`` from the start, ``actions`` the
    person's side's action at every step; ``outcome`` is the
    :class:`~dogsheep_marl.rules.Outcome` so far."""

    def __init__(self, role: str, opponent: Policy, params: GameParams, start=None, seed: int = 0):
        self.role, self.opponent, self.params, self.seed = check_role(role), opponent, params, seed
        self.env = dogsheep_v0.parallel_env(**params.as_dict())
        options = None if start is None else dict(zip(("sheep_r", "sheep_theta", "dog_theta"), start))
        self._obs, _ = self.env.reset(seed=seed, options=options)
        if hasattr(opponent, "seed"):
            opponent.seed(seed)
        self.states = [self.state]
        self.actions = []
        self.outcome = Outcome.RUNNING

    @property
    def state(self) -> tuple[float, float, float]:
        return self.env.rs, self.env.theta_s, self.env.theta_d

    @property
    def start(self) -> tuple[float, float, float]:
        return self.states[0]

    @property
    def done(self) -> bool:
        return self.outcome != Outcome.RUNNING

    @property
    def steps(self) -> int:
        return len(self.actions)

    def observation(self):
        """The observation both sides see now (float32, 7 features)."""
        return self._obs["sheep_0"]

    def step(self, action) -> Outcome:
        """One step: ``action`` for the person's side, the opponent's from its policy."""
        if self.done:
            raise ValueError("step() on a finished match: start a new one")
        theirs = self.opponent(self._obs["sheep_0"][None])[0]
        ours, other = ("sheep_0", "dog_0") if self.role == "sheep" else ("dog_0", "sheep_0")
        self._obs, _, _, _, infos = self.env.step({ours: action, other: theirs})
        self.actions.append(action)
        self.states.append(self.state)
        self.outcome = Outcome(infos["sheep_0"]["outcome"])
        return self.outcome

    def step_with(self, controls: Controls) -> Outcome:
        """One step with the person's ``controls`` (:func:`person_action`)."""
        return self.step(person_action(self.role, controls, *self.state, self.params))


def oracle_replay(oracle: Oracle, match: Match) -> Match:
    """The oracle in the person's place against the same opponent, from the
    match's start and seed, played to its end."""
    replay = Match(match.role, match.opponent, match.params, start=match.start, seed=match.seed)
    while not replay.done:
        replay.step(oracle.player(replay.observation()[None])[0])
    return replay


def describe_end(match: Match) -> str:
    """``"escaped after 41 steps"``: a match's outcome, in words (``"stopped"`` if it is not over)."""
    return f"{'stopped' if not match.done else match.outcome.name.lower()} after {match.steps} steps"
