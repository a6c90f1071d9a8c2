"""Where the η = 4.5 knife-edge escapes need their precision: the circling, or the dash?

At η = 4.5 (continuous deflections) the oracle escapes about a third of its starts by 0.13
distance units (``benchmarks/knife_edge.py``): it circles inside ``r0 = R/η`` until the dog
is exactly at its antipode, leaves ``r0`` there and dashes. This benchmark takes the two
phases apart with a closed-form controller for the first:

**The deadbeat hold** (:class:`dogsheep_marl.training.imitation_teacher.DeadbeatHold`, imitation's
``teacher=hold`` inside ``r0``). Inside ``r0``, with ``ε = π − |Δθ|`` the
sheep's distance from the dog's antipode, eq. 11's dog runs at full speed towards the sheep,
moving ``ω = Vd/R`` a step. The sheep chooses the deflection whose angular move
``φ = atan2(vs·sin δ, rs + vs·cos δ)`` (the spec's step) is ``φ* = ε + ω``, which puts the dog
exactly at the antipode after the step: ``δ = φ* + arcsin(rs·sin φ*/vs)``, turned away from the
dog (``sign(Δθ)``); where no deflection reaches ``φ*`` it turns fully (``π/2``). From ``r0``
on it runs along the line tangent to the circle of radius ``r0`` (the tangent sheep's dash).

It prints, on the grade's first ``--episodes`` starts (seed 0), for each sheep the share of
the oracle's escapes it takes, of the knife starts (the oracle's margin in ``(0, 0.5]``) and of
the robust ones (margin > 2):

- the oracle, the tangent sheep, and the deadbeat hold with its tangent dash;
- hybrids: the hold inside ``r0`` with the oracle outside, and the oracle inside with the
  tangent dash outside;
- the hold with its dash, the oracle taking over on one band of the sheep's radius;
- the hold inside with the oracle outside, its action on ``[--band-lo, --band-hi)`` shifted
  by ``b`` (``+``: more tangential): how far off the dash's action may be there.

Run: ``python benchmarks/knife_edge_hold.py`` (about a minute on one core).
"""

from __future__ import annotations

import argparse
import math

import torch

from knife_edge import knife_edge_starts

from dogsheep_marl import evaluation
from dogsheep_marl.policies import ScriptedDog, TangentSheep
from dogsheep_marl.training.imitation_teacher import DeadbeatHold, banded
from dogsheep_marl.rules import Outcome

BANDS = ((44.44, 46.0), (44.44, 50.0), (44.44, 100.0), (50.0, 200.0), (100.0, 200.0))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--eta", type=float, default=4.5)
    parser.add_argument("--episodes", type=int, default=3000)
    parser.add_argument("--band-lo", type=float, default=100.0)
    parser.add_argument("--band-hi", type=float, default=200.0)
    parser.add_argument("--shifts", type=float, nargs="*", default=[-0.03, -0.01, -0.004, -0.001, 0.001, 0.002, 0.004])
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    params, solution, starts, knife, robust, _ = knife_edge_starts(args.eta, args.episodes)
    oracle = solution.policy()
    dog, hold, tangent = ScriptedDog(params), DeadbeatHold(params), TangentSheep(params)
    base = None

    def row(name: str, sheep) -> None:
        nonlocal base
        escaped = evaluation.play(sheep, dog, params, starts)["outcome"] == Outcome.ESCAPED
        base = escaped.sum() if base is None else base
        print(f"| {name} | {escaped.sum() / base:.1%} | {escaped[knife].mean():.3f} | {escaped[robust].mean():.3f} |",
              flush=True)

    print(f"η = {args.eta:g}, {args.episodes:,} grade starts (seed 0): knife {knife.mean():.1%}, robust {robust.mean():.1%}; "
          f"r0 = {params.r0:.2f}")
    print("| sheep | of the oracle | knife starts escaped | robust starts escaped |\n|---|---|---|---|")
    row("oracle", oracle)
    row("tangent sheep", tangent)
    row("deadbeat hold, tangent dash", hold)
    row("deadbeat hold inside r0, oracle outside", banded(hold, oracle, params.r0, math.inf, params.radius))
    row("oracle inside r0, tangent dash outside", banded(oracle, tangent, params.r0, math.inf, params.radius))
    for lo, hi in BANDS:
        row(f"deadbeat hold and dash, the oracle on [{lo:g}, {hi:g})", banded(hold, oracle, lo, hi, params.radius))
    composite = banded(hold, oracle, params.r0, math.inf, params.radius)
    for b in args.shifts:
        row(f"hold inside, oracle outside, shifted {b:+g} on [{args.band_lo:g}, {args.band_hi:g})",
            banded(composite, oracle, args.band_lo, args.band_hi, params.radius, b))


if __name__ == "__main__":
    main()
