"""Action spaces and the checks that turn a user's action into a float64 number.

An accepted action is a finite real number inside its space: for a continuous
space a Python number, a NumPy scalar, or an array of shape ``()`` or ``(1,)`` of
a float dtype; for a discrete space an integer (Python or NumPy, not ``bool``)
in range. Anything else raises :class:`ValueError` naming the agent.
"""

from __future__ import annotations

import numbers

import numpy as np
from gymnasium import spaces

from .params import GameParams

N_DOG_DISCRETE = 3  # 0 stay, 1 counter-clockwise, 2 clockwise


def sheep_action_space(p: GameParams) -> spaces.Space:
    if p.sheep_action == "continuous":
        return spaces.Box(-1.0, 1.0, (1,), np.float32)
    if p.sheep_action == "discrete":
        return spaces.Discrete(p.n_deflections)
    return spaces.Discrete(2)


def dog_action_space(p: GameParams) -> spaces.Space:
    if p.dog_action == "continuous":
        return spaces.Box(-1.0, 1.0, (1,), np.float32)
    return spaces.Discrete(N_DOG_DISCRETE)


def _refuse(agent: str, action, allowed: str):
    raise ValueError(f"invalid action for {agent}: {action!r}; {allowed}")


def check_continuous(agent: str, action) -> float:
    """A continuous action in [−1, 1] as a float."""
    kind = type(action)
    if kind is float or kind is int:
        value = float(action)
    elif isinstance(action, np.ndarray):
        if action.shape not in ((), (1,)) or action.dtype.kind != "f":
            _refuse(agent, action, "expected a float array of shape () or (1,) with a value in [-1, 1]")
        value = float(action.reshape(()))
    elif isinstance(action, numbers.Real) and not isinstance(action, (bool, np.bool_)):
        value = float(action)
    else:
        _refuse(agent, action, "expected a real number in [-1, 1] (not a bool)")
    if not (-1.0 <= value <= 1.0):  # also refuses NaN
        _refuse(agent, action, "expected a finite value in [-1, 1]")
    return value


def check_discrete(agent: str, action, n: int) -> int:
    """A discrete action in ``range(n)`` as an int."""
    kind = type(action)
    if kind is int:
        value = action
    elif isinstance(action, np.integer):
        value = int(action)
    elif isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        value = int(action)
    else:
        _refuse(agent, action, f"expected an integer in [0, {n - 1}] (Python or NumPy, not a bool)")
    if not 0 <= value < n:
        _refuse(agent, action, f"expected an integer in [0, {n - 1}]")
    return value


def sheep_action_checker(p: GameParams):
    """A function ``(agent, action) -> number`` for the sheep's action set."""
    if p.sheep_action == "continuous":
        return check_continuous
    n = p.n_deflections if p.sheep_action == "discrete" else 2
    return lambda agent, action: check_discrete(agent, action, n)


def dog_action_checker(p: GameParams):
    """A function ``(agent, action) -> number`` for the dog's action set."""
    if p.dog_action == "continuous":
        return check_continuous
    return lambda agent, action: check_discrete(agent, action, N_DOG_DISCRETE)

