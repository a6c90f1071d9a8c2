"""The TorchRL environment a learner trains in, and its exact snapshot for resuming.

Two backends give the same keys, shapes and dtypes (groups ``dog`` and ``sheep``,
one agent each):

* ``pettingzoo``: ``torchrl.envs.PettingZooWrapper`` around
  ``dogsheep_v0.parallel_env`` (one game);
* ``batched``: :class:`dogsheep_marl.envs.batched.BatchedDogSheepEnv` (``N``
  games stepped at once on torch tensors).

TorchRL does not serialise a running environment (a resumed collector starts a
fresh trajectory), so :func:`game_state` and :func:`restore_game_state` capture
the game's state and random generator themselves: a resumed run then goes on
from the very step where its checkpoint was taken.
"""

from __future__ import annotations

import warnings

import torch
from torchrl.envs import EnvBase, PettingZooWrapper

from .. import dogsheep_v0
from ..compat import wrapped_env
from ..envs.batched import GROUP_MAP, BatchedDogSheepEnv
from ..params import GameParams

GROUPS = tuple(GROUP_MAP)
# The attributes holding a game's state, in both backends.
STATE_ATTRIBUTES = ("rs", "theta_s", "theta_d", "t", "r_birth", "birth_region", "last_outcome")


def make_env(params: GameParams, backend: str = "pettingzoo", num_envs: int = 1, seed: int = 0) -> EnvBase:
    """The game as a TorchRL env with groups ``dog`` and ``sheep``, seeded."""
    if backend == "pettingzoo":
        if num_envs != 1:
            raise ValueError(f"invalid num_envs={num_envs!r}: the pettingzoo backend runs one game")
        with warnings.catch_warnings():
            # TorchRL warns for any PettingZoo but 1.24.3; the project's env tests cover 1.27.
            warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
            return PettingZooWrapper(
                dogsheep_v0.parallel_env(**params.as_dict()),
                group_map={g: list(agents) for g, agents in GROUP_MAP.items()},
                categorical_actions=True,
                seed=seed,
            )
    if backend == "batched":
        return BatchedDogSheepEnv(num_envs, seed=seed, **params.as_dict())
    raise ValueError(f"invalid backend={backend!r}: must be 'pettingzoo' or 'batched'")


def _game(env: EnvBase):
    """The object holding the game's state attributes."""
    return env if isinstance(env, BatchedDogSheepEnv) else wrapped_env(env)  # the wrapped parallel env


def game_state(env: EnvBase) -> dict:
    """The game's state and random generator, as plain values and tensors."""
    game = _game(env)
    state = {}
    for name in STATE_ATTRIBUTES:
        value = getattr(game, name)
        state[name] = value.clone() if isinstance(value, torch.Tensor) else value
    if not isinstance(env, BatchedDogSheepEnv):
        state["agents"] = list(game.agents)
    state["rng"] = game.random_state()
    return state


def restore_game_state(env: EnvBase, state: dict) -> None:
    """Put back a state taken by :func:`game_state` from an env of the same kind."""
    game = _game(env)
    for name in STATE_ATTRIBUTES:
        value = state[name]
        setattr(game, name, value.clone() if isinstance(value, torch.Tensor) else value)
    if not isinstance(env, BatchedDogSheepEnv):
        game.agents = list(state["agents"])
    game.set_random_state(state["rng"])
