"""``dogsheep_v0``: the dog–sheep game, PettingZoo style (``env``, ``raw_env``, ``parallel_env``)."""

from pettingzoo.utils import OrderEnforcingWrapper
from pettingzoo.utils.conversions import parallel_to_aec

from .envs.dogsheep import AGENTS, DOG, SHEEP, DogSheepEnv

__all__ = ["AGENTS", "DOG", "SHEEP", "DogSheepEnv", "env", "parallel_env", "raw_env"]


def parallel_env(**kwargs) -> DogSheepEnv:
    """The parallel env, the game's native form. Keywords: see :class:`DogSheepEnv`."""
    return DogSheepEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC view of :func:`parallel_env`, without wrappers."""
    return parallel_to_aec(DogSheepEnv(**kwargs))


def env(**kwargs):
    """The AEC view with PettingZoo's order enforcement. Actions are validated by
    the game itself (a ``ValueError``), so no out-of-bounds wrapper is added."""
    return OrderEnforcingWrapper(raw_env(**kwargs))
