"""The oracle's resolution and the actions its DP tries: how finely a solve looks.

:class:`Resolution` (and the named ones, :data:`RESOLUTIONS`) sets the grid
(angles, radial layers) and, for the ``"continuous"`` action sets, how many
actions are tried and refined; :func:`action_values` and :func:`dog_candidates`
are the sheep's and the min-max dog's actions at a resolution. The method they
resolve is described in :mod:`dogsheep_marl.analysis.oracle`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import GameParams


@dataclass(frozen=True)
class Resolution:
    """The DP's resolution: ``n_theta`` angles and ``radial`` layers per ``vs²``
    of ``rs²``; for the ``"continuous"`` action set, ``n_actions`` evenly spaced
    actions refined ``refine`` times around the best (each time trying the two
    actions half the last spacing either side of it), so the deflection is
    resolved to ``π / ((n_actions − 1)·2^refine)``. ``n_dog_actions``: only for
    :func:`solve_best_dog` with the ``"continuous"`` dog action set, the evenly
    spaced arc fractions in ``[−1, 1]`` the min-max dog chooses from (besides
    eq. 11's own choice); :func:`solve` ignores it, and it is not in its cache key."""

    n_theta: int = 720
    n_actions: int = 33
    refine: int = 4
    radial: int = 1
    n_dog_actions: int = 33

    def __post_init__(self):
        for name, lowest in (("n_theta", 8), ("n_actions", 3), ("refine", 0), ("radial", 1), ("n_dog_actions", 3)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lowest:
                raise ValueError(f"invalid Resolution.{name}={v!r}: must be an integer >= {lowest}")
        if self.n_theta % 2:
            raise ValueError(f"invalid Resolution.n_theta={self.n_theta}: must be even (nodes at Δθ = 0 and π)")
        if self.n_actions % 2 == 0:
            raise ValueError(
                f"invalid Resolution.n_actions={self.n_actions}: must be odd (the straight run δ = 0 included)"
            )
        if (self.n_actions - 1) * 2**self.refine > 2**20:
            raise ValueError(
                f"invalid Resolution(n_actions={self.n_actions}, refine={self.refine}): "
                "(n_actions - 1) * 2**refine must be <= 2**20, finer than float32 actions can tell apart"
            )
        if self.n_dog_actions % 2 == 0:
            raise ValueError(
                f"invalid Resolution.n_dog_actions={self.n_dog_actions}: must be odd (standing still, s = 0, included)"
            )


RESOLUTIONS = {
    "coarse": Resolution(n_theta=180, n_actions=17, refine=2, radial=1, n_dog_actions=17),
    "default": Resolution(n_theta=720, n_actions=33, refine=4, radial=1, n_dog_actions=33),
    "fine": Resolution(n_theta=1440, n_actions=65, refine=5, radial=2, n_dog_actions=65),
}


def resolution_named(resolution) -> Resolution:
    if resolution is None:
        return RESOLUTIONS["default"]
    if isinstance(resolution, Resolution):
        return resolution
    if isinstance(resolution, str) and resolution in RESOLUTIONS:
        return RESOLUTIONS[resolution]
    raise ValueError(f"invalid resolution={resolution!r}: must be None, a Resolution or one of {sorted(RESOLUTIONS)}")


def action_values(params: GameParams, resolution: Resolution) -> np.ndarray:
    """The sheep actions the DP tries first, as float64 numbers of the env's
    action space: ``n_actions`` evenly spaced values in ``[−1, 1]`` for
    ``"continuous"``, every action otherwise."""
    kind = params.sheep_action
    if kind == "continuous":
        return np.linspace(-1.0, 1.0, resolution.n_actions)
    return np.arange(params.n_deflections if kind == "discrete" else 2, dtype=np.float64)


def dog_candidates(params: GameParams, resolution: Resolution) -> np.ndarray:
    """The arc fractions the min-max dog of :func:`solve_best_dog` chooses
    from at every state, besides eq. 11's own choice there: for the
    ``"continuous"`` dog action set ``n_dog_actions`` evenly spaced values in
    ``[−1, 1]`` (rounded to float32, as the dog's policy hands them to the
    environment), for ``"discrete"`` its three actions' ``0, +1, −1``."""
    if params.dog_action == "continuous":
        return np.linspace(-1.0, 1.0, resolution.n_dog_actions).astype(np.float32).astype(np.float64)
    return np.array([0.0, 1.0, -1.0])
