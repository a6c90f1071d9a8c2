"""How much precision the oracle's knife-edge escapes need, and where a network loses them.

At η = 4.5 (continuous deflections) about 30% of the oracle's escapes have a margin of
0.13 distance units: every start from which the sheep can reach ``Δθ = π`` inside
``R/η`` (where it is angularly faster than the dog) escapes by circling there to the
antipode of the dog and then dashing, and that dash clears the capture distance by
0.13 (docs/training.md, *η = 4.5*). On the grade's first ``--episodes`` starts (seed 0)
this prints, beside the oracle, for the *knife* starts (the oracle's margin in
``(0, 0.5]``) and the *robust* ones (margin > 2), the share each sheep escapes:

- the oracle with Gaussian noise of ``σ`` added to its action (``a`` in ``[−1, 1]``),
  and the oracle's action scaled by ``k``: the precision the escape needs;
- each checkpoint alone, and two hybrids: the checkpoint inside ``R/η`` with the oracle
  outside (the circling), and the oracle inside with the checkpoint outside (the dash).

Run: ``python benchmarks/knife_edge.py --eta 4.5 results/eta4.5/checkpoints/ddpg_eta4.5_seed0.pt``.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from dogsheep_marl import evaluation, rules
from dogsheep_marl.analysis.oracle import solve
from dogsheep_marl.ops import NUMPY
from dogsheep_marl.params import GameParams
from dogsheep_marl.policies import ScriptedDog
from dogsheep_marl.rules import Outcome
from dogsheep_marl.training.checkpoint import load_policy
from dogsheep_marl.training.imitation_teacher import KNIFE, banded

ROBUST = 2.0  # distance units: the robust starts' margin above (KNIFE: the knife starts' at most)


def knife_edge_starts(eta: float, episodes: int):
    """``(params, solution, starts, knife, robust, margin)``: the continuous game at ``eta``, the
    oracle's solution, the grade's first ``episodes`` starts (seed 0), which of them are knife-edge
    (the oracle's margin in ``(0, KNIFE]``) and robust (margin > ``ROBUST``), and the margins."""
    params = GameParams(speed_ratio=eta, sheep_action="continuous")
    solution = solve(params)
    starts = evaluation.start_states(episodes, params, 0)
    margin = solution.value(starts[0], rules.relative_angle(starts[1], starts[2], NUMPY))
    return params, solution, starts, (margin > 0) & (margin <= KNIFE), margin > ROBUST, margin


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="*")
    parser.add_argument("--eta", type=float, default=4.5)
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--sigmas", type=float, nargs="*", default=[0.003, 0.01, 0.03])
    parser.add_argument("--scales", type=float, nargs="*", default=[0.99, 0.97])
    parser.add_argument("--hybrids", action=argparse.BooleanOptionalAction, default=True,
                        help="also the two hybrids of each checkpoint with the oracle")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    params, solution, starts, knife, robust, margin = knife_edge_starts(args.eta, args.episodes)
    oracle = solution.policy()
    inner = params.radius / params.speed_ratio  # where the sheep's angular speed at full turn is the dog's
    dog = ScriptedDog(params)
    base = None

    def row(name: str, sheep) -> None:
        nonlocal base
        escaped = evaluation.play(sheep, dog, params, starts)["outcome"] == Outcome.ESCAPED
        base = escaped.sum() if base is None else base
        print(f"| {name} | {escaped.mean():.4f} | {escaped.sum() / base:.1%} | {escaped[knife].mean():.3f} "
              f"| {escaped[robust].mean():.3f} |")

    plateau = np.median(margin[knife]) if knife.any() else float("nan")
    print(f"η = {args.eta:g}, {args.episodes:,} starts (seed 0): knife {knife.mean():.1%} (median margin "
          f"{plateau:.3f}), robust {robust.mean():.1%}; R/η = {inner:.2f}")
    print("| sheep | escape | of the oracle | knife starts escaped | robust starts escaped |")
    print("|---|---|---|---|---|")
    row("oracle", oracle)
    for sigma in args.sigmas:
        rng = np.random.default_rng(1)
        row(f"oracle + N(0, {sigma:g})", lambda obs, s=sigma, rng=rng: np.clip(
            np.asarray(oracle(obs)) + s * rng.standard_normal((obs.shape[0], 1)), -1, 1).astype(np.float32))
    for k in args.scales:
        row(f"oracle × {k:g}", lambda obs, k=k: (np.asarray(oracle(obs)) * k).astype(np.float32))
    for path in args.checkpoints:
        net = load_policy(path)
        row(path, net)
        if not args.hybrids:
            continue
        row(f"{path} inside R/η, oracle outside", banded(oracle, net, 0.0, inner, params.radius))
        row(f"oracle inside R/η, {path} outside", banded(oracle, net, inner, np.inf, params.radius))


if __name__ == "__main__":
    main()
