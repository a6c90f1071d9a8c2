"""The dogs the oracle answers, as vectorised functions of the relative state ``(rs, Δθ)``.

Eq. 11's scripted dog (:func:`scripted_dog`), any policy with its time features
frozen (:func:`policy_on_states`, :func:`dog_from_policy`), and such a dog read
at every node of the oracle's grid (:func:`dog_on_grid`). Why a dog that reads
the time features is solved frozen: :mod:`dogsheep_marl.analysis.oracle`.
"""

from __future__ import annotations

import numpy as np

from .. import rules
from ..ops import NUMPY
from ..params import GameParams
from ..policies import scripted_dog_discrete, scripted_dog_fraction
from .oracle_grid import LayerGrid


def scripted_dog(params: GameParams):
    """Eq. 11's dog for ``params.dog_action`` as a function ``(rs, Δθ) -> s``."""
    if params.dog_action == "continuous":
        return lambda rs, dtheta: scripted_dog_fraction(dtheta, params, NUMPY)
    return lambda rs, dtheta: rules.dog_arc_fraction(scripted_dog_discrete(dtheta, params, NUMPY), params, NUMPY)


def policy_on_states(policy, params: GameParams, t: float = 0.0, r_birth: float | None = None):
    """A policy (observation batch → action batch) as a function ``(rs, Δθ) ->
    action`` (float64 numbers of its action space, the states' shape), its time
    features frozen: step ``t`` and birth radius ``r_birth`` (``None``: the
    sheep's current radius, as on an episode's first step). The observations
    are float32, as the environment gives them."""
    def act(rs, dtheta):
        rs, dtheta = np.broadcast_arrays(np.asarray(rs, np.float64), np.asarray(dtheta, np.float64))
        born = rs if r_birth is None else np.full(rs.shape, float(r_birth))
        clock = np.full(rs.size, float(t))
        obs = np.stack(rules.observation(rs.ravel(), dtheta.ravel(), clock, born.ravel(), params, NUMPY), axis=-1)
        action = policy(obs.astype(np.float32))
        if hasattr(action, "detach"):
            action = action.detach().cpu().numpy()
        return np.asarray(action, np.float64).reshape(rs.shape)

    return act


def dog_from_policy(policy, params: GameParams, t: float = 0.0, r_birth: float | None = None):
    """A dog policy (observation batch → action batch) as a function
    ``(rs, Δθ) -> s``, its time features frozen (:func:`policy_on_states`)."""
    act = policy_on_states(policy, params, t, r_birth)
    return lambda rs, dtheta: rules.dog_arc_fraction(act(rs, dtheta), params, NUMPY)


def dog_on_grid(dog, grid: LayerGrid) -> np.ndarray:
    """The dog's arc fraction at every node, checked."""
    rs, dtheta = np.meshgrid(grid.rs, grid.dtheta, indexing="ij")
    s = np.asarray(dog(rs, dtheta), np.float64)
    try:
        s = np.broadcast_to(s, rs.shape)
    except ValueError:
        raise ValueError(f"invalid dog: returned shape {s.shape} for states of shape {rs.shape}") from None
    if not np.all(np.abs(s) <= 1.0):  # also refuses NaN
        raise ValueError("invalid dog: its arc fraction s must be finite and in [-1, 1]")
    return np.ascontiguousarray(s)
