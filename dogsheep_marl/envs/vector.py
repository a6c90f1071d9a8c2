"""Native vectorised Gymnasium envs of the two single-agent views.

``N`` games are stepped together on :mod:`dogsheep_marl.rules` with NumPy
float64 state, one call per step for all games (no Python loop over games), and
give what ``N`` copies of :class:`~dogsheep_marl.envs.single_agent.SheepVsDog` /
:class:`~dogsheep_marl.envs.single_agent.DogVsSheep` under
:class:`gymnasium.vector.SyncVectorEnv` give. Registered as the
``vector_entry_point`` of ``"SheepVsDog-v0"`` and ``"DogVsSheep-v0"``::

    envs = gymnasium.make_vec("dogsheep_marl:SheepVsDog-v0", num_envs=1024,
                              vectorization_mode="vector_entry_point", speed_ratio=3)
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .. import rules
from ..rules import region
from ..ops import NUMPY
from ..rules import Outcome
from .dogsheep import DOG, SHEEP, START_KEYS, DogSheepEnv, asks_for_start
from .single_agent import DogVsSheep, OpponentView, SheepVsDog

INFO_KEYS = ("outcome", "t", "birth_region")
CAPTURED, ESCAPED, TRUNCATED = int(Outcome.CAPTURED), int(Outcome.ESCAPED), int(Outcome.TRUNCATED)


def parse_starts(options, n: int, radius: float, what: str = "reset options"):
    """The ``(rs, θs, θd)`` float64 arrays of shape ``(n,)`` that ``options``
    fix, or ``None`` for a random start (no options, or none of
    :data:`~dogsheep_marl.envs.dogsheep.START_KEYS`). Each value is one real
    number for every game or an array of shape ``(n,)``; the angles are wrapped
    to (−π, π] as the single env wraps them."""
    if not asks_for_start(options, what):
        return None
    values = []
    for key in START_KEYS:
        v = options[key]
        try:
            a = np.asarray(v)
        except Exception:  # e.g. ragged sequences
            a = np.asarray(None, dtype=object)
        if a.dtype.kind not in "iuf":
            raise ValueError(
                f"{what}: {key}={v!r} must be real numbers (not bools): one number or an array of shape ({n},)"
            )
        if a.shape not in ((), (n,)):
            raise ValueError(f"{what}: {key} has shape {a.shape}; expected one number or an array of shape ({n},)")
        a = np.array(np.broadcast_to(a, (n,)), np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{what}: {key}={v!r} must be finite")
        values.append(a)
    r, theta_s, theta_d = values
    bad = ~((r >= 0.0) & (r < radius))
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{what}: sheep_r[{i}]={float(r[i])!r} must be in [0, radius={radius})")
    return r, rules.wrap(theta_s, NUMPY), rules.wrap(theta_d, NUMPY)


def _describe(a) -> str:
    return f"shape {a.shape}, dtype {a.dtype}"


def batch_actions(who: str, actions, n: int, space, batched_space=None) -> np.ndarray:
    """A batch of ``n`` actions in ``space`` (the single env's action space) as
    float64 numbers of shape ``(n,)``; anything else raises :class:`ValueError`
    naming ``who``, what was expected and what was given (and
    ``batched_space``, by default ``batch_space(space, n)``).

    Continuous (``Box(-1, 1, (1,))``): floats of shape ``(n, 1)`` (the batched
    space's) or ``(n,)``, finite, in [−1, 1]. Discrete (``Discrete(k)``):
    integers (not bools) of shape ``(n,)`` in [0, k − 1].
    """
    continuous = not hasattr(space, "n")
    k = None if continuous else int(space.n)

    def refuse(got: str):
        # Built only on failure: a space's repr costs more than a step of a small batch.
        if continuous:
            expected = f"a float array of shape ({n}, 1) or ({n},) with finite values in [-1, 1]"
        else:
            expected = f"an integer array of shape ({n},) with values in [0, {k - 1}]"
        batched = batched_space if batched_space is not None else batch_space(space, n)
        raise ValueError(f"invalid actions for {who}: got {got}; expected {expected} (the space {batched})")

    try:
        a = np.asarray(actions)
    except Exception:
        refuse(repr(actions))
    if continuous:
        if a.shape not in ((n, 1), (n,)) or a.dtype.kind != "f":
            refuse(_describe(a))
        a = a.reshape(n)
        bad = ~((a >= -1.0) & (a <= 1.0))  # also catches NaN
    else:
        if a.shape != (n,) or a.dtype.kind not in "iu":
            refuse(_describe(a))
        bad = ~((a >= 0) & (a < k))
    if bad.any():
        i = int(np.argmax(bad))
        refuse(f"{a[i].item()!r} at index {i}")
    return a.astype(np.float64)


class OpponentVectorEnv(VectorEnv):
    """``num_envs`` games seen by one agent, the other played by ``opponent``:
    the vectorised form of the single-agent view ``single_env_class``.

    Subclasses name that class; the agents, the default opponent and the
    opponent's checks are its.
    """

    single_env_class: type[OpponentView] = OpponentView
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": [], "render_fps": DogSheepEnv.metadata["render_fps"]}

    # The opponent is made and checked exactly as the single view makes it.
    _make_opponent = OpponentView._make_opponent

    def __init__(self, num_envs: int = 1, opponent=None, render_mode: str | None = None, start=None, **params):
        if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, numbers.Integral) or num_envs < 1:
            raise ValueError(f"invalid num_envs={num_envs!r}: must be an integer >= 1")
        if render_mode is not None:
            raise ValueError(
                f"invalid render_mode={render_mode!r}: the vector env does not render; use the single env "
                "(gymnasium.make) or gymnasium.make_vec(..., vectorization_mode='sync', render_mode=...)"
            )
        view = self.single_env_class
        self.agent, self.opponent_agent = view.agent, view.opponent_agent
        self.opponent_kind, self.default_opponent = view.opponent_kind, view.default_opponent
        # The PettingZoo game validates the parameters with its own messages and
        # gives the spaces; it is not stepped.
        game = DogSheepEnv(**params)
        self.params = p = game.params
        self.num_envs = n = int(num_envs)
        self.render_mode = None
        self._start = parse_starts(start, n, p.radius, "start") if start is not None else None
        if start is not None and self._start is None:
            raise ValueError(f"start={start!r} must give all of {list(START_KEYS)}")
        self.opponent = self._make_opponent(opponent)
        self.single_observation_space = game.observation_space(self.agent)
        self.single_action_space = game.action_space(self.agent)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._opponent_space = game.action_space(self.opponent_agent)
        # The state of every game, float64 (t and the codes int64); public for
        # inspection, like the PettingZoo env's.
        self.rs = self.theta_s = self.theta_d = self.r_birth = None
        self.t = self.birth_region = self.last_outcome = None
        self._autoreset = np.zeros(n, np.bool_)
        self._obs = None

    # -- starts -------------------------------------------------------------------------
    def _draw_starts(self, k: int):
        """``k`` random starts, three U[0, 1) draws per game in the order
        ``rs, θs, θd`` (game ``i`` takes draws ``3i, 3i+1, 3i+2``)."""
        u = self.np_random.random((k, 3))
        return rules.start_from_uniforms(u[:, 0], u[:, 1], u[:, 2], self.params, NUMPY)

    def _restart(self, mask, start):
        """Start the games in ``mask`` (``None``: all) from ``start`` (arrays of
        shape ``(num_envs,)``), else ``self._start``, else random."""
        if start is None:
            start = self._start
        if mask is None:
            rs, ts, td = start if start is not None else self._draw_starts(self.num_envs)
            self.rs, self.theta_s, self.theta_d = (np.array(x, np.float64) for x in (rs, ts, td))
            self.r_birth = self.rs.copy()
            self.t = np.zeros(self.num_envs, np.int64)
            self.last_outcome = np.zeros(self.num_envs, np.int64)
            self.birth_region = self._region(self.rs, self.theta_s, self.theta_d)
            return
        k = int(np.count_nonzero(mask))
        rs, ts, td = (x[mask] for x in start) if start is not None else self._draw_starts(k)
        self.rs[mask], self.theta_s[mask], self.theta_d[mask] = rs, ts, td
        self.r_birth[mask] = rs
        self.t[mask] = 0
        self.last_outcome[mask] = int(Outcome.RUNNING)
        self.birth_region[mask] = self._region(rs, ts, td)

    def _region(self, rs, ts, td):
        return np.asarray(region(rs, rules.relative_angle(ts, td, NUMPY), self.params, NUMPY), np.int64)

    def _observe(self):
        dtheta = rules.relative_angle(self.theta_s, self.theta_d, NUMPY)
        obs = rules.observation(self.rs, dtheta, self.t, self.r_birth, self.params, NUMPY)
        self._obs = np.stack(obs, axis=-1).astype(np.float32)
        return self._obs.copy()

    def _infos(self, mask=None):
        """The infos in Gymnasium's vector convention: each key's values for
        every game and a ``_key`` mask of the games that report it."""
        present = np.ones(self.num_envs, np.bool_) if mask is None else mask.copy()
        infos = {}
        for key, values in zip(INFO_KEYS, (self.last_outcome, self.t, self.birth_region)):
            infos[key] = values.copy() if mask is None else np.where(mask, values, 0)
            infos[f"_{key}"] = present.copy()
        return infos

    # -- the Gymnasium API ----------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        """Start every game (or those in ``options["reset_mask"]``).

        ``seed`` (an int) seeds the one generator all games' random starts are
        drawn from (autoresets included) and, through a separate stream, an
        opponent with a ``seed`` method, as the single env does. ``options``
        may fix the starts: ``{"sheep_r", "sheep_theta", "dog_theta"}``, each a
        number for every game or an array of shape ``(num_envs,)``.
        ``options["reset_mask"]``, a bool array of shape ``(num_envs,)``,
        restarts only those games (as :class:`~gymnasium.vector.SyncVectorEnv`).
        """
        if seed is not None and not isinstance(seed, int):
            if isinstance(seed, (list, tuple, np.ndarray)):
                raise ValueError(
                    f"invalid seed={seed!r}: this vector env draws every game's start from one generator, "
                    "so it takes one int seed (or None), not one per sub-env"
                )
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(
                f"invalid reset options={options!r} (type {type(options).__name__}): must be None or a mapping "
                f"(e.g. a dict), with all of {list(START_KEYS)} or none of them, and optionally 'reset_mask'"
            )
        options = dict(options) if options else {}
        mask = options.pop("reset_mask", None)
        if mask is not None:
            if not isinstance(mask, np.ndarray):
                raise TypeError(f"options['reset_mask'] must be a numpy array, got {type(mask)}")
            if mask.dtype != np.bool_:
                raise TypeError(f"options['reset_mask'] must have dtype bool, got {mask.dtype}")
            if mask.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask'] must have shape ({self.num_envs},), got {mask.shape}")
            if not mask.any():
                raise ValueError("options['reset_mask'] must contain at least one True value")
            if self.rs is None:
                raise ValueError("reset(options={'reset_mask': ...}) needs a full reset() first")
        start = parse_starts(options, self.num_envs, self.params.radius)
        super().reset(seed=seed)  # seeds self.np_random; refuses non-int seeds as the single env does
        if seed is not None and callable(getattr(self.opponent, "seed", None)):
            self.opponent.seed(np.random.SeedSequence(seed).spawn(1)[0])
        self._restart(mask, start)
        if mask is None:
            self._autoreset = np.zeros(self.num_envs, np.bool_)
        else:
            self._autoreset[mask] = False
        return self._observe(), self._infos(mask)

    def _opponent_actions(self, obs) -> np.ndarray:
        """The opponent's actions for a batch of observations, as float64."""
        actions = self.opponent(obs)
        try:
            return batch_actions(self.opponent_agent, actions, obs.shape[0], self._opponent_space)
        except ValueError as e:
            raise ValueError(f"the opponent {self.opponent!r} returned invalid actions: {e}") from None

    def step(self, actions):
        """Step every game; a game that ended on the previous step is restarted
        instead (its action ignored): reward 0, terminated and truncated False,
        the start's observation and info."""
        if self.rs is None:
            raise ValueError("step() called before reset(): call reset() first")
        # Refused before anything changes, the opponent's stream included.
        own = batch_actions(self.agent, actions, self.num_envs, self.single_action_space, self.action_space)
        p = self.params
        restart = self._autoreset
        any_restart = bool(restart.any())
        if not any_restart:
            theirs = self._opponent_actions(self._obs)
        else:
            # Only the games that step are shown to the opponent, as
            # SyncVectorEnv's sub-envs would ask theirs.
            theirs = np.zeros(self.num_envs, np.float64)
            playing = ~restart
            if playing.any():
                theirs[playing] = self._opponent_actions(self._obs[playing])
        sheep, dog = (own, theirs) if self.agent == SHEEP else (theirs, own)
        dtheta = rules.relative_angle(self.theta_s, self.theta_d, NUMPY)
        delta = rules.sheep_deflection(sheep, self.rs, dtheta, p, NUMPY)
        frac = rules.dog_arc_fraction(dog, p, NUMPY)
        self.rs, self.theta_s, self.theta_d, self.t, code, reward = rules.step(
            self.rs, self.theta_s, self.theta_d, self.t, self.r_birth, delta, frac, p, NUMPY
        )
        self.last_outcome = np.asarray(code, np.int64)
        reward = np.array(reward, np.float64)
        if any_restart:
            self._restart(restart, None)
            reward[restart] = 0.0
        terminated = (self.last_outcome == CAPTURED) | (self.last_outcome == ESCAPED)
        truncated = self.last_outcome == TRUNCATED
        self._autoreset = terminated | truncated
        if self.agent == DOG:
            reward = 0.0 - reward  # not -reward: no -0.0
        return self._observe(), reward, terminated, truncated, self._infos()

    def __repr__(self):
        return f"{type(self).__name__}(num_envs={self.num_envs}, {self.params})"


class SheepVsDogVector(OpponentVectorEnv):
    """``num_envs`` games of the sheep's side of the dog–sheep game (Xu, Zhang,
    Wang & Dong, 2022), against a fixed dog, stepped together.

    ## Description
    The vectorised form of :class:`~dogsheep_marl.envs.single_agent.SheepVsDog`:
    a dog runs on a circle of radius ``R``; the sheep, born inside it, tries to
    get out without being caught. The dog is faster (``Vd = η·vs``) but bound to
    the circle; the sheep may never move towards the centre. The dog plays a
    fixed policy, by default the scripted dog of eq. 11. All games are stepped
    at once on :mod:`dogsheep_marl.rules` in NumPy float64, the opponent asked
    once per step for the whole batch. Full rules: ``docs/rules.md``.

    ## Action Space
    ``batch_space`` of the single env's: by ``sheep_action``, ``"attenuated"``
    and ``"fixed"`` ``MultiDiscrete([2] * N)``, ``"discrete"``
    ``MultiDiscrete([K] * N)``, ``"continuous"`` ``Box(-1, 1, (N, 1), float32)``
    (shape ``(N,)`` is accepted too). Each game's action means what it means in
    the single env (a deflection from the outward radial direction).

    ## Observation Space
    ``Box((N, 7), float32)``, row ``i`` game ``i``'s
    ``[rs/R, sin Δθ, cos Δθ, Δθ/π, t/max_cycles, r_birth/R, 1/η]``.

    ## Rewards
    A float64 array ``(N,)``: +10 on escape, −10 on capture; otherwise, with
    ``timeout_reward``, the time-out reward of eq. 20; 0 on an autoreset step.

    ## Starting State
    ``rs ~ U[0, R)`` (``uniform_radius``) or ``R·√U`` (``uniform_area``),
    ``θs, θd ~ U[−π, π)``, every game from one generator seeded by
    ``reset(seed=int)`` (game ``i`` takes its draws ``3i..3i+2``, so ``N = 1``
    is the single env with the same seed). ``reset(options={"sheep_r",
    "sheep_theta", "dog_theta"})`` (each a number or an array ``(N,)``) fixes
    the starts of that reset; ``start=`` of the constructor, of every reset
    that gives none, autoresets included.

    ## Episode End
    Per game, as in the single env: terminated on capture (distance
    ``≤ dog_size + sheep_size``) or escape (``rs ≥ R``), truncated after
    ``max_cycles`` steps.

    ## Autoreset
    ``AutoresetMode.NEXT_STEP`` (``metadata["autoreset_mode"]``): the step after
    a game ends restarts it instead of stepping it (its action is ignored) and
    returns the new start's observation and info, reward 0, terminated and
    truncated False.

    ## Info
    ``outcome`` (0 running, 1 captured, 2 escaped, 3 truncated), ``t`` and
    ``birth_region`` (0 M0, 1 M1, 2 Mr∖M1), each an int64 array ``(N,)``, with
    the masks ``_outcome``, ``_t``, ``_birth_region`` (Gymnasium's vector-info
    convention; all True except after a ``reset_mask`` reset).

    ## Arguments
    ``num_envs``: the number of games ``N``. ``opponent``: the dog, a callable
    from a batch of observations ``(k, 7)`` to a batch of ``k`` dog actions, or
    a policy name; default :class:`~dogsheep_marl.policies.ScriptedDog`.
    ``start``: a mapping like the start options, for every reset that gives
    none. ``render_mode``: ``None`` only (no rendering). Every other keyword is
    a game parameter (``radius=200, dog_speed=16, speed_ratio=2, dog_size=10,
    sheep_size=10, max_cycles=500, sheep_action="attenuated",
    fixed_deflection=π/4, n_deflections=181, dog_action="continuous",
    timeout_reward=True, timeout_scale=1/15, sheep_spawn="uniform_radius"``).

    ## Vectorized environment
    ::

        envs = gymnasium.make_vec("dogsheep_marl:SheepVsDog-v0", num_envs=1024,
                                  vectorization_mode="vector_entry_point", speed_ratio=3)

    ## Version History
    * v0: initial release.
    """

    single_env_class = SheepVsDog


class DogVsSheepVector(OpponentVectorEnv):
    """``num_envs`` games of the dog's side of the dog–sheep game (Xu, Zhang,
    Wang & Dong, 2022), against a fixed sheep, stepped together.

    ## Description
    The vectorised form of :class:`~dogsheep_marl.envs.single_agent.DogVsSheep`:
    the dog runs on a circle of radius ``R`` and must catch the sheep before it
    gets out. The sheep plays a fixed policy, by default the tangent sheep (the
    lady-in-the-lake escape). All games are stepped at once on
    :mod:`dogsheep_marl.rules` in NumPy float64, the opponent asked once per
    step for the whole batch. Full rules: ``docs/rules.md``.

    ## Action Space
    ``dog_action="continuous"``: ``Box(-1, 1, (N, 1), float32)`` (shape
    ``(N,)`` is accepted too), the arc ``s·Vd`` each dog runs, positive
    counter-clockwise. ``"discrete"``: ``MultiDiscrete([3] * N)``, 0 stay,
    1 counter-clockwise, 2 clockwise at full speed.

    ## Observation Space
    ``Box((N, 7), float32)``, row ``i`` game ``i``'s
    ``[rs/R, sin Δθ, cos Δθ, Δθ/π, t/max_cycles, r_birth/R, 1/η]``.

    ## Rewards
    A float64 array ``(N,)``, the negative of the sheep's: +10 on capture, −10
    on escape; otherwise, with ``timeout_reward``, minus the time-out reward of
    eq. 20 (``≥ 0``); 0 on an autoreset step.

    ## Starting State
    As :class:`SheepVsDogVector`: one generator seeded by ``reset(seed=int)``,
    which also seeds an opponent with a ``seed`` method (the random sheep)
    through a separate stream, as the single env does; start options or
    ``start=`` fix the starts.

    ## Episode End
    Per game: terminated on capture or escape, truncated after ``max_cycles``
    steps.

    ## Autoreset
    ``AutoresetMode.NEXT_STEP``, as :class:`SheepVsDogVector`.

    ## Info
    ``outcome``, ``t``, ``birth_region`` (int64 arrays ``(N,)``) with their
    ``_key`` masks, as :class:`SheepVsDogVector`.

    ## Arguments
    ``num_envs``: the number of games ``N``. ``opponent``: the sheep, a callable
    from a batch of observations ``(k, 7)`` to a batch of ``k`` sheep actions,
    or a policy name; default :class:`~dogsheep_marl.policies.TangentSheep`.
    ``start``, ``render_mode`` and the game parameters as
    :class:`SheepVsDogVector`.

    ## Version History
    * v0: initial release.
    """

    single_env_class = DogVsSheep
