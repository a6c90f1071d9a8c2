"""Small checkpoints to ship: a trained run's checkpoint without what only
resuming needs (replay buffer, optimisers, random states, the game in progress).

What is kept are the keys :func:`dogsheep_marl.training.checkpoint.read_checkpoint`
requires (the format, the game parameters, the training config and the policy
network), so :func:`~dogsheep_marl.training.checkpoint.load_policy`,
``evaluate_checkpoint`` and ``dogsheep evaluate|record --sheep checkpoint:PATH``
read a shipped file like the original; it cannot be resumed.
"""

from __future__ import annotations

from pathlib import Path

from ..runfiles import DOG_CHECKPOINT, RESULTS, SHEEP_CHECKPOINT
from ..training.checkpoint import REQUIRED_KEYS, read_checkpoint, save_checkpoint
from ..training.init_actor import RULE as START_RULE
from .collect import PROVENANCE_COLUMNS, run_provenance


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
    kept["config"] = portable_config(kept["config"], run_dir, Path(source).parent)
    kept["policy"] = {"architecture": ckpt["policy"]["architecture"],
                      "state_dict": {k: v.clone() for k, v in ckpt["policy"]["state_dict"].items()}}
    g = results["grade"]
    kept["trained"] = {"episodes": results["train_episodes"], "frames": results["train_frames"],
                       "eval_episodes": g["episodes"], "eval_seed": g["seed"], "eval_escape_rate": g["escape_rate"]}
    save_checkpoint(str(target), kept)


START_PREFIX = START_RULE.prefix  # model.init_actor's "checkpoint:"


def portable_config(config: dict, run_dir: str, folder: Path) -> dict:
    """A run's config with ``run_dir`` (relative to its runs folder) in place of its own, and a
    ``model.init_actor`` checkpoint under that runs folder (a preset's imitation row's run:
    ``start_from``) named relative to it: no path of the machine that trained it."""
    out = dict(config, run_dir=run_dir)
    start = (out.get("model") or {}).get("init_actor")
    if isinstance(start, str) and start.startswith(START_PREFIX) and Path(start[len(START_PREFIX):]).is_absolute():
        root = Path(folder).resolve().parents[len(Path(run_dir).parts) - 1]
        path = Path(start[len(START_PREFIX):])
        relative = path.relative_to(root).as_posix() if path.is_relative_to(root) else path.name
        out["model"] = dict(out["model"], init_actor=START_PREFIX + relative)
    return out


def relocate_checkpoint(source, target, run_dir: str) -> None:
    """Write ``target``: the checkpoint ``source``, already policy only (an imitation run's),
    atomically, with ``run_dir`` (the run's folder relative to its runs folder) in place of the
    config's, so the file holds no path of the machine that trained it."""
    ckpt = read_checkpoint(str(source))
    kept = {k: v for k, v in ckpt.items() if k not in ("format", "version")}
    kept["config"] = dict(kept["config"], run_dir=run_dir)
    save_checkpoint(str(target), kept)


def regrade_checkpoint(path, episodes: int) -> dict:
    """Grade the shipped checkpoint ``path`` again on ``episodes`` starts of its recorded
    evaluation seed (``trained["eval_seed"]``) against eq. 11's dog, and rewrite its
    ``trained`` record (``eval_episodes``, ``eval_escape_rate``) atomically, so the
    shipped weights stay checked against the number reported. The weights are not
    touched. Returns the grade (:func:`dogsheep_marl.grading.grade`)."""
    from .. import grading
    from ..training.checkpoint import load_policy

    ckpt = read_checkpoint(str(path))
    if "trained" not in ckpt:
        raise ValueError(f"invalid checkpoint {str(path)!r}: not a shipped one (no 'trained' record)")
    policy = load_policy(str(path))
    g = grading.grade(policy, policy.params, None, episodes, ckpt["trained"]["eval_seed"], resolution_error=False)
    ckpt["trained"] = dict(ckpt["trained"], eval_episodes=g["episodes"], eval_escape_rate=g["escape_rate"])
    save_checkpoint(str(path), {k: v for k, v in ckpt.items() if k not in ("format", "version")})
    return g


# -- self-play's learned dogs ---------------------------------------------------------------------
SELFPLAY_COLUMNS = ("pair", "speed_ratio", "seed", "train_episodes", "train_frames", "game_value",
                    "dog_best_response", "dog_above_game_value", "reference_best_response",
                    "sheep_escape_rate", "sheep_oracle_escape_rate", "sheep_fraction_of_oracle",
                    "sheep_saturation_rate", "dog_selection", "dog_selected_episodes",
                    "sheep_selection", "sheep_selected_episodes", "sheep_worst_case",
                    "wall_seconds", *PROVENANCE_COLUMNS, "run_dir")


def strip_dog(source, target, results: dict, run_dir: str) -> None:
    """Write ``target``: the policy-only copy of a self-play run's ``dog.pt`` (:data:`~dogsheep_marl.runfiles.DOG_CHECKPOINT`), with the
    grade it was reported with (``trained``: the named sheep's escapes against it on the
    grade's starts and what its exact best response escapes), so a test can check the
    shipped weights against those numbers. ``run_dir`` replaces the config's."""
    ckpt = read_checkpoint(str(source))
    kept = {k: ckpt[k] for k in REQUIRED_KEYS if k not in ("format", "version")}
    kept["config"] = portable_config(kept["config"], run_dir, Path(source).parent)
    kept["policy"] = {"architecture": ckpt["policy"]["architecture"],
                      "state_dict": {k: v.clone() for k, v in ckpt["policy"]["state_dict"].items()}}
    dog, config = results["dog"], results["config"]
    kept["trained"] = {"episodes": results["train_episodes"], "frames": results["train_frames"],
                       "eval_episodes": config["budget"]["eval_episodes"], "eval_seed": config["eval_seed"],
                       "against_named_sheep": dict(dog["against_named_sheep"]),
                       "best_response_escape_probability": dog["best_response"]["escape_probability"],
                       "game_value": results["game_value"]}
    save_checkpoint(str(target), kept)


def ship_selfplay(runs, out, seeds=(0,)) -> list[str]:
    """From a folder of self-play runs (``<pair>/eta<η>/seed<s>/results.json``, as
    ``train/selfplay.py`` names them): ``<out>/runs.csv`` (every run, one row),
    ``<out>/dogs/<pair>_eta<η>_seed<s>.pt`` (the learned dogs of ``seeds``, stripped) and
    ``<out>/sheep/<pair>_eta<η>_seed<s>.pt`` (their sheep, the ones the runs ended with,
    stripped with their grade against the scripted dog, :func:`strip_checkpoint`).
    Returns the shipped files, relative to ``out``."""
    import csv
    import json
    from pathlib import Path

    from ..atomic import atomic_write

    runs, out = Path(runs), Path(out)
    rows, shipped = [], []
    for path in sorted(runs.glob(f"*/eta*/seed*/{RESULTS}")):
        r = json.loads(path.read_text())
        folder = path.parent
        pair = folder.parent.parent.name
        dog, sheep = r["dog"], r["sheep"]["grade"]
        best = dog["best_response"].get("escape_probability")
        rows.append({"pair": pair, "speed_ratio": r["speed_ratio"], "seed": r["seed"],
                     "train_episodes": r["train_episodes"], "train_frames": r["train_frames"],
                     "game_value": r["game_value"], "dog_best_response": best,
                     "dog_above_game_value": None if best is None or r["game_value"] is None else best - r["game_value"],
                     "reference_best_response": r["reference_dog"]["best_response"]["escape_probability"],
                     "sheep_escape_rate": sheep["escape_rate"], "sheep_oracle_escape_rate": sheep["oracle_escape_rate"],
                     "sheep_fraction_of_oracle": sheep["fraction_of_oracle"],
                     "sheep_saturation_rate": sheep.get("saturation_rate"),
                     "dog_selection": dog.get("selection", "last"),
                     "dog_selected_episodes": (dog.get("selected") or {}).get("episodes"),
                     "sheep_selection": r["sheep"].get("selection", "last"),
                     "sheep_selected_episodes": (r["sheep"].get("selected") or {}).get("episodes"),
                     "sheep_worst_case": (r["sheep"].get("worst_case") or {}).get("escape_rate"),
                     "wall_seconds": r["wall_seconds"], **run_provenance(r, "selfplay"),
                     "run_dir": folder.relative_to(runs).as_posix()})
        if r["seed"] in seeds:
            name = f"{pair}_eta{float(r['speed_ratio']):g}_seed{r['seed']}.pt"
            (out / "dogs").mkdir(parents=True, exist_ok=True)
            strip_dog(folder / DOG_CHECKPOINT, out / "dogs" / name, r, folder.relative_to(runs).as_posix())
            (out / "sheep").mkdir(parents=True, exist_ok=True)
            strip_checkpoint(folder / SHEEP_CHECKPOINT, out / "sheep" / name, {**r, "grade": r["sheep"]["grade"]},
                             folder.relative_to(runs).as_posix())
            shipped += [f"dogs/{name}", f"sheep/{name}"]

    def write(fh):
        w = csv.DictWriter(fh, fieldnames=SELFPLAY_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)

    out.mkdir(parents=True, exist_ok=True)
    atomic_write(str(out / "runs.csv"), write, mode="w")
    return shipped


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="Ship self-play runs: runs.csv and the seed-0 learned dogs.")
    parser.add_argument("runs", help="the self-play runs folder (e.g. runs/selfplay)")
    parser.add_argument("out", help="where to write (e.g. results/selfplay)")
    args = parser.parse_args()
    print("\n".join(ship_selfplay(args.runs, args.out)))
