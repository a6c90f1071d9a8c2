"""Small checkpoints to ship: a trained run's checkpoint without what only
resuming needs (replay buffer, optimisers, random states, the game in progress).

What is kept are the keys :func:`dogsheep_marl.training.checkpoint.read_checkpoint`
requires (the format, the game parameters, the training config and the policy
network), so :func:`~dogsheep_marl.training.checkpoint.load_policy`,
``evaluate_checkpoint`` and ``dogsheep evaluate|record --sheep checkpoint:PATH``
read a shipped file like the original; it cannot be resumed.
"""

from __future__ import annotations

from ..training.checkpoint import REQUIRED_KEYS, read_checkpoint, save_checkpoint


def shipped_name(model: str, speed_ratio: float, seed: int) -> str:
    """``<model>_eta<η>_seed<seed>.pt``, e.g. ``dqn_eta2_seed0.pt``."""
    return f"{model}_eta{float(speed_ratio):g}_seed{seed}.pt"


def strip_checkpoint(source, target, results: dict, run_dir: str) -> None:
    """Write ``target``: the policy-only copy of the checkpoint ``source``,
    atomically, with the run's own final grade (``results["grade"]``: its
    episodes, seed and escape rate) so the shipped weights can be checked
    against the number they were reported with. ``run_dir`` replaces the
    config's (the run's folder relative to its runs folder), so the file
    holds no path of the machine that trained it."""
    ckpt = read_checkpoint(str(source))
    kept = {k: ckpt[k] for k in REQUIRED_KEYS if k not in ("format", "version")}
    kept["config"] = dict(kept["config"], run_dir=run_dir)
    kept["policy"] = {"architecture": ckpt["policy"]["architecture"],
                      "state_dict": {k: v.clone() for k, v in ckpt["policy"]["state_dict"].items()}}
    g = results["grade"]
    kept["trained"] = {"episodes": results["train_episodes"], "frames": results["train_frames"],
                       "eval_episodes": g["episodes"], "eval_seed": g["seed"], "eval_escape_rate": g["escape_rate"]}
    save_checkpoint(str(target), kept)
