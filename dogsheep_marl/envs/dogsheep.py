"""The dog–sheep game as a parallel PettingZoo environment."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .. import rules
from ..actions import dog_action_checker, dog_action_space, sheep_action_checker, sheep_action_space
from ..rules import region
from ..ops import SCALAR
from ..params import PARAM_NAMES, GameParams
from ..rules import Outcome

DOG = "dog_0"
SHEEP = "sheep_0"
AGENTS = (DOG, SHEEP)
START_KEYS = ("sheep_r", "sheep_theta", "dog_theta")


def asks_for_start(options, what: str = "reset options") -> bool:
    """Whether ``options`` fix the start: all of :data:`START_KEYS` (``True``) or
    none of them (``False``, a random start); some but not all, or ``options``
    neither ``None`` nor a mapping, is a :class:`ValueError` naming ``what``."""
    if options is not None and not isinstance(options, Mapping):
        raise ValueError(f"invalid {what}={options!r} (type {type(options).__name__}): must be None or a mapping "
                         f"(e.g. a dict) giving all of {list(START_KEYS)} or none of them")
    present = [k for k in START_KEYS if k in options] if options else []
    if present and len(present) != len(START_KEYS):
        missing = [k for k in START_KEYS if k not in options]
        raise ValueError(f"{what}: {present} given but not {missing}; give all of {list(START_KEYS)} or none")
    return bool(present)


def parse_start(options, radius: float, what: str = "reset options"):
    """The ``(rs, θs, θd)`` that ``reset(options=...)`` (or the argument named
    ``what``) asks for, or ``None`` for a random start (no options, or options
    without the start keys)."""
    if not asks_for_start(options, what):
        return None
    values = []
    for key in START_KEYS:
        v = options[key]
        if isinstance(v, (bool, np.bool_)):
            raise ValueError(f"reset option {key}={v!r} must be a real number, not a bool")
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"reset option {key}={options[key]!r} must be a real number") from None
        if not math.isfinite(v):
            raise ValueError(f"reset option {key}={options[key]!r} must be finite")
        values.append(v)
    if not 0.0 <= values[0] < radius:
        raise ValueError(f"reset option sheep_r={options['sheep_r']!r} must be in [0, radius={radius})")
    return values[0], rules.wrap(values[1], SCALAR), rules.wrap(values[2], SCALAR)


class DogSheepEnv(ParallelEnv):
    """The dog–sheep game (Xu, Zhang, Wang & Dong, 2022) as a parallel env.

    ## Description
    A dog runs on a circle of radius ``R``; a sheep, born inside it, tries to
    get out without being caught. Both act at once every step. The dog is
    faster (``Vd = η·vs``) but bound to the circle; the sheep may never move
    towards the centre. Full rules: ``docs/rules.md``.

    ## Agents and action spaces
    ``dog_0``: ``Box(-1, 1, (1,))``, the arc ``s·Vd`` it runs (positive
    counter-clockwise), or with ``dog_action="discrete"``, ``Discrete(3)``:
    0 stay, 1 counter-clockwise, 2 clockwise at full speed.

    ``sheep_0``: its deflection ``δ`` from the outward radial direction,
    by ``sheep_action``:

    | ``sheep_action`` | space | deflection |
    |---|---|---|
    | ``"attenuated"`` | ``Discrete(2)`` | ``∓θsa``, eq. 19 |
    | ``"fixed"`` | ``Discrete(2)`` | ``∓fixed_deflection`` |
    | ``"discrete"`` | ``Discrete(K)`` | ``−π/2 + k·π/(K−1)`` |
    | ``"continuous"`` | ``Box(-1, 1, (1,))`` | ``(π/2)·a`` |

    An invalid action (out of range, NaN, wrong shape, a bool, a missing or
    unknown agent) raises ``ValueError`` and leaves the state unchanged.

    ## Observation
    Both agents observe the same float32 vector of rotation-invariant features
    ``[rs/R, sin Δθ, cos Δθ, Δθ/π, t/max_cycles, r_birth/R, 1/η]``.
    ``state()`` is ``[rs/R, cos θs, sin θs, cos θd, sin θd, t/max_cycles, r_birth/R, 1/η]``.

    ## Rewards
    Zero-sum. Sheep: +10 on escape, −10 on capture, otherwise the time-out
    reward of eq. 20 if ``timeout_reward``. Dog: the negative.

    ## Starting state
    ``rs ~ U[0, R)`` (``uniform_radius``) or ``R·√U`` (``uniform_area``),
    ``θs, θd ~ U[−π, π)``, drawn in that order from ``reset(seed=...)``'s
    generator. ``reset(options={"sheep_r", "sheep_theta", "dog_theta"})`` or the
    ``start`` argument fixes the start.

    ## Episode end
    After each step, in order: captured (distance ≤ ``dog_size + sheep_size``),
    escaped (``rs ≥ R``), both terminations; truncated at ``t ≥ max_cycles``.
    Each agent's info holds ``outcome`` (0 running, 1 captured, 2 escaped,
    3 truncated), ``t`` and ``birth_region`` (0 M0, 1 M1, 2 Mr∖M1).

    ## Arguments
    Every field of :class:`~dogsheep_marl.params.GameParams` as a keyword
    (``radius=200, dog_speed=16, speed_ratio=2, dog_size=10, sheep_size=10,
    max_cycles=500, sheep_action="attenuated", fixed_deflection=π/4,
    n_deflections=181, dog_action="continuous", timeout_reward=True,
    timeout_scale=1/15, sheep_spawn="uniform_radius"``), plus ``render_mode``
    (``None``, ``"human"``, ``"rgb_array"``) and ``start``, a mapping like
    the reset options used for every reset that gives none.

    ## Version history
    * v0: initial release.
    """

    metadata = {"name": "dogsheep_v0", "render_modes": ["human", "rgb_array"], "render_fps": 20, "is_parallelizable": True}

    def __init__(self, render_mode: str | None = None, start=None, **params):
        # The derived fields (sheep_speed, capture_distance, r0) are not keywords.
        unknown = sorted(set(params) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; allowed: {sorted(PARAM_NAMES)}")
        self.params = GameParams(**params)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"invalid render_mode={render_mode!r}: must be None or one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self._start = parse_start(start, self.params.radius, "start") if start is not None else None
        if start is not None and self._start is None:
            raise ValueError(f"start={start!r} must give all of {list(START_KEYS)}")
        self.possible_agents = list(AGENTS)
        self.agents = []
        p = self.params
        low, high = rules.observation_bounds(p)
        obs_space = spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)
        self.observation_spaces = {a: obs_space for a in AGENTS}
        self.action_spaces = {DOG: dog_action_space(p), SHEEP: sheep_action_space(p)}
        slow, shigh = rules.state_bounds(p)
        self.state_space = spaces.Box(np.array(slow, np.float32), np.array(shigh, np.float32), dtype=np.float32)
        self._check_dog = dog_action_checker(p)
        self._check_sheep = sheep_action_checker(p)
        self._np_random, self._np_random_seed = seeding.np_random(None)
        self._renderer = None
        self.rs = self.theta_s = self.theta_d = self.r_birth = 0.0
        self.t = 0
        self.birth_region = 0
        self.last_outcome = int(Outcome.RUNNING)

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def random_state(self) -> dict:
        """The state of the generator that draws the starts (a resumed run puts it back)."""
        return self._np_random.bit_generator.state

    def set_random_state(self, state: dict) -> None:
        """Put back a state taken by :meth:`random_state`."""
        self._np_random.bit_generator.state = state

    def action_space(self, agent):
        return self.action_spaces[agent]

    # -- the game --------------------------------------------------------------------
    def reset(self, seed=None, options=None):
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        start = parse_start(options, self.params.radius)
        if start is None:
            start = self._start
        if start is None:
            rng = self._np_random
            start = rules.start_from_uniforms(rng.random(), rng.random(), rng.random(), self.params, SCALAR)
        self.rs, self.theta_s, self.theta_d = (float(x) for x in start)
        self.r_birth = self.rs
        self.t = 0
        self.birth_region = int(region(self.rs, rules.relative_angle(self.theta_s, self.theta_d, SCALAR), self.params, SCALAR))
        self.last_outcome = int(Outcome.RUNNING)
        self.agents = list(AGENTS)
        if self._renderer is not None:
            self._renderer.reset(self)
        if self.render_mode == "human":
            self.render()
        obs = self._observation()
        info = self._info()
        return {DOG: obs, SHEEP: obs.copy()}, {DOG: info, SHEEP: dict(info)}

    def step(self, actions):
        if not self.agents:
            raise ValueError("step() called on a finished episode: call reset() first")
        if len(actions) != 2 or DOG not in actions or SHEEP not in actions:
            missing = [a for a in AGENTS if a not in actions]
            unknown = [a for a in actions if a not in AGENTS]
            raise ValueError(f"step() needs one action for each of {list(AGENTS)}; missing {missing}, unknown {unknown}")
        s = self._check_dog(DOG, actions[DOG])
        a = self._check_sheep(SHEEP, actions[SHEEP])
        p = self.params
        dtheta = rules.relative_angle(self.theta_s, self.theta_d, SCALAR)
        delta = rules.sheep_deflection(a, self.rs, dtheta, p, SCALAR)
        frac = rules.dog_arc_fraction(s, p, SCALAR)
        self.rs, self.theta_s, self.theta_d, self.t, code, reward = rules.step(
            self.rs, self.theta_s, self.theta_d, self.t, self.r_birth, delta, frac, p, SCALAR
        )
        self.last_outcome = code
        terminated = code == Outcome.CAPTURED or code == Outcome.ESCAPED
        truncated = code == Outcome.TRUNCATED
        obs = self._observation()
        info = self._info()
        if code:
            self.agents = []
        if self._renderer is not None:
            self._renderer.record(self)
        if self.render_mode == "human":
            self.render()
        reward = float(reward)
        return (
            {DOG: obs, SHEEP: obs.copy()},
            {DOG: 0.0 - reward, SHEEP: reward},  # 0.0 - r, not -r: no -0.0
            {DOG: terminated, SHEEP: terminated},
            {DOG: truncated, SHEEP: truncated},
            {DOG: info, SHEEP: dict(info)},
        )

    def _observation(self):
        dtheta = rules.relative_angle(self.theta_s, self.theta_d, SCALAR)
        return np.array(rules.observation(self.rs, dtheta, self.t, self.r_birth, self.params, SCALAR), np.float32)

    def _info(self):
        return {"outcome": self.last_outcome, "t": self.t, "birth_region": self.birth_region}

    def state(self):
        return np.array(
            rules.global_state(self.rs, self.theta_s, self.theta_d, self.t, self.r_birth, self.params, SCALAR),
            np.float32,
        )

    # -- rendering, kept apart in dogsheep_marl.envs.rendering --------------------------
    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.params, self.render_mode, self.metadata["render_fps"])
            self._renderer.reset(self)
        return self._renderer.draw(self)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
