"""Training frames per second: the population trainer against its peers, in one run.

Every trainer here trains the paper's DQN sheep (``configs/model/dqn.yaml``:
the 3-layer MLP of 64 × 64, batch 64, replay 10,000, γ 0.95, soft target
updates τ = 0.01, ε 0.9 → 0.01, one gradient update per frame after 500
frames) at speed ratio 2 against the scripted dog, on one thread:

* ``population (1 member)``: what ``train/dqn.py`` runs (the main job), for the
  paper's 1,500 episodes (``--episodes``: fewer, a quick check); its frame count is the budget of the next two;
* ``SB3 DQN``: Stable-Baselines3's DQN on the project's Gymnasium view
  (``dogsheep_marl:SheepVsDog-v0``), one env, the same frames and gradient
  updates (``train_freq=1``, ``gradient_steps=1``), the same network, batch,
  replay, γ, τ (``target_update_interval=1``) and learning start;
* ``collector (1 run)``: the TorchRL trainer (``trainer=collector``:
  ``Collector`` over ``PettingZooWrapper``, ``DQNLoss``), the same frames;
* ``population (N members)``: ``--members`` DQN members (seeds × speed ratios
  1.5–4), ``--population-episodes`` episodes each; its figure is member frames
  (every member's frames, added) per second.

Only training is timed (no grading). Each is run once, in turns, in this
process. SB3 is installed by this script if it is missing (``pip install
stable-baselines3``; it is not a dependency of the package).

Run: ``python benchmarks/training_speed.py [--members 45] [--device cpu] [--json out.json]``; a check that
it runs, in seconds: ``--episodes 20 --members 2 --population-episodes 5 --skip sb3 collector``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from dogsheep_marl.resources import config_dir
from dogsheep_marl.training.population import Population

ETAS = (1.5, 2.0, 2.5, 3.0, 3.5, 4.0)


def run_config(run_dir: Path, *overrides: str):
    """A DQN run that only trains: no periodic evaluation, hence no best-policy selection
    (``budget.select_best`` needs the evaluations to select from), and no checkpoints."""
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config_name="dqn", overrides=[f"run_dir={run_dir}", "logger=none", "logger.progress_bar=false",
                                                      "budget.eval_every=0", "budget.select_best=false",
                                                      "budget.checkpoint_every=0", *overrides])


def population(tmp: Path, members: int, episodes: int | None, device: str) -> dict:
    cfgs = [run_config(tmp / f"m{i}", f"seed={i // len(ETAS)}", f"env.speed_ratio={ETAS[i % len(ETAS)] if members > 1 else 2.0}",
                       *([f"budget.train_episodes={episodes}"] if episodes else []))
            for i in range(members)]
    pop = Population(cfgs, state_dir=str(tmp / "state"), device=device)
    start = time.perf_counter()
    pop.train()
    seconds = time.perf_counter() - start
    frames = sum(p.frames for p in pop.progress)
    return {"members": members, "episodes": sum(p.episodes for p in pop.progress), "frames": frames,
            "steps": pop.frames, "seconds": seconds, "frames_per_second": frames / seconds,
            "escape_rate_last_100": [p.recent_escape_rate for p in pop.progress][:3]}


def sb3(frames: int) -> dict:
    if importlib.util.find_spec("stable_baselines3") is None:
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "stable-baselines3"], check=True)
    import gymnasium
    from stable_baselines3 import DQN

    import dogsheep_marl  # noqa: F401  (registers the ids)

    env = gymnasium.make("dogsheep_marl:SheepVsDog-v0", speed_ratio=2.0, sheep_action="attenuated")
    model = DQN("MlpPolicy", env, learning_rate=1e-3, buffer_size=10_000, learning_starts=500, batch_size=64,
                tau=0.01, gamma=0.95, train_freq=1, gradient_steps=1, target_update_interval=1,
                exploration_initial_eps=0.9, exploration_final_eps=0.01, exploration_fraction=0.7,
                max_grad_norm=10.0, policy_kwargs={"net_arch": [64, 64]}, seed=0, device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=frames)
    seconds = time.perf_counter() - start
    return {"frames": frames, "updates": int(model._n_updates), "seconds": seconds, "frames_per_second": frames / seconds}


def collector(tmp: Path, episodes: int | None) -> dict:
    from dogsheep_marl.training.loop import TrainingRun

    # The collector counts episodes; as many as the population's take about its frames at eta = 2.
    run = TrainingRun(run_config(tmp / "collector", "trainer=collector",
                                 *([f"budget.train_episodes={episodes}"] if episodes else [])))
    start = time.perf_counter()
    run.train()
    seconds = time.perf_counter() - start
    frames = run.progress.frames
    return {"frames": frames, "updates": run.learner.updates, "seconds": seconds, "frames_per_second": frames / seconds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, help="the 1-member run's episodes (default the paper's 1,500; fewer: a quick check)")
    parser.add_argument("--members", type=int, default=45)
    parser.add_argument("--population-episodes", type=int, default=300)
    parser.add_argument("--device", default="cpu", help="the N-member population's device (the others run on the CPU)")
    parser.add_argument("--skip", nargs="*", default=[], choices=["sb3", "collector"])
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = {"machine": {"python": platform.python_version(), "torch": torch.__version__, "cpu": platform.processor(),
                       "threads": torch.get_num_threads()}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        out["population (1 member)"] = one = population(tmp / "one", 1, args.episodes, "cpu")
        print(f"population (1 member): {one['frames']} frames in {one['seconds']:.1f} s, {one['frames_per_second']:.0f} frames/s",
              flush=True)
        if "sb3" not in args.skip:
            out["SB3 DQN"] = peer = sb3(one["frames"])
            print(f"SB3 DQN: {peer['frames']} frames ({peer['updates']} updates) in {peer['seconds']:.1f} s, "
                  f"{peer['frames_per_second']:.0f} frames/s; population / SB3 = "
                  f"{one['frames_per_second'] / peer['frames_per_second']:.2f}", flush=True)
        if "collector" not in args.skip:
            out["collector (1 run)"] = col = collector(tmp, args.episodes)
            print(f"collector (1 run): {col['frames']} frames in {col['seconds']:.1f} s, {col['frames_per_second']:.0f} frames/s",
                  flush=True)
        out[f"population ({args.members} members)"] = many = population(tmp / "many", args.members,
                                                                        args.population_episodes, args.device)
        print(f"population ({args.members} members, {args.device}): {many['frames']} member frames "
              f"({many['steps']} steps) in {many['seconds']:.1f} s, {many['frames_per_second']:.0f} member frames/s "
              f"({many['frames_per_second'] / one['frames_per_second']:.1f}x one member)", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
