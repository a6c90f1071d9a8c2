"""The named policies of the spec: the scripted dog (eq. 11) and the baseline sheep.

Every policy is a plain callable from a batch of observations (shape ``(N, 7)``,
NumPy or torch) to a batch of actions in its agent's space, so the environment,
the evaluation, the TorchRL collectors and the oracle can all use it unchanged.
The decision rules themselves are element-wise functions of ``(rs, Δθ)`` taking an
array namespace ``xp``, written once for every backend.

Sheep policies decide a deflection ``δ``; :func:`deflection_to_action` turns it
into the env's sheep action set: continuous exactly, ``discrete`` to the nearest
deflection, the two-action sets to the nearer of their two deflections. A policy
that needs ``δ = 0`` is refused when it is made for an action set without it
(the two-action sets, and ``discrete`` with an even ``n_deflections``).
"""

from __future__ import annotations

import math

import numpy as np

from .ops import ops_for
from .params import GameParams

HALF_PI = math.pi / 2


# -- decision rules on (rs, Δθ) ------------------------------------------------------------
def _sign_plus(x, xp):
    """``sign`` with ``sign(0) = +1``."""
    return xp.where(x < 0, -1.0, 1.0)


def scripted_dog_fraction(dtheta, p: GameParams, xp):
    """Eq. 11, continuous: ``s = clip(R·Δθ/Vd, −1, 1)``; the dog runs along the
    shorter arc towards the sheep's radius at full speed and stops on it.
    ``Δθ ∈ (−π, π]``, so the tie at ``Δθ = π`` goes to ``+1``."""
    return xp.clip(dtheta * (p.radius / p.dog_speed), -1.0, 1.0)


def scripted_dog_discrete(dtheta, p: GameParams, xp):
    """Eq. 11, discrete: stay (0) if ``|Δθ| ≤ Vd/(2R)``, else 1 (counter-clockwise)
    for ``Δθ > 0`` and 2 for ``Δθ < 0``: the move leaving the smallest
    ``|Δθ'|``, ties to stay then +1, decided without rounding."""
    stay = xp.abs(dtheta) <= p.dog_speed / (2 * p.radius)
    return xp.where(stay, 0, xp.where(dtheta > 0, 1, 2))


def straight_deflection(rs, dtheta, p: GameParams, xp):
    """The paper's baseline 1: run straight out, ``δ = 0``."""
    return rs * 0.0


def kinematic_deflection(rs, dtheta, p: GameParams, xp):
    """Paper §4.2: inside M0, while eq. 15 is not yet met
    (``(R − rs)/vs ≥ |Δθ|·R/Vd``), run tangentially away from the dog; then run
    straight out."""
    turning = xp.logical_and(
        rs < p.r0, (p.radius - rs) / p.sheep_speed >= xp.abs(dtheta) * p.radius / p.dog_speed
    )
    return xp.where(turning, _sign_plus(dtheta, xp) * HALF_PI, 0.0)


def tangent_deflection(rs, dtheta, p: GameParams, xp):
    """The lady-in-the-lake escape: tangential inside ``r0``; outside, along the
    line tangent to the circle of radius ``r0``, ``δ = sign(Δθ)·arcsin(min(1, r0/rs))``."""
    ratio = xp.clip(p.r0 / xp.clip(rs, 1e-300, math.inf), 0.0, 1.0)
    # arcsin(x) = atan2(x, sqrt(1 − x²)), spelled so every namespace has it.
    outside = xp.atan2(ratio, xp.sqrt(1.0 - ratio * ratio))
    return _sign_plus(dtheta, xp) * xp.where(rs < p.r0, HALF_PI, outside)


# -- from observations to actions ---------------------------------------------------------
def decode(obs, p: GameParams):
    """``(rs, Δθ)`` in float64 from a batch of observations."""
    xp = ops_for(obs)
    if xp.name == "torch":
        obs = obs.double()
    else:
        obs = np.asarray(obs, np.float64)
    return obs[..., 0] * p.radius, obs[..., 3] * math.pi, xp


def _as_continuous(x, xp):
    if xp.name == "torch":
        return x.float().unsqueeze(-1)
    return np.asarray(x, np.float32)[..., None]


def _as_discrete(x, xp):
    if xp.name == "torch":
        return x.long()
    return np.asarray(x, np.int64)


def deflection_to_action(delta, rs, dtheta, p: GameParams, xp):
    """The sheep action of ``p.sheep_action`` whose deflection is nearest ``δ``."""
    kind = p.sheep_action
    if kind == "continuous":
        return _as_continuous(xp.clip(delta / HALF_PI, -1.0, 1.0), xp)
    if kind == "discrete":
        step = math.pi / (p.n_deflections - 1)
        # floor(x + 1/2): ties go to the larger deflection.
        k = -xp.ceil(-((delta + HALF_PI) / step) - 0.5)
        return _as_discrete(xp.clip(k, 0, p.n_deflections - 1), xp)
    return _as_discrete(xp.where(delta > 0, 1, 0), xp)


class Policy:
    """Base of the named policies: ``policy(obs_batch) -> action_batch``."""

    agent: str = ""

    def __init__(self, params: GameParams | None = None):
        self.params = params if params is not None else GameParams()

    def __call__(self, obs):
        raise NotImplementedError

    def __repr__(self):
        return f"{type(self).__name__}()"


class ScriptedDog(Policy):
    """The paper's eq. 11 pursuer, for either dog action set."""

    agent = "dog"

    def __call__(self, obs):
        _, dtheta, xp = decode(obs, self.params)
        if self.params.dog_action == "continuous":
            return _as_continuous(scripted_dog_fraction(dtheta, self.params, xp), xp)
        return _as_discrete(scripted_dog_discrete(dtheta, self.params, xp), xp)


class DeflectionSheep(Policy):
    """A sheep policy given by a deflection rule ``rule(rs, Δθ, params, xp)``."""

    agent = "sheep"
    rule = None
    needs_straight = True  # the rule asks for δ = 0, which two-action sets lack

    def __init__(self, params: GameParams | None = None):
        super().__init__(params)
        p = self.params
        if self.needs_straight and (
            p.sheep_action in ("attenuated", "fixed") or (p.sheep_action == "discrete" and p.n_deflections % 2 == 0)
        ):
            raise ValueError(
                f"{type(self).__name__} needs the deflection 0, which sheep_action={p.sheep_action!r}"
                f"{f' with n_deflections={p.n_deflections}' if p.sheep_action == 'discrete' else ''} cannot express;"
                " use 'continuous' or 'discrete' with an odd n_deflections"
            )

    def deflection(self, rs, dtheta, xp):
        return type(self).rule(rs, dtheta, self.params, xp)

    def __call__(self, obs):
        rs, dtheta, xp = decode(obs, self.params)
        return deflection_to_action(self.deflection(rs, dtheta, xp), rs, dtheta, self.params, xp)


class StraightSheep(DeflectionSheep):
    """Baseline 1: always run straight out."""

    rule = staticmethod(straight_deflection)


class KinematicSheep(DeflectionSheep):
    """Paper §4.2: out-turn the dog inside M0 until eq. 15 holds, then run straight."""

    rule = staticmethod(kinematic_deflection)


class TangentSheep(DeflectionSheep):
    """The classic lady-in-the-lake escape (beyond the paper)."""

    rule = staticmethod(tangent_deflection)
    needs_straight = False


def away_deflection(rs, dtheta, p: GameParams, xp):
    """Always turn away from the dog as far as the action set allows:
    ``δ = sign(Δθ)·π/2``, which :func:`deflection_to_action` maps to the
    largest deflection of the action set on that side (the two-action sets'
    positive or negative turn)."""
    return _sign_plus(dtheta, xp) * HALF_PI


class AwaySheep(DeflectionSheep):
    """A baseline for the two-action sets: the largest turn away from the dog, every step."""

    rule = staticmethod(away_deflection)
    needs_straight = False


class RandomSheep(DeflectionSheep):
    """A second baseline: ``δ ~ U[−π/2, π/2]`` each step, from its own generator."""

    needs_straight = False

    def __init__(self, params: GameParams | None = None, seed: int | None = None):
        super().__init__(params)
        self.seed(seed)

    def seed(self, seed: int | None):
        self.rng = np.random.default_rng(seed)

    def deflection(self, rs, dtheta, xp):
        u = self.rng.uniform(-HALF_PI, HALF_PI, size=np.shape(rs))
        if xp.name == "torch":
            import torch

            u = torch.as_tensor(u, dtype=rs.dtype, device=rs.device)
        return u


SHEEP_POLICIES = {
    "straight": StraightSheep,
    "random": RandomSheep,
    "kinematic": KinematicSheep,
    "tangent": TangentSheep,
    "away": AwaySheep,
}
DOG_POLICIES = {"scripted": ScriptedDog}


def make_policy(name: str, params: GameParams | None = None, **kwargs) -> Policy:
    """A named policy by name: a sheep in :data:`SHEEP_POLICIES` or a dog in
    :data:`DOG_POLICIES`."""
    table = {**SHEEP_POLICIES, **DOG_POLICIES}
    if name not in table:
        raise ValueError(f"unknown policy {name!r}; known: {sorted(table)}")
    return table[name](params, **kwargs)

