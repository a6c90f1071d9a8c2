"""DDPG at high speed ratios under named variants: the measured effect, seed by seed.

Trains the paper's DDPG sheep (``configs/ddpg.yaml``; any ``model=`` preset) at each
``--etas`` × ``--seeds`` as one population per variant, the populations in parallel
processes (one thread each, ``--processes`` at a time), and grades every run on
``--eval-episodes`` same starts as its oracle. A variant is ``LABEL:OVERRIDE;OVERRIDE``
(Hydra overrides of the run config; ``base:`` is the defaults), e.g.
``--variants base: gamma999:model.gamma=0.999 long:budget.train_episodes=5000``.

Prints one row per run: escape rate, fraction of the oracle, the share of starts where
the greedy actor saturates (``|a| > 0.999``), the share of episodes that time out and
the training frames, the share of the starts with margin > 2 (the oracle escapes them by
more than 2 distance units) that the sheep escapes, and the escape rate over the robust
ceiling (the oracle's escape probability counting only those starts; a ratio, not a
fraction of an optimum: it exceeds 100% when the sheep also escapes knife-edge starts);
then, per variant, the mean and worst fraction, how many runs reach 95%, and the learning
curve (each periodic greedy evaluation's escape rate over the oracle's escape rate on the
graded starts) with the first budget at which each run reached 95% of it.

``--plot FILE`` draws those learning curves, one panel per variant and η, one line per
seed, with the 95% line and each run's grade (on the graded starts) as a dot at the end.

Run: ``python benchmarks/ddpg_fixes.py [--etas 3.5 4] [--seeds 0 1 2 3 4]
[--variants base: lambda0:model.preactivation_penalty=0] [--json out.json] [--plot curves.png]``.

``--keep DIR --ship OUT`` strips the runs into ``OUT/checkpoints/`` with ``OUT/runs.csv``;
``--regrade OUT --eval-episodes N`` trains nothing and grades those shipped checkpoints
again on ``N`` starts (``results/fine_dqn`` and ``results/eta4.5`` are graded on 100,000).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import tempfile
import time
from pathlib import Path

import torch


def _share(value) -> str:
    return "—" if value is None else f"{value:.1%}"  # DQN has no saturation share


def parse_variant(text: str) -> tuple[str, list[str]]:
    if ":" not in text:
        raise SystemExit(f"--variants: {text!r} is not LABEL:OVERRIDE;OVERRIDE (use 'base:' for the defaults)")
    label, _, rest = text.partition(":")
    return label, [o for o in rest.split(";") if o]


def train(args) -> list[dict]:
    label, overrides, config, etas, seeds, eval_episodes, root = args
    from hydra import compose, initialize_config_dir

    from dogsheep_marl.resources import config_dir
    from dogsheep_marl.training.population import train_population

    torch.set_num_threads(1)
    cfgs = []
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        for eta in etas:
            for seed in seeds:
                cfgs.append(compose(config_name=config, overrides=[
                    f"run_dir={root}/{label}/eta{eta}/seed{seed}", f"env.speed_ratio={eta}", f"seed={seed}",
                    f"budget.eval_episodes={eval_episodes}", "budget.resolution_error=false",
                    "logger=none", "logger.progress_bar=false", *overrides]))
    start = time.perf_counter()
    results = train_population(cfgs, f"{root}/{label}/state")
    seconds = time.perf_counter() - start
    rows = []
    for r in results:
        g = r["grade"]
        oracle = g["oracle_escape_rate"]
        curve = [(e["episodes"], e["escape_rate"] / oracle) for e in r["learning_curve"]["eval"]]
        rows.append({"variant": label, "speed_ratio": r["speed_ratio"], "seed": r["seed"],
                     "escape_rate": g["escape_rate"], "fraction_of_oracle": g["fraction_of_oracle"],
                     "saturation_rate": g["saturation_rate"], "truncation_rate": g["truncation_rate"],
                     "robust_ceiling_2": g["robust"]["2"]["ceiling"],
                     "robust_escape_rate_2": g["robust"]["2"]["escape_rate"],
                     "train_episodes": r["train_episodes"], "train_frames": r["train_frames"],
                     "curve": curve, "population_seconds": seconds,
                     "run_dir": f"{root}/{label}/eta{r['speed_ratio']}/seed{r['seed']}"})
    return rows


def grade_columns(g: dict) -> dict:
    """A ``runs.csv`` row's grade columns, from a grade (``dogsheep_marl.grading.grade``)."""
    return {"episodes": g["episodes"], "escape_rate": g["escape_rate"], "oracle_escape_rate": g["oracle_escape_rate"],
            "fraction_of_oracle": g["fraction_of_oracle"], "robust_ceiling_2": g["robust"]["2"]["ceiling"],
            "fraction_of_robust_ceiling_2": g["escape_rate"] / g["robust"]["2"]["ceiling"],
            "truncation_rate": g["truncation_rate"], "saturation_rate": g["saturation_rate"]}


def ship_runs(rows: list[dict], out: Path) -> None:
    """Strip every run into ``<out>/checkpoints/`` (``dogsheep_marl.report.ship``) and
    write ``<out>/runs.csv``: each run's grade, robust ceiling, budget and kept episode.
    An existing ``runs.csv`` keeps its other checkpoints' rows (a run shipped again
    replaces its row), so several commands can ship into one folder."""
    import csv

    from dogsheep_marl.report import ship

    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    table = []
    for r in rows:
        folder = Path(r["run_dir"])
        results = json.loads((folder / "results.json").read_text())
        name = ship.shipped_name(results["model"], r["speed_ratio"], r["seed"])
        ship.strip_checkpoint(folder / "checkpoint.pt", out / "checkpoints" / name, results,
                              f"{results['model']}/eta{r['speed_ratio']}/seed{r['seed']}")
        g, prov = results["grade"], results["provenance"]
        table.append({
            "model": results["model"], "speed_ratio": r["speed_ratio"], "seed": r["seed"],
            "train_episodes": results["train_episodes"], "train_frames": results["train_frames"],
            "selected_episodes": (results.get("selected") or {}).get("episodes"), **grade_columns(g),
            "git_commit": prov["git_commit"], "training_code": prov["code_hash"]["training"][:12],
            "checkpoint": f"checkpoints/{name}"})
    shipped = {row["checkpoint"] for row in table}
    if (out / "runs.csv").exists():
        with open(out / "runs.csv", newline="") as fh:
            earlier = [row for row in csv.DictReader(fh) if row["checkpoint"] not in shipped]
        table = earlier + table
    with open(out / "runs.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(table[-1]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(table)


def regrade_shipped(out: Path, episodes: int) -> None:
    """Grade every checkpoint of ``<out>/runs.csv`` (a folder :func:`ship_runs` wrote) again
    on ``episodes`` starts of its recorded seed (``ship.regrade_checkpoint``, which also
    rewrites the checkpoint's record), and rewrite its row's grade columns."""
    import csv

    from dogsheep_marl.atomic import atomic_write
    from dogsheep_marl.report import ship

    with open(out / "runs.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    for row in table:
        g = ship.regrade_checkpoint(out / row["checkpoint"], episodes)
        row.update(grade_columns(g))
        print(f"{row['checkpoint']}: {g['escape_rate']:.5f} on {g['episodes']:,} starts, "
              f"{g['fraction_of_oracle']:.2%} of the oracle (regret {g['regret_points']:.2f} points "
              f"[{g['regret_points_low']:.2f}, {g['regret_points_high']:.2f}]), timed out {g['truncation_rate']:.2%}",
              flush=True)

    def write(fh):
        writer = csv.DictWriter(fh, fieldnames=list(table[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(table)

    atomic_write(str(out / "runs.csv"), write, mode="w")


def plot_curves(rows: list[dict], path: Path) -> None:
    """The learning curves of ``rows`` (``train``'s), one panel per (variant, η)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(r["variant"], r["speed_ratio"]) for r in rows})
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False, sharey=True)
    axes[0][0].set_ylim(min([0.5] + [f for r in rows for _, f in r["curve"]]) - 0.02, 1.05)  # shared by every panel
    for ax, (label, eta) in zip(axes[0], panels):
        for r in (r for r in rows if (r["variant"], r["speed_ratio"]) == (label, eta)):
            episodes, fractions = zip(*r["curve"]) if r["curve"] else ((), ())
            line, = ax.plot(episodes, fractions, lw=1.2, label=f"seed {r['seed']}")
            ax.plot([r["train_episodes"]], [r["fraction_of_oracle"]], "o", color=line.get_color(), ms=5)
        ax.axhline(0.95, color="k", ls="--", lw=0.8)
        ax.set_title(f"{label}, η = {eta:g}")
        ax.set_xlabel("training episodes")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("validation escape / oracle's (dots: the grade)")
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--etas", type=float, nargs="+", default=[3.5, 4.0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--config", default="ddpg", help="the run config (configs/<name>.yaml)")
    parser.add_argument("--variants", nargs="+", default=["base:", "lambda0:model.preactivation_penalty=0"])
    parser.add_argument("--eval-episodes", type=int, default=10_000)
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--json", help="also write the rows here")
    parser.add_argument("--plot", help="draw the learning curves into this image (PNG)")
    parser.add_argument("--keep", help="train the runs here (<keep>/<variant>/eta<η>/seed<seed>) and keep them; "
                                       "default: a temporary folder. A finished run there is not trained again")
    parser.add_argument("--ship", help="strip every run into <ship>/checkpoints/ and write <ship>/runs.csv")
    parser.add_argument("--regrade", metavar="DIR", help="train nothing: grade the checkpoints a --ship wrote into DIR "
                                                          "again on --eval-episodes starts, rewriting DIR/runs.csv")
    args = parser.parse_args()
    if args.regrade:
        regrade_shipped(Path(args.regrade), args.eval_episodes)
        return
    variants = [parse_variant(v) for v in args.variants]
    with (contextlib.nullcontext(str(Path(args.keep).resolve())) if args.keep else tempfile.TemporaryDirectory()) as root:
        jobs = [(label, ovs, args.config, args.etas, args.seeds, args.eval_episodes, root) for label, ovs in variants]
        with multiprocessing.get_context("spawn").Pool(min(args.processes, len(jobs))) as pool:
            rows = [row for part in pool.map(train, jobs) for row in part]
        if args.ship:
            ship_runs(rows, Path(args.ship))
    print("| variant | η | seed | escape | of the oracle | escaped of the starts with margin > 2 "
          "| escape ÷ robust ceiling (margin > 2; knife-edge escapes count too) | saturated | timed out "
          "| episodes | frames |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['speed_ratio']:g} | {r['seed']} | {r['escape_rate']:.4f} | "
              f"{r['fraction_of_oracle']:.1%} | {_share(r['robust_escape_rate_2'])} | "
              f"{r['escape_rate'] / r['robust_ceiling_2']:.1%} of "
              f"{r['robust_ceiling_2']:.4f} | {_share(r['saturation_rate'])} | {r['truncation_rate']:.1%} | "
              f"{r['train_episodes']:,} | {r['train_frames']:,} |")
    for label, _ in variants:
        mine = [r for r in rows if r["variant"] == label]
        worst = min(r["fraction_of_oracle"] for r in mine)
        print(f"{label}: mean {sum(r['fraction_of_oracle'] for r in mine) / len(mine):.1%} of the oracle, "
              f"worst {worst:.1%}, {sum(r['fraction_of_oracle'] >= 0.95 for r in mine)}/{len(mine)} at >= 95%; "
              f"population {mine[0]['population_seconds']:.0f} s")
        for r in mine:
            first = next((ep for ep, f in r["curve"] if f >= 0.95), None)
            points = " ".join(f"{ep}:{f:.0%}" for ep, f in r["curve"])
            print(f"  η {r['speed_ratio']:g} seed {r['seed']}: 95% first at {first} episodes; {points}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    if args.plot:
        plot_curves(rows, Path(args.plot))


if __name__ == "__main__":
    main()
