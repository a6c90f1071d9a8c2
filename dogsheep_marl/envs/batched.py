"""The dog–sheep game as a batched TorchRL environment: ``N`` games stepped at once.

:class:`BatchedDogSheepEnv` is a :class:`torchrl.envs.EnvBase` with
``batch_size=[N]`` whose keys, shapes and dtypes are exactly those that
``torchrl.envs.PettingZooWrapper(dogsheep_v0.parallel_env(...))`` gives for one
game, with the leading batch dimension ``N`` added: groups ``dog`` and ``sheep``
of one agent each (the per-agent dimension of size 1), each holding
``observation`` (float32, 7 features), ``info`` (``outcome``, ``t``,
``birth_region`` as float32), ``action``, ``reward`` (float32) and
``done``/``terminated``/``truncated``; the same three flags at the root; and,
with ``return_state=True``, the global ``state`` at the root. A learner or a
collector written for one works with the other unchanged.

Every step runs :func:`dogsheep_marl.rules.step` and the other rules (the
deflections of eq. 19, the time-out reward of eq. 20, the regions of eq. 13) on
torch tensors, the same lines the PettingZoo env runs on Python floats. The
state is kept in float64 (or float32 if asked). See ``docs/rules.md`` for the game.
This module holds the games' state and how it moves (seeding, starts, resets,
steps, the lean path); :mod:`.batched_layout` holds the layout (the groups and
keys, the specs, the actions' checks and the output tensordicts).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.envs import EnvBase

from .. import rules
from ..rules import region
from ..ops import torch_ops
from ..params import PARAM_NAMES, GameBatch, GameParams
from ..rules import Outcome
from .batched_layout import (
    DONE_KEYS, GROUP_MAP, GROUPS, INFO_KEYS, action_sizes, float32_columns, game_outputs, read_action,
    restarted_rows, unbatched_specs, widest,
)
from .dogsheep import START_KEYS, asks_for_start

__all__ = ["BatchedDogSheepEnv", "STATE_ATTRIBUTES", "STATE_DTYPES",  # and the layout's, imported from here too:
           "GROUP_MAP", "GROUPS", "INFO_KEYS", "DONE_KEYS", "action_sizes", "unbatched_specs", "float32_columns"]

STATE_DTYPES = {"float64": torch.float64, "float32": torch.float32}
STATE_ATTRIBUTES = ("rs", "theta_s", "theta_d", "t", "r_birth", "last_outcome", "birth_region")
"""The attributes that hold the games' state, ``[N]`` tensors."""


class BatchedDogSheepEnv(EnvBase):
    """``N`` dog–sheep games (Xu, Zhang, Wang & Dong, 2022) as one TorchRL env.

    Arguments:
        num_envs: ``N``, the number of games (the env's ``batch_size=[N]``).
        device: where the state and every output live.
        dtype: the state's dtype, ``torch.float64`` (default, the rule book's
            arithmetic) or ``torch.float32``; observations, rewards and infos are
            float32 either way, as with ``PettingZooWrapper``.
        seed: seeds the env's ``torch.Generator`` (``None``: a random seed).
        start: a mapping like the reset options, used for every reset that
            gives none (as the PettingZoo env's ``start``).
        categorical_actions: discrete actions as integers (default, as
            ``PettingZooWrapper``) or one-hot vectors.
        return_state: add the global ``state`` at the root (as ``PettingZooWrapper``'s
            ``return_state=True``).
        games: the games' own parameters, a sequence of ``N``
            :class:`~dogsheep_marl.params.GameParams` (or their keyword
            mappings), instead of ``**params``: each game then runs under its
            own (say, its own speed ratio, for population training), as one
            :class:`~dogsheep_marl.params.GameBatch`; they must share the action
            sets and the spawn rule. ``num_envs`` is then ``len(games)``.
        **params: every field of :class:`~dogsheep_marl.params.GameParams`, for every game.

    Resets: ``env.reset()`` restarts every game; a ``"_reset"`` mask in the
    tensordict (at the root, shape ``[N, 1]``, or per group, ``[N, 1, 1]``;
    their union is used, since a game ends for both agents at once) restarts
    only those games, which is what ``step_and_maybe_reset`` and the collectors
    do. ``env.reset(options={"sheep_r": r, "sheep_theta": a, "dog_theta": b})``
    starts from given states, as the PettingZoo env's ``reset(options=...)``:
    each value a number or a tensor/array of shape ``[N]``; with a mask, only
    the masked rows are used. Random starts draw ``U[0, 1)`` triples from the
    env's generator (``set_seed``, or ``reset(seed=...)``) in the order ``rs``,
    ``θs``, ``θd``.

    What the rules make the same for both agents — the observation, the info
    entries, the done flags — is one tensor in both groups (copies would cost a
    tenth of a step at large N): read them, do not write into them. The rewards
    (of opposite signs) and the root flags are tensors of their own.

    Steps: a ``"_step"`` mask (``[N, 1]``, as ``rollout(break_when_all_done=True)``
    writes it) leaves the unmasked games untouched. An action outside its space
    (out of range, NaN, wrong dtype or shape) raises ``ValueError`` naming the
    group, and stepping a finished game raises ``ValueError`` naming the game;
    either way the state is left unchanged.

    The state of game ``i`` is ``rs[i], theta_s[i], theta_d[i], t[i], r_birth[i]``
    (tensors of shape ``[N]``), with ``last_outcome`` and ``birth_region`` codes.
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        device: torch.device | str = "cpu",
        dtype: torch.dtype | str = torch.float64,
        seed: int | None = None,
        start=None,
        categorical_actions: bool = True,
        return_state: bool = False,
        games=None,
        **params,
    ):
        if games is not None:
            if params:
                raise ValueError(f"give either games=[...] or game parameters {sorted(params)}, not both")
            games = tuple(g if isinstance(g, GameParams) else GameParams(**g) for g in games)
            num_envs = len(games)
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"invalid num_envs={num_envs!r}: must be an integer >= 1")
        unknown = sorted(set(params) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; allowed: {sorted(PARAM_NAMES)}")
        dtype = STATE_DTYPES.get(dtype, dtype)
        if dtype not in STATE_DTYPES.values():
            raise ValueError(f"invalid dtype={dtype!r}: must be torch.float64 or torch.float32")
        for name, flag in (("categorical_actions", categorical_actions), ("return_state", return_state)):
            if not isinstance(flag, bool):
                raise ValueError(f"invalid {name}={flag!r}: must be True or False")
        super().__init__(device=device, batch_size=[num_envs], allow_done_after_reset=True)
        self.games = (GameParams(**params),) * num_envs if games is None else games
        self.num_envs = num_envs
        self.state_dtype = dtype
        self.params = self._batch(self.games)
        self.categorical_actions = categorical_actions
        self.return_state = return_state
        self._xp = torch_ops()
        self._action_sizes = action_sizes(self.games[0])
        specs = [unbatched_specs(g, categorical_actions, return_state) for g in dict.fromkeys(self.games)]
        for name, spec in specs[0].items():
            if len(specs) > 1:  # mixed games: the observation bounds cover all of them
                spec = widest([s[name] for s in specs])
            setattr(self, name, spec.expand(num_envs).to(self.device))
        self._start = None if start is None else self._requested_start(start, "start")
        if start is not None and self._start is None:
            raise ValueError(f"start={start!r} must give all of {list(START_KEYS)}")
        zeros = lambda dt: torch.zeros(num_envs, dtype=dt, device=self.device)  # noqa: E731
        self.rs, self.theta_s, self.theta_d, self.t, self.r_birth = (zeros(dtype) for _ in range(5))
        self.birth_region = zeros(torch.int64)
        # Games are finished until the first reset, so that stepping them is refused.
        self.last_outcome = torch.full((num_envs,), int(Outcome.TRUNCATED), dtype=torch.int64, device=self.device)
        self._set_seed(seed)

    def _batch(self, games) -> GameParams | GameBatch:
        """One game's parameters if every game has the same, else their :class:`GameBatch`
        (per-game values as ``[N]`` tensors on the env's device)."""
        if all(g == games[0] for g in games):
            return games[0]

        def array(values):
            floating = isinstance(values[0], float)
            return torch.tensor(values, dtype=self.state_dtype if floating else None, device=self.device)

        return GameBatch(games, array)

    # -- seeding and device -----------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self._rng = torch.Generator(device=self.device)
        if seed is None:
            self._rng.seed()
        else:
            self._rng.manual_seed(seed)

    def random_state(self) -> torch.Tensor:
        """The state of the generator that draws the starts (a resumed run puts it back)."""
        return self._rng.get_state()

    def set_random_state(self, state: torch.Tensor) -> None:
        """Put back a state taken by :meth:`random_state`."""
        self._rng.set_state(state)

    def to(self, device) -> "BatchedDogSheepEnv":
        """Moves the state; the random stream goes on from a seed drawn from the old generator."""
        device = torch.device(device)
        if device == self.device:
            return self
        seed = int(torch.randint(0, 2**62, (1,), generator=self._rng, device=self.device))
        for name in STATE_ATTRIBUTES:
            setattr(self, name, getattr(self, name).to(device))
        if self._start is not None:
            self._start = tuple(x.to(device) for x in self._start)
        super().to(device)
        self.params = self._batch(self.games)
        self._set_seed(seed)
        return self

    # -- reset ------------------------------------------------------------------------------
    def _requested_start(self, options, what: str):
        """``(rs, θs, θd)`` as ``[N]`` tensors from reset options, or ``None`` for a
        random start (no options, or none of the start keys), checked as the
        PettingZoo env checks them."""
        if not asks_for_start(options, what):
            return None
        values = []
        for key in START_KEYS:
            raw = options[key]
            try:
                v = torch.as_tensor(raw, device=self.device)
            except (TypeError, ValueError, RuntimeError):
                raise ValueError(f"{what} {key}={raw!r} must be a real number or a tensor of them") from None
            if v.dtype == torch.bool or v.is_complex() or v.shape not in ((), (self.num_envs,)):
                raise ValueError(
                    f"{what} {key}={raw!r} must be a real number or have shape ({self.num_envs},), "
                    f"got dtype {v.dtype} and shape {tuple(v.shape)}"
                )
            v = v.to(self.state_dtype).expand(self.num_envs)
            if not torch.isfinite(v).all():
                raise ValueError(f"{what} {key}={raw!r} must be finite")
            values.append(v)
        rs, theta_s, theta_d = values
        if not ((rs >= 0) & (rs < self.params.radius)).all():
            raise ValueError(f"{what} sheep_r={options['sheep_r']!r} must be in [0, radius={self.params.radius})")
        xp = self._xp
        return rs.clone(), rules.wrap(theta_s, xp), rules.wrap(theta_d, xp)

    def _reset_mask(self, tensordict):
        """The games to restart: the union of the ``"_reset"`` entries, or ``None`` for all."""
        if tensordict is None:
            return None
        mask = None
        for key in self.reset_keys:
            entry = tensordict.get(key, None)
            if entry is not None:
                entry = entry.reshape(self.num_envs, -1).any(-1)
                mask = entry if mask is None else mask | entry
        if mask is not None and mask.all():
            return None
        return mask

    def _reset(self, tensordict=None, *, options=None, seed: int | None = None) -> TensorDict:
        if seed is not None:  # as PettingZooWrapper's reset(seed=...)
            self._set_seed(seed)
        mask = self._reset_mask(tensordict)
        start = self._requested_start(options, "reset option")
        index = None if mask is None else mask.nonzero().squeeze(-1)
        if index is None or index.numel():
            self._restart(index, start)
        return self._output()

    def maybe_reset(self, tensordict) -> TensorDict:
        """Restarts the games whose root ``done`` is set, as :meth:`EnvBase.maybe_reset`
        does (``step_and_maybe_reset`` and the collectors call it), but rewrites
        only the rows and entries that a restart changes. (A game ends for both
        agents at once, so the root flag, the groups' aggregate, says it all.)"""
        ended = tensordict.get("done").reshape(self.num_envs)
        if not ended.any():
            return tensordict
        index = ended.nonzero().squeeze(-1)
        obs, fresh_info, state = self._features(self._restart(index, None), index)
        return restarted_rows(tensordict, index, obs, fresh_info, state, self.device)

    def _restart(self, index, start, given_rows: bool = False) -> dict:
        """Puts the games ``index`` (all if ``None``) at their start: ``start``
        (``[N]`` tensors, or the rows' own if ``given_rows``), the constructor's
        ``start``, or a random draw.
        Returns their new state, by attribute name."""
        if start is None:
            start = self._start
        p = self._rows(index)
        if start is None:
            count = self.num_envs if index is None else index.numel()
            u = torch.rand((3, count), generator=self._rng, dtype=self.state_dtype, device=self.device)
            start = rules.start_from_uniforms(u[0], u[1], u[2], p, self._xp)
        elif index is not None and not given_rows:
            start = tuple(x[index] for x in start)
        rs, theta_s, theta_d = start
        dtheta = rules.relative_angle(theta_s, theta_d, self._xp)
        values = {
            "rs": rs,
            "theta_s": theta_s,
            "theta_d": theta_d,
            "t": torch.zeros_like(rs),
            "r_birth": rs,
            "birth_region": region(rs, dtheta, p, self._xp),
            "last_outcome": torch.zeros_like(rs, dtype=torch.int64),
        }
        for name, value in values.items():
            if index is None:
                setattr(self, name, value.clone())
            else:
                getattr(self, name)[index] = value
        return values

    # -- step -------------------------------------------------------------------------------
    def _step(self, tensordict) -> TensorDict:
        stepping = tensordict.get("_step", None)
        if stepping is not None:
            stepping = stepping.reshape(self.num_envs)
            if stepping.all():
                stepping = None
        sizes, categorical, N, dtype = self._action_sizes, self.categorical_actions, self.num_envs, self.state_dtype
        dog = read_action(tensordict, "dog", sizes["dog"], categorical, N, dtype)
        sheep = read_action(tensordict, "sheep", sizes["sheep"], categorical, N, dtype)
        finished = self.last_outcome if stepping is None else self.last_outcome * stepping  # RUNNING is 0
        if finished.any():
            games = finished.nonzero().squeeze(-1)[:10].tolist()
            raise ValueError(f"step() on finished games {games}...: reset them first (step_and_maybe_reset does)")
        p, xp = self.params, self._xp
        dtheta = rules.relative_angle(self.theta_s, self.theta_d, xp)
        delta = rules.sheep_deflection(sheep, self.rs, dtheta, p, xp)
        frac = rules.dog_arc_fraction(dog, p, xp)
        rs, theta_s, theta_d, t, code, reward = rules.step(
            self.rs, self.theta_s, self.theta_d, self.t, self.r_birth, delta, frac, p, xp
        )
        if stepping is not None:
            before = (self.rs, self.theta_s, self.theta_d, self.t, self.last_outcome)
            rs, theta_s, theta_d, t, code = (
                torch.where(stepping, new, old) for new, old in zip((rs, theta_s, theta_d, t, code), before)
            )
            reward = torch.where(stepping, reward, 0.0)
        self.rs, self.theta_s, self.theta_d, self.t, self.last_outcome = rs, theta_s, theta_d, t, code
        return self._output(reward)

    # -- the lean path -----------------------------------------------------------------------
    # A trainer that keeps its own batches (population training) steps the games
    # with plain tensors: the same rules as _step, without TensorDicts, specs or
    # checks (the caller's actions must be valid), at a tenth of the cost.
    def advance(self, sheep_action: torch.Tensor, dog_action: torch.Tensor):
        """Step every game with ``[N]`` actions (integers or floats in [-1, 1], as
        the action sets say); returns the sheep's rewards and the outcome codes,
        ``[N]``. Finished games must be restarted (:meth:`restart`) before the next step."""
        p, xp = self.params, self._xp
        dtheta = rules.relative_angle(self.theta_s, self.theta_d, xp)
        delta = rules.sheep_deflection(sheep_action.to(self.state_dtype), self.rs, dtheta, p, xp)
        frac = rules.dog_arc_fraction(dog_action.to(self.state_dtype), p, xp)
        state = self.__dict__  # plain tensors: written past nn.Module's __setattr__ (a tenth of a step)
        state["rs"], state["theta_s"], state["theta_d"], state["t"], state["last_outcome"], reward = rules.step(
            self.rs, self.theta_s, self.theta_d, self.t, self.r_birth, delta, frac, p, xp
        )
        return reward, state["last_outcome"]

    def observe(self) -> torch.Tensor:
        """Every game's observation, ``[N, 7]`` float32 (the same for both agents)."""
        dtheta = rules.relative_angle(self.theta_s, self.theta_d, self._xp)
        return float32_columns(rules.observation(self.rs, dtheta, self.t, self.r_birth, self.params, self._xp))

    def relative_state(self):
        """``(rs, Δθ)`` of every game, ``[N]`` each: what eq. 11's dog reads."""
        return self.rs, rules.relative_angle(self.theta_s, self.theta_d, self._xp)

    def restart(self, index: torch.Tensor, uniforms: torch.Tensor | None = None) -> torch.Tensor:
        """Restart the games ``index`` (a 1-D tensor of positions) at random starts:
        from ``uniforms`` (``[3, len(index)]`` U[0, 1) draws, in the order of
        :func:`~dogsheep_marl.rules.start_from_uniforms`) if given, else from the
        env's generator. Returns their new observations, ``[len(index), 7]``."""
        start = None
        if uniforms is not None:
            u = uniforms.to(self.state_dtype)
            start = rules.start_from_uniforms(u[0], u[1], u[2], self._rows(index), self._xp)
        return self._features(self._restart(index, start, given_rows=True), index)[0]

    # -- output -----------------------------------------------------------------------------
    def _rows(self, index):
        """The parameters of the games ``index`` (all for ``None``)."""
        return self.params if index is None or isinstance(self.params, GameParams) else self.params.rows(index)

    def _features(self, games: dict | None = None, index=None):
        """What the agents see of some games (by default all), float32, per agent
        (the group's agent dimension left out): the observation ``[M, 7]``, the
        ``info`` entries ``[M]`` and the global state ``[M, 8]`` (``None`` unless
        ``return_state``). ``games`` holds their state by attribute name, as
        :meth:`_restart` returns it for the games ``index``."""
        p, xp = self._rows(index), self._xp
        rs, theta_s, theta_d, t, r_birth, code, birth = (
            getattr(self, name) if games is None else games[name] for name in STATE_ATTRIBUTES
        )
        dtheta = rules.relative_angle(theta_s, theta_d, xp)
        obs = float32_columns(rules.observation(rs, dtheta, t, r_birth, p, xp))
        info = {"outcome": code, "t": t, "birth_region": birth}
        info = {k: v.to(torch.float32) for k, v in info.items()}
        state = None
        if self.return_state:
            state = float32_columns(rules.global_state(rs, theta_s, theta_d, t, r_birth, p, xp))
        return obs, info, state

    def _output(self, sheep_reward=None) -> TensorDict:
        """The tensordict of every game's current state: observations, infos, done
        flags, the global state if asked, and the rewards of a step if given."""
        obs, info, state = self._features()
        return game_outputs(self.last_outcome, obs, info, state, sheep_reward, self.batch_size, self.device)

