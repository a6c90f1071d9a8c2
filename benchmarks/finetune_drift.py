"""How far did a fine-tune move a sheep's network from the one it started from?

For an RL run started from another network (``model.init_actor``: the knife-edge preset's
``ppo_recipe`` rows, started from ``dagger_fourier``), this compares the two checkpoints: the
relative change of the weights (``‖w − w₀‖ / ‖w₀‖`` over all trained parameters) and the change
of the greedy action along the starting network's own games against eq. 11's dog, on the
grade's first ``--episodes`` starts (every state those games visit): its mean and largest
``|a − a₀|``, and the share of states where it passes ``--window``. At η = 4.5 the knife-edge
escapes tolerate a steady error of about a thousandth on the dash's end (docs/training.md,
*η = 4.5*), so a fine-tune that keeps them moves the action by less than that there.

    python benchmarks/finetune_drift.py --runs runs/knife_edge --row ppo_recipe --start dagger_fourier
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from dogsheep_marl import evaluation
from dogsheep_marl.policies import ScriptedDog
from dogsheep_marl.report.sweep import run_dir
from dogsheep_marl.training import load_policy


def visited(policy, params, episodes: int, seed: int) -> np.ndarray:
    """Every observation the sheep ``policy`` sees in its games on the grade's first ``episodes`` starts."""
    seen = []

    def sheep(obs):
        seen.append(np.asarray(obs, dtype=np.float32).copy())
        return policy(obs)

    evaluation.evaluate(sheep, ScriptedDog(params), params, episodes, seed)
    return np.concatenate(seen)


def drift(start_path: str, tuned_path: str, episodes: int, seed: int, window: float) -> dict:
    start, tuned = load_policy(start_path), load_policy(tuned_path)
    w0 = torch.cat([p.detach().flatten() for p in start.network.parameters()])
    w = torch.cat([p.detach().flatten() for p in tuned.network.parameters()])
    obs = torch.as_tensor(visited(start, start.params, episodes, seed))
    with torch.no_grad():
        da = (tuned.network(obs) - start.network(obs)).abs().flatten()
    return {"weights": float((w - w0).norm() / w0.norm()), "states": int(obs.shape[0]),
            "mean": float(da.mean()), "max": float(da.max()), "past": float((da > window).float().mean())}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", required=True, help="a preset's runs folder (train/reproduce.py --runs)")
    ap.add_argument("--row", required=True, help="the fine-tuned row")
    ap.add_argument("--start", required=True, help="the row whose networks started it")
    ap.add_argument("--eta", type=float, default=4.5)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--episodes", type=int, default=1000, help="the grade's first starts played (default: %(default)s)")
    ap.add_argument("--window", type=float, default=1e-3, help="an action change counted as large (default: %(default)s)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    print(f"{args.row} against {args.start} at η = {args.eta:g}: the start's games on the grade's first "
          f"{args.episodes:,} starts")
    print(f"| seed | weights moved (relative) | states | mean |Δa| | largest |Δa| | share |Δa| > {args.window:g} |")
    print("|---|---|---|---|---|---|")
    for seed in args.seeds:
        paths = [run_dir(Path(args.runs), row, args.eta, seed) / "checkpoint.pt" for row in (args.start, args.row)]
        missing = [str(p) for p in paths if not p.is_file()]
        if missing:
            ap.error(f"no checkpoint at {missing}: train the preset first (train/reproduce.py)")
        d = drift(str(paths[0]), str(paths[1]), args.episodes, 0, args.window)
        print(f"| {seed} | {d['weights']:.2e} | {d['states']:,} | {d['mean']:.2e} | {d['max']:.2e} | {d['past']:.2%} |",
              flush=True)


if __name__ == "__main__":
    main()
