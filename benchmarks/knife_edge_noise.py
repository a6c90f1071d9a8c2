"""How much exploration noise leaves the η = 4.5 knife-edge escapes in the game an RL learner plays?

Every RL fine-tune of the knife-edge recipe's network (``configs/imitation_knife_edge.yaml``)
that explores as DDPG or SAC do falls, within a few updates, to the escape rate of the robust
part of the game (about 0.33 of the validation starts, against the network's 0.466:
docs/training.md, *η = 4.5*). This measures the reason directly, without any learning: the
saved network plays the grade's first ``--episodes`` starts against eq. 11's dog with
Gaussian noise of standard deviation ``σ`` added to its pre-tanh output at every step (the
exploring action ``tanh(μ + σ·ε)`` of a squashed Gaussian, PPO's or SAC's), for each ``σ`` of
``--sigmas``, and the oracle plays the same starts. Where the noisy network's escapes fall to
the robust part's, the knife-edge escapes are not in the game that the learner's exploration
plays, and its returns carry no signal towards them.

    python benchmarks/knife_edge_noise.py                 # the shipped seed-0 recipe network
    python benchmarks/knife_edge_noise.py --checkpoint PATH --sigmas 0 0.001 0.01 --episodes 2000
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from dogsheep_marl import evaluation
from dogsheep_marl.analysis import oracle
from dogsheep_marl.policies import ScriptedDog
from dogsheep_marl.training import load_policy, models

SHIPPED = Path(__file__).resolve().parents[1] / "results" / "knife_edge" / "checkpoints" / "dagger_fourier_eta4.5_seed0.pt"


def noisy(net, sigma: float, seed: int):
    """The network's action ``tanh(z + σ·ε)``, ``z`` its pre-tanh output, ``ε`` standard normal draws."""
    g = torch.Generator().manual_seed(seed)

    def act(obs):
        with torch.no_grad():
            z = models.actor_preactivation(net, torch.as_tensor(obs, dtype=torch.float32))
            return torch.tanh(z + sigma * torch.randn(z.shape, generator=g)).numpy()

    return act


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=str(SHIPPED), help="a continuous sheep's checkpoint (default: %(default)s)")
    ap.add_argument("--sigmas", type=float, nargs="+", default=[0, 1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1])
    ap.add_argument("--episodes", type=int, default=2000, help="the grade's first starts played (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="the starts' seed, the grade's (default: %(default)s)")
    args = ap.parse_args(argv)
    if any(s < 0 for s in args.sigmas):
        ap.error(f"--sigmas must be >= 0, got {args.sigmas}")
    torch.set_num_threads(1)
    policy = load_policy(args.checkpoint)
    if models.is_discrete(policy.architecture["algorithm"]):
        ap.error(f"--checkpoint {args.checkpoint!r} holds a discrete sheep; this needs a continuous one")
    params, dog = policy.params, ScriptedDog(policy.params)
    start = time.perf_counter()
    best = evaluation.evaluate(oracle.solve(params).policy(), dog, params, args.episodes, args.seed)["escape_rate"]
    print(f"η = {params.speed_ratio:g}, the grade's first {args.episodes:,} starts (seed {args.seed}): "
          f"the oracle escapes {best:.4f}")
    print("| σ (pre-tanh) | escape rate [95% interval] | fraction of the oracle |")
    print("|---|---|---|")
    for sigma in args.sigmas:
        r = evaluation.evaluate(noisy(policy.network, sigma, args.seed + 1), dog, params, args.episodes, args.seed)
        print(f"| {sigma:g} | {r['escape_rate']:.4f} [{r['ci_low']:.4f}, {r['ci_high']:.4f}] | "
              f"{r['escape_rate'] / best:.1%} |", flush=True)
    print(f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
