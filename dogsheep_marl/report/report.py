"""``results/<name>/report.md``: the reproduction's tables, figures and claims.

:func:`build` evaluates what the runs under ``runs`` left (every run on the
paper's 500 episodes and on the preset's large N, the baselines and oracles on
the same starts; :mod:`.evaluations`), writes ``runs.csv`` (every run),
``table2.csv``, ``fig8.csv``, the figures (:mod:`.figures`) and ``report.md``, and
copies the seed-0 models into ``checkpoints/`` when the preset ships them.
Runs the preset planned but that did not finish are listed as missing.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

from ..analysis.oracle import solve
from ..atomic import atomic_path, write_json
from ..params import GameParams
from ..policies import ScriptedDog
from ..training.checkpoint import load_policy
from ..training.config import PAPER_MODELS
from ..training.loop import CHECKPOINT, RESULTS
from . import claims, collect, figures, ship
from .evaluations import PAPER_EPISODES, REFERENCES, evaluate_reference, evaluate_run, paper_game, reference_policy
from .sweep import planned_runs, run_dir

MODEL_LABELS = {"dqn": "DQN", "dqn_t": "DQN-T", "dqn_a": "DQN-A", "ddpg": "DDPG", "ddpg_t": "DDPG-T"}
REFERENCE_LABELS = {
    "straight": "straight (baseline 1)", "random": "random (baseline 2)", "kinematic": "kinematic (§4.2)",
    "tangent": "tangent", "oracle_attenuated": "oracle, attenuated", "oracle_continuous": "oracle, continuous",
    "oracle_fixed": "oracle, fixed π/4",
}
ORACLE_OF = {m: f"oracle_{spec['sheep_action']}" for m, spec in PAPER_MODELS.items()}  # each model's ceiling
FIG7_MODELS = ("dqn", "ddpg")
TIMINGS = "timings.json"  # in the runs folder: every sweep reproduce.py launched there


def _interval(summary: dict, scale: float = 1.0, digits: int = 3) -> str:
    if summary["n"] == 0:
        return "—"
    mean, low, high = (scale * summary[k] for k in ("mean", "low", "high"))
    if summary["n"] == 1 and low == high:  # one seed, or an exact number: no interval to show
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _wilson(result: dict) -> dict:
    return {"mean": result["escape_rate"], "low": result["ci_low"], "high": result["ci_high"], "n": 1}


def _exact(value: float) -> dict:
    return {"mean": value, "low": value, "high": value, "n": 1}


class Reproduction:
    """The numbers of one preset's runs, evaluated once and shared by the tables and figures."""

    def __init__(self, preset: dict, runs):
        self.preset, self.runs = preset, Path(runs)
        self.large, self.seed = preset["evaluation"]["large_episodes"], preset["evaluation"]["seed"]
        self.reference_dir = self.runs / "references"
        self.rows = []
        for path in collect.result_files(self.runs):
            results = collect.load_results(path)
            paper = evaluate_run(path.parent, PAPER_EPISODES, self.seed)
            large = evaluate_run(path.parent, self.large, self.seed)
            self.rows.append(collect.run_row(results, path.parent.relative_to(self.runs).as_posix(), paper, large))
        self.by_run = {(r["model"], float(r["speed_ratio"]), int(r["seed"])): r for r in self.rows}
        self.missing = [run for run in planned_runs(preset) if run not in self.by_run]

    def reference(self, name: str, speed_ratio: float, n_episodes: int | None = None) -> dict:
        return evaluate_reference(name, speed_ratio, n_episodes or self.large, self.seed, self.reference_dir)

    def model_rows(self, model: str, speed_ratio: float, seeds) -> list[dict]:
        return [self.by_run[(model, speed_ratio, s)] for s in seeds if (model, speed_ratio, s) in self.by_run]

    # -- Table 2 / Fig. 6 -----------------------------------------------------------------------
    def table2(self) -> list[dict]:
        """One entry per model (statistics over seeds) and per reference sheep."""
        eta, seeds = self.preset["table"]["speed_ratio"], self.preset["table"]["seeds"]
        entries = []
        for model in self.preset["table"]["models"]:
            rows = self.model_rows(model, eta, seeds)
            pick = lambda key: [r[key] for r in rows]  # noqa: E731
            entries.append({
                "name": model, "label": MODEL_LABELS[model], "kind": "model", "seeds": [r["seed"] for r in rows],
                "paper_escape": pick("paper_escape_rate"),
                "paper": collect.seed_summary(pick("paper_escape_rate")),
                "paper_reward": collect.seed_summary(pick("paper_mean_return")),
                "escape": collect.seed_summary(pick("large_escape_rate")),
                "reward": collect.seed_summary(pick("large_mean_return")),
                "oracle": self.reference(ORACLE_OF[model], eta)["exact_escape_rate"],
            })
        for name in REFERENCES:
            paper, large = self.reference(name, eta, PAPER_EPISODES), self.reference(name, eta)
            entries.append({
                "name": name, "label": REFERENCE_LABELS[name], "kind": "oracle" if name.startswith("oracle") else "baseline",
                "seeds": [], "paper_escape": [], "paper": _wilson(paper), "paper_reward": _exact(paper["mean_return"]),
                "escape": _wilson(large), "reward": _exact(large["mean_return"]),
                "oracle": large.get("exact_escape_rate"),
            })
        return entries

    # -- Fig. 8 -------------------------------------------------------------------------------
    def fig8(self) -> dict:
        """Per speed ratio: the straight sheep's escape rate, each model's
        improvement over it (over seeds) and its oracle's improvement."""
        sweep = self.preset["improvement"]
        etas = sweep["speed_ratios"]
        straight = [self.reference("straight", eta)["escape_rate"] for eta in etas]
        series, seeds, ceilings, timeouts = {}, {}, {}, {}
        for model in sweep["models"]:
            label = MODEL_LABELS[model]
            points, per_seed, timed_out = [], [], []
            for eta, base in zip(etas, straight):
                rows = self.model_rows(model, eta, sweep["seeds"])
                per_seed.append([r["large_escape_rate"] - base for r in rows])
                points.append(collect.seed_summary(per_seed[-1]) if rows else None)
                timed_out.append(statistics.fmean(r["large_truncation_rate"] for r in rows) if rows else None)
            series[label], seeds[label], timeouts[label] = points, per_seed, timed_out
            ceilings[label] = [self.reference(ORACLE_OF[model], eta)["escape_rate"] - base for eta, base in zip(etas, straight)]
        return {"speed_ratios": etas, "straight": straight, "series": series, "seeds": seeds, "ceilings": ceilings,
                "timeouts": timeouts}

    # -- Fig. 7 -------------------------------------------------------------------------------
    def fig7_columns(self) -> tuple[dict, GameParams]:
        """Fig. 7's trajectories: label -> one episode per start, and the game drawn."""
        eta = self.preset["table"]["speed_ratio"]
        params = paper_game(eta)
        oracle = solve(params)
        starts = list(zip(*figures.figure7_starts(params, oracle, self.preset["trajectories"], self.seed)))
        sheep = {REFERENCE_LABELS[n]: reference_policy(n, eta) for n in ("straight", "random")}
        seed0 = min(self.preset["table"]["seeds"])
        for model in FIG7_MODELS:
            if (model, eta, seed0) in self.by_run:
                policy = load_policy(str(run_dir(self.runs, model, eta, seed0) / CHECKPOINT))
                sheep[f"{MODEL_LABELS[model]} (seed {seed0})"] = (policy, policy.params)
        sheep[REFERENCE_LABELS["oracle_continuous"]] = (oracle.policy(), params)
        columns = {}
        for label, (policy, game) in sheep.items():
            if hasattr(policy, "seed"):
                policy.seed(self.seed + 1)
            columns[label] = [figures.trajectory(policy, ScriptedDog(game), game, start) for start in starts]
        return columns, params


def _claims(table: list[dict], fig8: dict) -> list[dict]:
    """Every claim the finished runs can test; the others marked as not tested."""
    by = {e["name"]: e for e in table}
    have = {name for name, e in by.items() if e["kind"] != "model" or e["escape"]["n"] > 0}
    summary = lambda name: by[name]["escape"]  # noqa: E731
    label = lambda name: by[name]["label"]  # noqa: E731
    results = []
    models = [m for m in MODEL_LABELS if m in have]

    def untested(claim, needs):
        return {"claim": claim, "verdict": "not tested", "why": f"needs finished runs of {needs}", "evidence": []}

    if models:
        results.append(claims.improvement_over_baselines(
            {label(m): summary(m) for m in models},
            {"straight": by["straight"]["escape"]["mean"], "random": by["random"]["escape"]["mean"]},
            by["oracle_continuous"]["oracle"]))
    else:
        results.append(untested("The DRL sheep improve the escape rate by about 50% over the two baselines.", "any model"))
    if {"dqn", "ddpg"} <= have:
        results.append(claims.dqn_versus_ddpg(summary("dqn"), summary("ddpg"), by["oracle_attenuated"]["oracle"],
                                              by["oracle_continuous"]["oracle"]))
    else:
        results.append(untested("The refined DQN does at least as well as DDPG.", "DQN and DDPG"))
    refined = [m for m in ("dqn", "ddpg") if m in have]
    ablations = [m for m in ("dqn_t", "ddpg_t", "dqn_a") if m in have]
    if refined and ablations:
        ceilings = {label(m): by[ORACLE_OF[m]]["oracle"] for m in MODEL_LABELS if m in by}
        ceilings.update({"DQN": by["oracle_attenuated"]["oracle"], "DQN-A": by["oracle_fixed"]["oracle"]})
        results.append(claims.refined_beat_ablations({label(m): summary(m) for m in refined},
                                                     {label(m): summary(m) for m in ablations}, ceilings))
    else:
        results.append(untested("DQN and DDPG both beat DQN-T, DDPG-T and DQN-A.", "DQN or DDPG and an ablation"))
    if {"dqn", "dqn_t", "dqn_a"} <= have:
        results.append(claims.attenuation_versus_timeout(summary("dqn"), summary("dqn_t"), summary("dqn_a")))
    else:
        results.append(untested("The attenuation mechanism helps DQN more than the time-out reward does.", "DQN, DQN-T and DQN-A"))
    series = {k: [None if p is None else p["mean"] for p in v] for k, v in fig8["series"].items()}
    if len(fig8["speed_ratios"]) > 1 and any(sum(v is not None for v in s) > 1 for s in series.values()):
        results.append(claims.improvement_grows(fig8["speed_ratios"], series, fig8["ceilings"], fig8["timeouts"]))
    else:
        results.append(untested("The improvement over the straight sheep grows with the speed ratio η.",
                                "models at two or more speed ratios"))
    return results


def _table2_markdown(table: list[dict], large: int) -> list[str]:
    lines = [f"| sheep | seeds | escape rate, {PAPER_EPISODES} episodes | mean reward, {PAPER_EPISODES} episodes "
             f"| escape rate, {large:,} episodes | mean reward, {large:,} episodes | its oracle |",
             "|---|---|---|---|---|---|---|"]
    for e in table:
        seeds = ",".join(str(s) for s in e["seeds"]) if e["kind"] == "model" else "—"
        oracle = "—" if e["oracle"] is None else f"{e['oracle']:.3f}"
        lines.append(f"| {e['label']} | {seeds} | {_interval(e['paper'])} | {_interval(e['paper_reward'])} | "
                     f"{_interval(e['escape'])} | {_interval(e['reward'])} | {oracle} |")
    return lines


def _fig8_markdown(fig8: dict) -> list[str]:
    labels = list(fig8["series"])
    head = "| η | straight | " + " | ".join(f"{k} − straight | {k}'s oracle − straight | {k} timed out"
                                             for k in labels) + " |"
    lines = [head, "|" + "---|" * (2 + 3 * len(labels))]
    for i, eta in enumerate(fig8["speed_ratios"]):
        cells = []
        for k in labels:
            p, timed_out = fig8["series"][k][i], fig8["timeouts"][k][i]
            cells += ["—" if p is None else _interval(p, 100, 1), f"{100 * fig8['ceilings'][k][i]:+.1f}",
                      "—" if timed_out is None else f"{100 * timed_out:.1f}%"]
        lines.append(f"| {eta:g} | {fig8['straight'][i]:.3f} | " + " | ".join(cells) + " |")
    return lines


def _timings_markdown(rows: list[dict], runs: Path) -> list[str]:
    lines = []
    if rows:
        total = sum(float(r["wall_seconds"]) for r in rows)
        lines.append(f"- {len(rows)} finished runs; their wall times (training and grading, one core each) add up "
                     f"to {total:,.0f} s ({total / 60:.1f} min).")
        per_model: dict[str, list[float]] = {}
        for r in rows:
            per_model.setdefault(r["model"], []).append(float(r["train_wall_seconds"]))
        lines.append("- Mean training time per run: " + ", ".join(
            f"{MODEL_LABELS[m]} {sum(v) / len(v):.0f} s ({len(v)} runs)" for m, v in per_model.items()) + ".")
    path = runs / TIMINGS
    if path.is_file():
        # Training invocations only: a --no-train one times nothing but a report, and the last is below.
        for inv in (inv for inv in json.loads(path.read_text()) if "sweeps" in inv):
            report = f", report {inv['report_wall_seconds']:.0f} s" if "report_wall_seconds" in inv else ""
            lines.append(f"- `{inv['command']}` ({inv['started']}, n_jobs={inv['n_jobs']}): training sweeps "
                         f"{inv['train_wall_seconds']:.0f} s wall{report}.")
    return lines


def build(preset: dict, runs, out) -> Path:
    """Evaluate, tabulate, plot and write ``<out>/report.md``; returns its path."""
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rep = Reproduction(preset, runs)
    collect.write_csv(rep.rows, out / "runs.csv")
    table, fig8 = rep.table2(), rep.fig8()
    eta = preset["table"]["speed_ratio"]
    table_columns = ("label", "kind", "seeds", "paper_escape_mean", "paper_escape_low", "paper_escape_high",
                     "paper_reward_mean", "escape_mean", "escape_low", "escape_high", "reward_mean", "oracle")
    collect.write_csv([{"label": e["label"], "kind": e["kind"], "seeds": " ".join(map(str, e["seeds"])),
                        **{f"paper_escape_{k}": e["paper"][k] for k in ("mean", "low", "high")},
                        "paper_reward_mean": e["paper_reward"]["mean"],
                        **{f"escape_{k}": e["escape"][k] for k in ("mean", "low", "high")},
                        "reward_mean": e["reward"]["mean"], "oracle": e["oracle"]} for e in table],
                      out / "table2.csv", table_columns)
    fig8_rows = []
    for i, r in enumerate(fig8["speed_ratios"]):
        row = {"speed_ratio": r, "straight": fig8["straight"][i]}
        for k, points in fig8["series"].items():
            p = points[i]
            row.update({f"{k}_mean": None if p is None else p["mean"], f"{k}_low": None if p is None else p["low"],
                        f"{k}_high": None if p is None else p["high"], f"{k}_ceiling": fig8["ceilings"][k][i],
                        f"{k}_timed_out": fig8["timeouts"][k][i]})
        fig8_rows.append(row)
    collect.write_csv(fig8_rows, out / "fig8.csv", tuple(fig8_rows[0]))
    budget = rep.rows[0]["train_episodes"] if rep.rows else "?"
    tag = f"{preset['name']} preset, {budget} training episodes per run"
    figures.fig6(table,
                 f"Table 2 / Fig. 6 at η = {eta:g} ({tag}); bars: {rep.large:,} episodes", out / "fig6_table2.png")
    figures.fig8(fig8["speed_ratios"], fig8["series"], fig8["seeds"], fig8["ceilings"],
                 f"Fig. 8: improvement over the straight sheep\n({tag})", out / "fig8_improvement.png")
    columns, params = rep.fig7_columns()
    figures.fig7(columns, params, f"Fig. 7 at η = {eta:g}: the same starts for every sheep (sheep blue, dog red)",
                 out / "fig7_trajectories.png")
    figures.fig2(paper_game(eta), out / "fig2_escape_set.png")
    shipped = _ship(rep) if preset["ship_checkpoints"] else []
    verdicts = _claims(table, fig8)
    write_json(out / "claims.json", verdicts)
    seconds = time.perf_counter() - start

    lines = [f"# Reproduction of Xu et al. (2022), `{preset['name']}` preset", "",
             f"Written by `python train/reproduce.py {preset['name']}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}). "
             f"{len(rep.rows)} finished runs, {budget} training episodes each. Every sheep is evaluated by the canonical "
             f"protocol (`dogsheep_marl.evaluation`, seed {rep.seed}) against the scripted dog (eq. 11) on the same start "
             f"states: the paper's {PAPER_EPISODES} episodes and {rep.large:,} episodes (the smaller set is the start "
             "of the larger), under the paper's reward (the time-out reward of eq. 20 on, for DQN-T and DDPG-T too).", ""]
    if rep.missing:
        lines += [f"**Missing runs** ({len(rep.missing)} planned, not finished): "
                  + ", ".join(f"{MODEL_LABELS[m]} η={e:g} seed {s}" for m, e, s in rep.missing) + ".", ""]
    lines += [f"## Table 2 / Fig. 6 at η = {eta:g}", "",
              "Models: mean over seeds [95% Student-t interval over seeds]. Reference sheep (one deterministic policy, "
              "or the random sheep's one seeded run): one evaluation [95% Wilson interval]. 'Its oracle': the exact "
              "escape probability of the best sheep in the model's action set (`dogsheep_marl.analysis.oracle`). The "
              "named sheep play exact deflections (`sheep_action=continuous`).", "",
              *_table2_markdown(table, rep.large), "", "![Table 2 / Fig. 6](fig6_table2.png)", "",
              "## Fig. 8: improvement over the straight sheep", "",
              f"Escape rate on {rep.large:,} episodes minus the straight sheep's on the same starts, in percentage "
              "points, mean over seeds [95% interval]; the ceiling is the oracle of the model's action set on the "
              "same starts; 'timed out': the share of those episodes the model's sheep ended by the time-out "
              "(`max_cycles`), neither escaping nor caught.", "",
              *_fig8_markdown(fig8), "", "![Fig. 8](fig8_improvement.png)", "",
              "## Fig. 7: trajectories", "",
              f"The first {preset['trajectories']} protocol starts from which the oracle escapes but the straight sheep "
              "is caught; every sheep starts from the same ones. Each episode is rotated so that its dog starts at the top.",
              "", "![Fig. 7](fig7_trajectories.png)", "",
              "## Fig. 2 with the exact escapable set", "", "![Fig. 2](fig2_escape_set.png)", "",
              "## The paper's claims", ""]
    for c in verdicts:
        lines += [f"- **{c['claim']}** — *{c['verdict']}*."] + [f"  - {e}" for e in c["evidence"]] + [f"  - Why: {c['why']}"]
    lines += ["", "## Time", "", *_timings_markdown(rep.rows, rep.runs),
              f"- Evaluations and figures of this report: {seconds:.0f} s.", "", "## Files", "",
              "- `runs.csv`: every run (training and evaluations; `run_dir` is relative to the runs folder); `table2.csv`, `fig8.csv`: the tables above; "
              "`claims.json`: the verdicts."]
    if shipped:
        lines.append("- Shipped checkpoints (policy only): " + ", ".join(f"`{p}`" for p in shipped) + ".")
    path = out / "report.md"
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return path


SHIPPED_DIR = Path(__file__).resolve().parents[2] / "checkpoints"


def _ship(rep: Reproduction) -> list[str]:
    """Copy the lowest seed's run of every planned model and speed ratio into ``checkpoints/``."""
    seed0 = min(rep.preset["table"]["seeds"] + rep.preset["improvement"]["seeds"])
    shipped = []
    for model, eta, seed in planned_runs(rep.preset):
        if seed == seed0 and (model, eta, seed) in rep.by_run:
            name = ship.shipped_name(model, eta, seed)
            folder = run_dir(rep.runs, model, eta, seed)
            ship.strip_checkpoint(folder / CHECKPOINT, SHIPPED_DIR / name, collect.load_results(folder / RESULTS))
            shipped.append(f"checkpoints/{name}")
    return shipped
