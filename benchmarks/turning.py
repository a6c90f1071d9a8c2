"""Where a continuous sheep loses to the lady-in-the-lake escape: inside r0 or outside.

Inside ``r0 = R/η`` (the birth region M0) the tangent sheep (``TangentSheep``) turns
fully, ``|a| = 1``, and escapes as often as the oracle does from there; outside, it runs
along the tangent to that circle. For each checkpoint this plays the first
``--episodes`` protocol starts (seed 0, the grade's) against the scripted dog and prints,
beside the oracle and the tangent sheep on the same starts:

- the escape rate from the starts inside ``r0`` and from those outside;
- the share of the starts where the sheep's first action is at full turn
  (``|a| > 0.999``, the grade's ``saturation_rate``) and how many of those are inside ``r0``;
- the median ``|a|`` over every step the sheep takes inside ``r0``.

Run: ``python benchmarks/turning.py --eta 4 results/paper/checkpoints/ddpg_eta4_seed*.pt``.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from dogsheep_marl import evaluation
from dogsheep_marl.analysis.oracle import solve
from dogsheep_marl.grading import SATURATED
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog, TangentSheep
from dogsheep_marl.rules import Outcome, Region
from dogsheep_marl.training.checkpoint import load_policy


def _split(escaped: np.ndarray, inside: np.ndarray) -> str:
    return f"{escaped.mean():.4f} | {escaped[inside].mean():.4f} | {escaped[~inside].mean():.4f}"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+")
    parser.add_argument("--eta", type=float, required=True, help="the speed ratio the checkpoints were trained at")
    parser.add_argument("--episodes", type=int, default=10_000)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    params = GameParams(speed_ratio=args.eta, sheep_action="continuous")
    starts = evaluation.start_states(args.episodes, params, 0)
    dog = ScriptedDog(params)
    tangent = evaluation.play(TangentSheep(params), dog, params, starts)
    inside = tangent["birth_region"] == Region.M0  # the starts inside r0

    def escapes(sheep) -> np.ndarray:
        return evaluation.play(sheep, dog, params, starts)["outcome"] == Outcome.ESCAPED

    print(f"η = {args.eta:g}, {args.episodes:,} starts, {inside.mean():.1%} of them inside r0 = {params.r0:g}")
    print("| sheep | escape | inside r0 | outside | full turn at start | of those inside r0 | median |a| inside r0 |")
    print("|---|---|---|---|---|---|---|")
    print(f"| oracle | {_split(escapes(solve(params).policy()), inside)} | | | |")
    print(f"| tangent | {_split(tangent['outcome'] == Outcome.ESCAPED, inside)} | | | 1 |")
    for path in args.checkpoints:
        policy = load_policy(path)
        turns = []

        def recording(obs, policy=policy, turns=turns):
            a = policy(obs)
            turns.append((obs[:, 0] * params.radius < params.r0, np.abs(np.asarray(a, np.float64).reshape(-1))))
            return a

        escaped = escapes(recording)
        first = turns[0][1]  # the first step's actions are at the starts, in order
        full = first > SATURATED
        in_r0 = np.concatenate([a[m] for m, a in turns])
        share_inside = (full & inside).sum() / full.sum() if full.any() else float("nan")
        print(f"| {path} | {_split(escaped, inside)} | {full.mean():.1%} | {share_inside:.1%} | {np.median(in_r0):.3f} |")


if __name__ == "__main__":
    main()
