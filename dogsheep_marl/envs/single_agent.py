"""Single-agent Gymnasium views of ``dogsheep_v0``, for single-agent libraries
(Stable-Baselines3, CleanRL): one agent learns, the other plays a fixed policy.

Registered as ``"SheepVsDog-v0"`` and ``"DogVsSheep-v0"``::

    env = gymnasium.make("dogsheep_marl:SheepVsDog-v0", speed_ratio=3)
"""

from __future__ import annotations

import gymnasium
import numpy as np

from ..actions import dog_action_checker, sheep_action_checker
from ..policies import Policy, ScriptedDog, TangentSheep, make_policy
from .dogsheep import DOG, SHEEP, DogSheepEnv


class OpponentView(gymnasium.Env):
    """The game seen by ``agent``, with the other agent played by ``opponent``.

    Subclasses name the agents and the default opponent. Everything else is
    the PettingZoo game's: spaces, rewards, episode end, rendering.
    """

    agent: str = ""
    opponent_agent: str = ""
    opponent_kind: str = ""  # the opponent's Policy.agent
    default_opponent = None  # a Policy class, made with the game's parameters
    metadata = {"render_modes": DogSheepEnv.metadata["render_modes"], "render_fps": DogSheepEnv.metadata["render_fps"]}

    def __init__(self, opponent=None, render_mode: str | None = None, **params):
        self.game = DogSheepEnv(render_mode=render_mode, **params)
        self.params = self.game.params
        self.render_mode = render_mode
        self.opponent = self._make_opponent(opponent)
        checkers = {DOG: dog_action_checker(self.params), SHEEP: sheep_action_checker(self.params)}
        self._check_action = checkers[self.agent]
        self._check_opponent_action = checkers[self.opponent_agent]
        self.observation_space = self.game.observation_space(self.agent)
        self.action_space = self.game.action_space(self.agent)
        self._opponent_obs = None

    def _make_opponent(self, opponent):
        """The opponent policy: the default, a policy name for
        :func:`~dogsheep_marl.policies.make_policy`, or a callable."""
        kind = self.opponent_kind
        if opponent is None:
            return self.default_opponent(self.params)
        if isinstance(opponent, str):
            opponent = make_policy(opponent, self.params)
        if not callable(opponent):
            raise ValueError(
                f"invalid opponent={opponent!r}: must be a policy name or a callable from a batch of "
                f"observations (N, 7) to a batch of {kind} actions"
            )
        plays = getattr(opponent, "agent", kind)
        if plays != kind:
            raise ValueError(f"invalid opponent={opponent!r}: it plays the {plays}, but this view needs a {kind} policy")
        if isinstance(opponent, Policy) and opponent.params != self.params:
            raise ValueError(
                f"invalid opponent={opponent!r}: it was made for {opponent.params}, not this game's {self.params}; "
                "make it with the same parameters (env.params) or pass its name"
            )
        return opponent

    def _opponent_action(self):
        """The opponent's action for the current observation, from a batch of one."""
        batch = self.opponent(self._opponent_obs[None])
        if np.ndim(batch) == 0 or len(batch) != 1:
            raise ValueError(
                f"the opponent {self.opponent!r} returned {batch!r} for a batch of one observation; "
                "it must return a batch of one action"
            )
        action = batch[0]
        try:
            self._check_opponent_action(self.opponent_agent, action)
        except ValueError as e:
            raise ValueError(f"the opponent {self.opponent!r} returned an invalid action: {e}") from None
        return action

    def reset(self, *, seed=None, options=None):
        """Start an episode. ``seed`` seeds the game and, through a separate
        stream, an opponent with a ``seed`` method (e.g. the random sheep);
        ``options`` are the game's (a fixed start)."""
        super().reset(seed=seed)
        if seed is not None and callable(getattr(self.opponent, "seed", None)):
            self.opponent.seed(np.random.SeedSequence(seed).spawn(1)[0])
        observations, infos = self.game.reset(seed=seed, options=options)
        self._opponent_obs = observations[self.opponent_agent]
        return observations[self.agent], infos[self.agent]

    def step(self, action):
        if self._opponent_obs is None:
            raise ValueError("step() called before reset(): call reset() first")
        # Refused before the opponent acts, so a stochastic opponent's stream is untouched too.
        self._check_action(self.agent, action)
        actions = {self.agent: action, self.opponent_agent: self._opponent_action()}
        observations, rewards, terminations, truncations, infos = self.game.step(actions)
        self._opponent_obs = observations[self.opponent_agent]
        a = self.agent
        return observations[a], rewards[a], terminations[a], truncations[a], infos[a]

    def render(self):
        return self.game.render()

    def close(self):
        self.game.close()


class SheepVsDog(OpponentView):
    """The sheep's side of the dog–sheep game (Xu, Zhang, Wang & Dong, 2022),
    against a fixed dog.

    ## Description
    A dog runs on a circle of radius ``R``; the sheep, born inside it, tries to
    get out without being caught. The dog is faster (``Vd = η·vs``) but bound to
    the circle; the sheep may never move towards the centre. The dog plays a
    fixed policy, by default the scripted dog of eq. 11 (run along the shorter
    arc towards the sheep's radius and stop on it). Full rules: ``docs/rules.md``.

    ## Action Space
    The sheep's deflection ``δ`` from the outward radial direction, by
    ``sheep_action``:

    | ``sheep_action`` | space | deflection |
    |---|---|---|
    | ``"attenuated"`` | ``Discrete(2)`` | 0 → ``−θsa``, 1 → ``+θsa``, eq. 19 |
    | ``"fixed"`` | ``Discrete(2)`` | 0 → ``−fixed_deflection``, 1 → ``+fixed_deflection`` |
    | ``"discrete"`` | ``Discrete(K)`` | ``k → −π/2 + k·π/(K−1)`` |
    | ``"continuous"`` | ``Box(-1, 1, (1,), float32)`` | ``a → (π/2)·a`` |

    ## Observation Space
    ``Box((7,), float32)`` of rotation-invariant features
    ``[rs/R, sin Δθ, cos Δθ, Δθ/π, t/max_cycles, r_birth/R, 1/η]``, with
    ``Δθ = wrap(θs − θd)``.

    ## Rewards
    +10 on escape, −10 on capture; otherwise, with ``timeout_reward``, the
    time-out reward of eq. 20, ``−ρ·ln(x)/ln(η)`` for ``x > 1`` steps beyond
    the quickest escape, else 0.

    ## Starting State
    ``rs ~ U[0, R)`` (``uniform_radius``) or ``R·√U`` (``uniform_area``),
    ``θs, θd ~ U[−π, π)``. ``reset(options={"sheep_r", "sheep_theta",
    "dog_theta"})`` fixes the start.

    ## Episode End
    Terminated when the dog comes within ``dog_size + sheep_size`` of the sheep
    (captured) or the sheep reaches the circle (escaped); truncated after
    ``max_cycles`` steps. ``info`` holds ``outcome`` (0 running, 1 captured,
    2 escaped, 3 truncated), ``t`` and ``birth_region`` (0 M0, 1 M1, 2 Mr∖M1).

    ## Arguments
    ``opponent``: the dog, a callable from a batch of observations ``(N, 7)``
    to a batch of dog actions (as :mod:`dogsheep_marl.policies` are), or a
    policy name; default :class:`~dogsheep_marl.policies.ScriptedDog`.
    ``render_mode``: ``None``, ``"human"`` or ``"rgb_array"``. Every other
    keyword goes to ``dogsheep_v0.parallel_env``: the game's parameters
    (``radius=200, dog_speed=16, speed_ratio=2, dog_size=10, sheep_size=10,
    max_cycles=500, sheep_action="attenuated", fixed_deflection=π/4,
    n_deflections=181, dog_action="continuous", timeout_reward=True,
    timeout_scale=1/15, sheep_spawn="uniform_radius"``) and ``start``.

    ## Version History
    * v0: initial release.
    """

    agent = SHEEP
    opponent_agent = DOG
    opponent_kind = "dog"
    default_opponent = ScriptedDog


class DogVsSheep(OpponentView):
    """The dog's side of the dog–sheep game (Xu, Zhang, Wang & Dong, 2022),
    against a fixed sheep.

    ## Description
    The dog runs on a circle of radius ``R`` and must catch the sheep before it
    gets out. The sheep plays a fixed policy, by default the tangent sheep (the
    lady-in-the-lake escape: tangential inside ``r0 = R/η``, then along the line
    tangent to that circle), which works with every sheep action set. Full
    rules: ``docs/rules.md``.

    ## Action Space
    ``dog_action="continuous"``: ``Box(-1, 1, (1,), float32)``, the arc
    ``s·Vd`` the dog runs, positive counter-clockwise. ``"discrete"``:
    ``Discrete(3)``, 0 stay, 1 counter-clockwise, 2 clockwise at full speed.

    ## Observation Space
    ``Box((7,), float32)`` of rotation-invariant features
    ``[rs/R, sin Δθ, cos Δθ, Δθ/π, t/max_cycles, r_birth/R, 1/η]``, with
    ``Δθ = wrap(θs − θd)``.

    ## Rewards
    The negative of the sheep's: +10 on capture, −10 on escape; otherwise,
    with ``timeout_reward``, minus the time-out reward of eq. 20 (``≥ 0``).

    ## Starting State
    ``rs ~ U[0, R)`` (``uniform_radius``) or ``R·√U`` (``uniform_area``),
    ``θs, θd ~ U[−π, π)``. ``reset(options={"sheep_r", "sheep_theta",
    "dog_theta"})`` fixes the start.

    ## Episode End
    Terminated on capture (distance ``≤ dog_size + sheep_size``) or escape
    (``rs ≥ R``); truncated after ``max_cycles`` steps. ``info`` holds
    ``outcome`` (0 running, 1 captured, 2 escaped, 3 truncated), ``t`` and
    ``birth_region`` (0 M0, 1 M1, 2 Mr∖M1).

    ## Arguments
    ``opponent``: the sheep, a callable from a batch of observations
    ``(N, 7)`` to a batch of sheep actions, or a policy name; default
    :class:`~dogsheep_marl.policies.TangentSheep`. ``reset(seed=...)`` also
    seeds an opponent with a ``seed`` method (the random sheep).
    ``render_mode``: ``None``, ``"human"`` or ``"rgb_array"``. Every other
    keyword goes to ``dogsheep_v0.parallel_env``, as for :class:`SheepVsDog`.

    ## Version History
    * v0: initial release.
    """

    agent = DOG
    opponent_agent = SHEEP
    opponent_kind = "sheep"
    default_opponent = TangentSheep
