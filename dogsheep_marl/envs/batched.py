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
"""

from __future__ import annotations

import torch
from gymnasium.spaces import Discrete
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from .. import rules
from ..compat import new_tensordict
from ..actions import dog_action_space, sheep_action_space
from ..rules import region
from ..ops import torch_ops
from ..params import PARAM_NAMES, GameBatch, GameParams
from ..rules import Outcome
from .dogsheep import DOG, SHEEP, START_KEYS, asks_for_start

GROUP_MAP = {"dog": [DOG], "sheep": [SHEEP]}
"""The groups, as ``PettingZooWrapper`` forms them from the agent names ``dog_0``, ``sheep_0``."""
GROUPS = tuple(GROUP_MAP)
INFO_KEYS = ("outcome", "t", "birth_region")
DONE_KEYS = ("done", "terminated", "truncated")
STATE_DTYPES = {"float64": torch.float64, "float32": torch.float32}
STATE_ATTRIBUTES = ("rs", "theta_s", "theta_d", "t", "r_birth", "last_outcome", "birth_region")
"""The attributes that hold the games' state, ``[N]`` tensors."""


def action_sizes(p: GameParams) -> dict[str, int | None]:
    """Per group, the number of discrete actions, or ``None`` where the action is continuous."""
    spaces = {"dog": dog_action_space(p), "sheep": sheep_action_space(p)}
    return {g: int(s.n) if isinstance(s, Discrete) else None for g, s in spaces.items()}


def _action_spec(n: int | None, categorical: bool):
    """One agent's action spec, as ``PettingZooWrapper`` converts the Gymnasium space."""
    if n is None:
        return Bounded(low=-1.0, high=1.0, shape=(1, 1), dtype=torch.float32)
    if categorical:
        return Categorical(n, shape=(1,), dtype=torch.int64)
    return OneHot(n, shape=(1, n), dtype=torch.int64)


def _bounded(bounds, shape) -> Bounded:
    low, high = (torch.tensor(b, dtype=torch.float32).expand(shape).clone() for b in bounds)
    return Bounded(low=low, high=high, shape=shape, dtype=torch.float32)


def unbatched_specs(
    p: GameParams, categorical_actions: bool = True, return_state: bool = False
) -> dict[str, Composite]:
    """The specs of one game, laid out as ``PettingZooWrapper`` lays them out
    (``batch_size=[]``): ``{"full_observation_spec", "full_action_spec",
    "full_reward_spec", "full_done_spec"}``."""
    flag = lambda shape: Categorical(2, shape=shape, dtype=torch.bool)  # noqa: E731
    obs = _bounded(rules.observation_bounds(p), (1, rules.N_OBS))
    info = Composite({k: Unbounded(shape=(1,), dtype=torch.float32) for k in INFO_KEYS}, shape=(1,))
    observation = Composite({g: Composite(observation=obs.clone(), info=info.clone(), shape=(1,)) for g in GROUPS})
    if return_state:
        observation["state"] = _bounded(rules.state_bounds(p), (rules.N_STATE,))
    sizes = action_sizes(p)
    action = Composite(
        {g: Composite(action=_action_spec(sizes[g], categorical_actions), shape=(1,)) for g in GROUPS}
    )
    reward = Composite({g: Composite(reward=Unbounded(shape=(1, 1), dtype=torch.float32), shape=(1,)) for g in GROUPS})
    done = Composite({k: flag((1,)) for k in DONE_KEYS})
    for g in GROUPS:
        done[g] = Composite({k: flag((1, 1)) for k in DONE_KEYS}, shape=(1,))
    return {
        "full_observation_spec": observation,
        "full_action_spec": action,
        "full_reward_spec": reward,
        "full_done_spec": done,
    }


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
                spec = _widest([s[name] for s in specs])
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
        # Every ended game restarts, so no game is done any more and every outcome
        # is 0. The groups are rebuilt, keeping what else they hold (the actions,
        # a policy's outputs), rather than set entry by entry, which validates
        # each entry and costs more than the restart itself at small N. As in
        # _output, the groups share what is the same for both agents.
        running = torch.zeros_like(tensordict.get("done"))
        for key in DONE_KEYS:
            tensordict.set(key, running.clone())
        device = self.device
        first = tensordict.get(GROUPS[0])
        shared = {key: running.unsqueeze(-1).clone() for key in DONE_KEYS}
        shared["observation"] = _with_rows(first.get("observation"), index, obs.unsqueeze(1))
        first_info = first.get("info")
        restarted_info = {"outcome": torch.zeros_like(first_info.get("outcome"))}
        for key in ("t", "birth_region"):
            restarted_info[key] = _with_rows(first_info.get(key), index, fresh_info[key].unsqueeze(-1))
        for g in GROUPS:
            group = tensordict.get(g)
            entries = dict(group.items())
            entries.update(shared)
            info = dict(entries["info"].items())
            info.update(restarted_info)
            entries["info"] = new_tensordict(info, group.batch_size, device)
            tensordict.set(g, new_tensordict(entries, group.batch_size, device))
        if state is not None:
            tensordict.set("state", _with_rows(tensordict.get("state"), index, state))
        return tensordict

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
    def _action(self, tensordict, group: str):
        """A group's actions as a ``[N]`` tensor of the state's dtype, after checking them."""
        action = tensordict.get((group, "action"), None)
        n = self._action_sizes[group]
        N = self.num_envs
        if n is None:
            space, shape = "floats in [-1, 1]", (N, 1, 1)
        elif self.categorical_actions:
            space, shape = f"integers in [0, {n - 1}]", (N, 1)
        else:
            space, shape = f"one-hot integer vectors of length {n}", (N, 1, n)
        expected = f"expected {space} of shape {shape}"
        if action is None:
            raise ValueError(f"missing action for group {group!r}: {expected}")
        if tuple(action.shape) != shape:
            raise ValueError(f"invalid action for group {group!r}: shape {tuple(action.shape)}, {expected}")
        integral = not (action.is_floating_point() or action.is_complex() or action.dtype == torch.bool)
        if (n is None) == integral:
            raise ValueError(f"invalid action for group {group!r}: dtype {action.dtype}, {expected}")
        low, high = (-1.0, 1.0) if n is None else (0, n - 1 if self.categorical_actions else 1)
        # One pass over the batch for the common, valid case; NaN fails both tests.
        least, most = torch.aminmax(action)
        valid = bool(least >= low) and bool(most <= high)
        if valid and n is not None and not self.categorical_actions:
            valid = bool((action.sum(-1) == 1).all())
        if not valid:
            bad = ~((action >= low) & (action <= high))
            if n is not None and not self.categorical_actions:
                bad = bad | (action.sum(-1, keepdim=True) != 1)
            game = int(bad.reshape(N, -1).any(-1).nonzero()[0])
            raise ValueError(f"invalid action for group {group!r} in game {game}: {action[game].tolist()}; {expected}")
        if n is not None and not self.categorical_actions:
            action = action.argmax(-1)
        return action.reshape(N).to(self.state_dtype)

    def _step(self, tensordict) -> TensorDict:
        stepping = tensordict.get("_step", None)
        if stepping is not None:
            stepping = stepping.reshape(self.num_envs)
            if stepping.all():
                stepping = None
        dog = self._action(tensordict, "dog")
        sheep = self._action(tensordict, "sheep")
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
        N, device = self.num_envs, self.device
        code = self.last_outcome
        done = code != int(Outcome.RUNNING)
        truncated = code == int(Outcome.TRUNCATED)
        flags = {"done": done, "terminated": done & ~truncated, "truncated": truncated}
        obs, info, state = self._features()
        per_agent = torch.Size((N, 1))
        out = {k: v.unsqueeze(-1) for k, v in flags.items()}
        if sheep_reward is not None:
            sheep = sheep_reward.to(torch.float32).reshape(N, 1, 1)
            rewards = {"dog": -sheep, "sheep": sheep}
        # What is the same for both agents is one tensor in both groups (see the class docstring).
        shared = {k: v.reshape(N, 1, 1).clone() for k, v in flags.items()}
        shared["observation"] = obs.unsqueeze(1)
        info = {k: v.unsqueeze(-1) for k, v in info.items()}
        for g in GROUPS:
            group = dict(shared)
            group["info"] = new_tensordict(info, per_agent, device)
            if sheep_reward is not None:
                group["reward"] = rewards[g]
            out[g] = new_tensordict(group, per_agent, device)
        if state is not None:
            out["state"] = state
        # Every entry is built here with the spec's shapes, so the validation a
        # public constructor does (a tenth of a step at small N) is skipped.
        return new_tensordict(out, self.batch_size, device)


def _widest(specs):
    """The spec whose bounded entries span all of ``specs``' bounds (same keys and shapes)."""
    out = specs[0].clone()
    for key, spec in out.items(True, True):
        if isinstance(spec, Bounded):
            low = torch.stack([s[key].space.low for s in specs]).amin(0)
            high = torch.stack([s[key].space.high for s in specs]).amax(0)
            out[key] = Bounded(low=low, high=high, shape=spec.shape, dtype=spec.dtype)
    return out


def _with_rows(values, index, rows):
    """A copy of ``values`` with the rows ``index`` replaced by ``rows``."""
    values = values.clone()
    values[index] = rows
    return values


def float32_columns(columns):
    """``[M, K]`` float32 from K columns of shape ``[M]``: columns of one shape and dtype
    stacked, then converted (one conversion per element, as a column's write does: the
    same numbers; about a third of the time of K strided writes at ``M = 1`` with
    PyTorch 2.13), others written one column at a time (broadcasting)."""
    first = columns[0]
    if all(isinstance(c, torch.Tensor) and c.shape == first.shape and c.dtype == first.dtype for c in columns) \
            and first.dim() == 1:
        return torch.stack(columns, -1).to(torch.float32)
    out = torch.empty((first.shape[0], len(columns)), dtype=torch.float32, device=first.device)
    for j, column in enumerate(columns):
        out[:, j] = column
    return out
