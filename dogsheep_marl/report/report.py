"""``results/<name>/report.md``: the reproduction's tables, figures and claims.

:func:`build` evaluates what the runs under ``runs`` left (every run on the
paper's 500 episodes and on the preset's large N, the baselines and oracles on
the same starts; :mod:`.evaluations`), writes ``runs.csv`` (every run),
``table2.csv``, ``fig8.csv``, the figures (:mod:`.figures`) and ``report.md``, and
copies every run's model into ``<out>/checkpoints/`` when the preset ships them.
Runs the preset planned but that did not finish are listed as missing. Every
run's model, algorithm and action set are read from the run (its ``results.json``)
or, for a planned run not yet finished, from the config the preset trains it
with: any model config (``td3``, ``dqn_fine``, ...) is reported as the paper's are.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

from .. import grading
from ..provenance import code_hash
from ..runfiles import CHECKPOINT, RESULTS
from ..analysis.oracle import solve
from ..atomic import atomic_path, write_json
from ..params import GameParams
from ..policies import ScriptedDog
from ..training.checkpoint import load_policy
from . import claims, collect, figures, ship
from .evaluations import (FIXED_ANGLES, PAPER_EPISODES, REFERENCES, fixed_angle_ceilings, grade_reference, grade_run,
                          paper_game, reference_policy)
from .sweep import member_config, planned_runs, run_dir

REFERENCE_LABELS = {
    "straight": "straight (baseline 1)", "random": "random (baseline 2)", "kinematic": "kinematic (§4.2)",
    "tangent": "tangent", "away_attenuated": "away, attenuated", "away_fixed": "away, fixed π/4",
    "oracle_attenuated": "oracle, attenuated", "oracle_continuous": "oracle, continuous",
    "oracle_fixed": "oracle, fixed π/4",
}
FIG7_MODELS = ("dqn", "ddpg")  # the paper's Fig. 7 draws these two, where their runs finished
TIMINGS = "timings.json"  # in the runs folder: every sweep reproduce.py launched there


def label(model: str) -> str:
    """A model's name as the tables print it: ``dqn_t`` -> ``DQN-T``, ``td3`` -> ``TD3``."""
    return model.upper().replace("_", "-")


def _range(summary: dict, scale: float = 1.0, digits: int = 3) -> str:
    """A summary over seeds as ``mean (min–max over n seeds)``, or one number."""
    if summary["n"] == 0:
        return "—"
    mean, low, high = (scale * summary[k] for k in ("mean", "low", "high"))
    if summary["n"] == 1:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ({low:.{digits}f}–{high:.{digits}f})"


def _wilson(grade: dict) -> str:
    return f"{grade['escape_rate']:.3f} [{grade['escape_ci_low']:.3f}, {grade['escape_ci_high']:.3f}]"


def _one(value: float) -> dict:
    return {"values": [value], "mean": value, "low": value, "high": value, "n": 1}


class Reproduction:
    """The grades of one preset's runs, computed once and shared by the tables and figures."""

    def __init__(self, preset: dict, runs):
        self.preset, self.runs = preset, Path(runs)
        self.large, self.seed = preset["evaluation"]["large_episodes"], preset["evaluation"]["seed"]
        self.resolution_error = preset["evaluation"]["resolution_error"]
        self.reference_dir = self.runs / "references"
        self.rows, self.gammas = [], {}
        for path in collect.result_files(self.runs):
            results = collect.load_results(path)
            grade = grade_run(path.parent, self.large, self.seed, self.resolution_error)
            self.rows.append(collect.run_row(results, path.parent.relative_to(self.runs).as_posix(), grade))
            self.gammas.setdefault(label(results["model"]), set()).add(results["config"]["model"]["gamma"])
        self.by_run = {(r["model"], float(r["speed_ratio"]), int(r["seed"])): r for r in self.rows}
        self.missing = [run for run in planned_runs(preset) if run not in self.by_run]
        self.commits = sorted({str(r["git_commit"]) + ("+dirty" if r["git_dirty"] else "") for r in self.rows})
        self.codes = sorted({str(r["training_code"]) for r in self.rows})  # the grades are all this report's

    def reference(self, name: str, speed_ratio: float) -> dict:
        return grade_reference(name, speed_ratio, self.large, self.seed, self.reference_dir, self.resolution_error)

    def action_set(self, model: str) -> str:
        """The action set ``model``'s sheep act in: its finished runs' (``results.json``),
        else that of the config the preset trains it with."""
        for r in self.rows:
            if r["model"] == model:
                return r["sheep_action"]
        return member_config(self.preset, self.runs, model, self.preset["table"]["speed_ratio"], 0)["env"]["sheep_action"]

    def ceiling(self, model: str, speed_ratio: float) -> float:
        """The escape rate of the oracle of ``model``'s action set on the report's starts."""
        return self.reference(f"oracle_{self.action_set(model)}", speed_ratio)["escape_rate"]

    def model_rows(self, model: str, speed_ratio: float, seeds) -> list[dict]:
        return [self.by_run[(model, speed_ratio, s)] for s in seeds if (model, speed_ratio, s) in self.by_run]

    # -- Table 2 / Fig. 6 -----------------------------------------------------------------------
    def table2(self) -> list[dict]:
        """One entry per model (every seed, and their range) and per reference sheep."""
        eta, seeds = self.preset["table"]["speed_ratio"], self.preset["table"]["seeds"]
        entries = []
        for model in self.preset["table"]["models"]:
            rows = self.model_rows(model, eta, seeds)
            pick = lambda key: collect.seed_summary([r[key] for r in rows if r[key] is not None])  # noqa: E731
            entries.append({
                "name": model, "label": label(model), "kind": "model", "seeds": [r["seed"] for r in rows],
                "paper_escape": [r["paper_escape_rate"] for r in rows],
                "paper": pick("paper_escape_rate"), "paper_reward": pick("paper_mean_return"),
                "escape": pick("escape_rate"), "reward": pick("mean_return"), "regret": pick("regret_points"),
                "fraction": pick("fraction_of_oracle"), "timed_out": pick("truncation_rate"),
                "beats_oracle": sum(int(r["beats_oracle"] or 0) for r in rows),
                "oracle": self.ceiling(model, eta),
            })
        for name in REFERENCES:
            g = self.reference(name, eta)
            escape = dict(_one(g["escape_rate"]), low=g["escape_ci_low"], high=g["escape_ci_high"])
            entries.append({
                "name": name, "label": REFERENCE_LABELS[name], "kind": "oracle" if name.startswith("oracle") else "baseline",
                "seeds": [], "paper_escape": [], "paper": _one(g["paper"]["escape_rate"]),
                "paper_reward": _one(g["paper"]["mean_return"]), "escape": escape, "reward": _one(g["mean_return"]),
                "regret": _one(g["regret_points"]), "fraction": _one(g["fraction_of_oracle"]),
                "timed_out": _one(g["truncation_rate"]), "beats_oracle": g["beats_oracle"],
                "oracle": g["oracle_escape_rate"], "grade": g,
            })
        return entries

    # -- Fig. 8 -------------------------------------------------------------------------------
    def fig8(self) -> dict:
        """Per speed ratio: the straight sheep's escape rate, each model's
        improvement over it (every seed and their range, same starts) and its
        oracle's improvement."""
        sweep = self.preset["improvement"]
        etas = sweep["speed_ratios"]
        straight = [self.reference("straight", eta)["escape_rate"] for eta in etas]
        series, seeds, ceilings, timeouts = {}, {}, {}, {}
        for model in sweep["models"]:
            name = label(model)
            points, per_seed, timed_out = [], [], []
            for eta, base in zip(etas, straight):
                rows = self.model_rows(model, eta, sweep["seeds"])
                per_seed.append([r["escape_rate"] - base for r in rows])
                points.append(collect.seed_summary(per_seed[-1]) if rows else None)
                timed_out.append(statistics.fmean(r["truncation_rate"] for r in rows) if rows else None)
            series[name], seeds[name], timeouts[name] = points, per_seed, timed_out
            ceilings[name] = [self.ceiling(model, eta) - base for eta, base in zip(etas, straight)]
        return {"speed_ratios": etas, "straight": straight, "series": series, "seeds": seeds, "ceilings": ceilings,
                "timeouts": timeouts}

    def fixed_angles(self) -> list[dict]:
        """The oracle of each fixed angle beside the attenuated set, at Fig. 8's speed ratios and Table 2's."""
        etas = sorted({*self.preset["improvement"]["speed_ratios"], self.preset["table"]["speed_ratio"]})
        return fixed_angle_ceilings(etas, self.reference_dir)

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
                sheep[f"{label(model)} (seed {seed0})"] = (policy, policy.params)
        sheep[REFERENCE_LABELS["oracle_continuous"]] = (oracle.policy(), params)
        columns = {}
        for name, (policy, game) in sheep.items():
            if hasattr(policy, "seed"):
                policy.seed(self.seed + 1)
            columns[name] = [figures.trajectory(policy, ScriptedDog(game), game, start) for start in starts]
        return columns, params


def _claims(table: list[dict], fig8: dict, fixed_angles: dict, gammas: dict) -> list[dict]:
    """Every claim the finished runs can test; the others marked as not tested."""
    by = {e["name"]: e for e in table}
    have = {name for name, e in by.items() if e["kind"] != "model" or e["escape"]["n"] > 0}
    summary = lambda name: by[name]["escape"]  # noqa: E731
    results = []
    models = [e["name"] for e in table if e["kind"] == "model" and e["name"] in have]

    def untested(claim, needs):
        return {"claim": claim, "metric": "escape rate", "verdict": "not tested", "why": f"needs finished runs of {needs}",
                "evidence": []}

    if models:
        results.append(claims.improvement_over_baselines(
            {by[m]["label"]: summary(m) for m in models},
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
        ceilings = {e["label"]: e["oracle"] for e in table if e["kind"] == "model"}
        ceilings.update({"DQN": by["oracle_attenuated"]["oracle"], "DQN-A": by["oracle_fixed"]["oracle"]})
        results.append(claims.refined_beat_ablations({by[m]["label"]: summary(m) for m in refined},
                                                     {by[m]["label"]: summary(m) for m in ablations}, ceilings))
    else:
        results.append(untested("DQN and DDPG both beat DQN-T, DDPG-T and DQN-A.", "DQN or DDPG and an ablation"))
    if {"dqn", "dqn_t", "dqn_a"} <= have:
        results.append(claims.attenuation_versus_timeout(summary("dqn"), summary("dqn_t"), summary("dqn_a"), fixed_angles))
    else:
        results.append(untested("The attenuation mechanism helps DQN more than the time-out reward does.", "DQN, DQN-T and DQN-A"))
    if len(fig8["speed_ratios"]) > 1 and any(sum(p is not None for p in s) > 1 for s in fig8["series"].values()):
        results.append(claims.improvement_grows(fig8["speed_ratios"], fig8["series"], fig8["ceilings"], fig8["timeouts"],
                                                {k: sorted(v) for k, v in gammas.items()}))
    else:
        results.append(untested("The improvement over the straight sheep grows with the speed ratio η.",
                                "models at two or more speed ratios"))
    return results


def _table2_markdown(table: list[dict], large: int) -> list[str]:
    lines = [f"| sheep | seeds | escape rate, {PAPER_EPISODES} episodes | mean reward, {PAPER_EPISODES} episodes "
             f"| escape rate, {large:,} episodes | mean reward, {large:,} episodes | regret (points) | fraction of oracle "
             "| oracle, same starts | timed out |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for e in table:
        seeds = ",".join(str(s) for s in e["seeds"]) if e["kind"] == "model" else "—"
        oracle = "—" if e["oracle"] is None else f"{e['oracle']:.3f}"
        escape = _range(e["escape"]) if e["kind"] == "model" else _wilson(e["grade"])
        flag = f" ⚑ {e['beats_oracle']} starts beat the oracle" if e["beats_oracle"] else ""
        fraction = "—" if e["fraction"]["n"] == 0 or e["fraction"]["mean"] is None else _range(e["fraction"])
        lines.append(f"| {e['label']} | {seeds} | {_range(e['paper'])} | {_range(e['paper_reward'], digits=2)} | "
                     f"{escape} | {_range(e['reward'], digits=2)} | {_range(e['regret'], digits=2)} | {fraction}{flag} | "
                     f"{oracle} | {_range(e['timed_out'], 100, 1)}% |")
    return lines


def _away_note(table: list[dict]) -> list[str]:
    """Where "always turn away from the dog" reaches a two-action set's oracle."""
    by = {e["name"]: e for e in table}
    lines = []
    for action_set, model in (("attenuated", "DQN"), ("fixed", "DQN-A")):
        away, oracle = by.get(f"away_{action_set}"), by.get(f"oracle_{action_set}")
        if away is None or oracle is None:
            continue
        g = away["grade"]
        same = g["regret_points_low"] <= 0 <= g["regret_points_high"]
        lines.append(f"- **{model}'s ceiling and the `away` sheep**: always turning away from the dog in the {action_set} "
                     f"set escapes {g['escape_rate']:.4f} against its oracle's {g['oracle_escape_rate']:.4f} on the same "
                     f"starts (regret {g['regret_points']:.2f} points [{g['regret_points_low']:.2f}, "
                     f"{g['regret_points_high']:.2f}]): "
                     + ("the one-line rule already reaches the ceiling, so a learner reaching it has learned no more than "
                        "that rule." if same else "the ceiling asks more than that rule."))
    return lines


def _fixed_angles_markdown(rows: list[dict]) -> list[str]:
    labels = ["attenuated"] + [f"fixed {k}" for k in FIXED_ANGLES]
    lines = ["| η | " + " | ".join(labels) + " | best fixed |", "|" + "---|" * (len(labels) + 2)]
    for r in rows:
        best = max((k for k in labels[1:]), key=lambda k: r[k])
        lines.append(f"| {r['speed_ratio']:g} | " + " | ".join(f"{r[k]:.4f}" for k in labels) + f" | {best} |")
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
            cells += ["—" if p is None else _range(p, 100, 1), f"{100 * fig8['ceilings'][k][i]:+.1f}",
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
            f"{label(m)} {sum(v) / len(v):.0f} s ({len(v)} runs)" for m, v in per_model.items()) + ".")
    path = runs / TIMINGS
    if path.is_file():
        # Training invocations only: a --no-train one times nothing but a report, and the last is below.
        for inv in (inv for inv in json.loads(path.read_text()) if "sweeps" in inv):
            report = f", report {inv['report_wall_seconds']:.0f} s" if "report_wall_seconds" in inv else ""
            lines.append(f"- `{inv['command']}` ({inv['started']}, n_jobs={inv['n_jobs']}): training sweeps "
                         f"{inv['train_wall_seconds']:.0f} s wall{report}.")
    return lines


def build(preset: dict, runs, out) -> Path:
    """Grade, tabulate, plot and write ``<out>/report.md``; returns its path."""
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rep = Reproduction(preset, runs)
    collect.write_csv(rep.rows, out / "runs.csv")
    table, fig8, angles = rep.table2(), rep.fig8(), rep.fixed_angles()
    eta = preset["table"]["speed_ratio"]
    table_columns = ("label", "kind", "seeds", *(f"{m}_{k}" for m in ("paper_escape", "paper_reward", "escape", "reward",
                                                                      "regret_points", "fraction_of_oracle")
                                                 for k in ("mean", "low", "high")), "oracle", "beats_oracle")
    fields = {"paper_escape": "paper", "paper_reward": "paper_reward", "escape": "escape", "reward": "reward",
              "regret_points": "regret", "fraction_of_oracle": "fraction"}
    collect.write_csv([{"label": e["label"], "kind": e["kind"], "seeds": " ".join(map(str, e["seeds"])),
                        **{f"{m}_{k}": e[f][k] for m, f in fields.items() for k in ("mean", "low", "high")},
                        "oracle": e["oracle"], "beats_oracle": e["beats_oracle"]} for e in table],
                      out / "table2.csv", table_columns)
    fig8_rows = []
    for i, r in enumerate(fig8["speed_ratios"]):
        row = {"speed_ratio": r, "straight": fig8["straight"][i]}
        for k, points in fig8["series"].items():
            p = points[i]
            row.update({f"{k}_mean": None if p is None else p["mean"], f"{k}_min": None if p is None else p["low"],
                        f"{k}_max": None if p is None else p["high"],
                        f"{k}_seeds": None if p is None else " ".join(f"{v:.5f}" for v in p["values"]),
                        f"{k}_ceiling": fig8["ceilings"][k][i], f"{k}_timed_out": fig8["timeouts"][k][i]})
        fig8_rows.append(row)
    collect.write_csv(fig8_rows, out / "fig8.csv", tuple(fig8_rows[0]))
    collect.write_csv(angles, out / "fixed_angles.csv", tuple(angles[0]))
    budget = rep.rows[0]["train_episodes"] if rep.rows else "?"
    tag = f"{preset['name']} preset, {budget} training episodes per run"
    figures.fig6(table, f"Table 2 / Fig. 6 at η = {eta:g} ({tag}); {rep.large:,} episodes; bars: the range over seeds "
                 "(models), 95% Wilson interval (references)", out / "fig6_table2.png")
    figures.fig8(fig8["speed_ratios"], fig8["series"], fig8["seeds"], fig8["ceilings"],
                 f"Fig. 8: improvement over the straight sheep\n({tag})", out / "fig8_improvement.png")
    columns, params = rep.fig7_columns()
    figures.fig7(columns, params, f"Fig. 7 at η = {eta:g}: the same starts for every sheep (sheep blue, dog red)",
                 out / "fig7_trajectories.png")
    figures.fig2(paper_game(eta), out / "fig2_escape_set.png")
    shipped = _ship(rep, out) if preset["ship_checkpoints"] else []
    by_eta = {r["speed_ratio"]: r for r in angles}
    fixed = {k: v for k, v in by_eta[float(eta)].items() if k != "speed_ratio"}
    verdicts = _claims(table, fig8, fixed, rep.gammas)
    write_json(out / "claims.json", verdicts)
    seconds = time.perf_counter() - start

    lines = [f"# Reproduction of Xu et al. (2022), `{preset['name']}` preset", "",
             f"Written by `python train/reproduce.py {preset['name']}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}). "
             f"{len(rep.rows)} finished runs, {budget} training episodes each. Every sheep is graded by "
             f"`dogsheep_marl.grading.grade` (grade v{grading.GRADE_VERSION}) against the scripted dog (eq. 11), paired "
             f"with the oracle of its own action set on the same {rep.large:,} protocol starts (seed {rep.seed}); the "
             f"paper's {PAPER_EPISODES}-episode figure is the first {PAPER_EPISODES} of them. Rewards are the paper's "
             "(the time-out reward of eq. 20 on, for DQN-T and DDPG-T too).", ""]
    if len(rep.codes) > 1:
        lines += [f"**Mixed code**: these runs were trained by {len(rep.codes)} versions of the training code "
                  f"(`training_code`: {', '.join(rep.codes)}; commits {', '.join(rep.commits)}); see the "
                  "`git_commit` and `training_code` columns of `runs.csv`. Every grade is this report's own.", ""]
    else:
        lines += [f"Code: every run trained by the same training code (`training_code` {rep.codes[0] if rep.codes else '—'}; "
                  f"commit(s) {', '.join(rep.commits) or '—'}); every grade is this report's own "
                  f"(`grade_code` {code_hash('grade')[:12]}).", ""]
    if rep.missing:
        lines += [f"**Missing runs** ({len(rep.missing)} planned, not finished): "
                  + ", ".join(f"{label(m)} η={e:g} seed {s}" for m, e, s in rep.missing) + ".", ""]
    lines += [f"## Table 2 / Fig. 6 at η = {eta:g}", "",
              "Both of the paper's metrics, escape rate and mean reward. Models: mean over seeds (smallest–largest "
              "seed). Reference sheep: one graded policy [95% Wilson interval]. Regret: the oracle's escapes minus the "
              "sheep's on the same starts, in points; fraction of oracle: the sheep's escapes ÷ the oracle's on those "
              "starts (the oracle of the sheep's own action set). ⚑: starts the sheep escapes and the oracle does "
              "not, a flag on the oracle's resolution. The named sheep play exact deflections "
              "(`sheep_action=continuous`).", "",
              *_table2_markdown(table, rep.large), "", *_away_note(table), "", "![Table 2 / Fig. 6](fig6_table2.png)", "",
              "## DQN-A's fixed angle", "",
              "The paper does not give DQN-A's fixed deflection (this project uses π/4). The oracle's escape probability "
              "(the DP's integral over the spawn) of each fixed angle beside the attenuated set of eq. 19:", "",
              *_fixed_angles_markdown(angles), "",
              "## Fig. 8: improvement over the straight sheep", "",
              f"Escape rate on {rep.large:,} episodes minus the straight sheep's on the same starts, in percentage "
              "points, mean over seeds (smallest–largest seed); the ceiling is the oracle of the model's action set on "
              "the same starts; 'timed out': the share of those episodes the model's sheep ended by the time-out "
              "(`max_cycles`), neither escaping nor caught.", "",
              *_fig8_markdown(fig8), "", "![Fig. 8](fig8_improvement.png)", "",
              "## Fig. 7: trajectories", "",
              f"The first {preset['trajectories']} protocol starts from which the oracle escapes but the straight sheep "
              "is caught; every sheep starts from the same ones. Each episode is rotated so that its dog starts at the top.",
              "", "![Fig. 7](fig7_trajectories.png)", "",
              "## Fig. 2 with the escapable set", "", "![Fig. 2](fig2_escape_set.png)", "",
              "## The paper's claims", "",
              f"Verdicts: *holds* or *does not hold* when every seed agrees (at least {claims.MIN_SEEDS} seeds), or "
              "when the oracle itself decides it; otherwise *not resolved*.", ""]
    for c in verdicts:
        lines += [f"- **{c['claim']}** ({c['metric']}) — *{c['verdict']}*."] + [f"  - {e}" for e in c["evidence"]] \
            + [f"  - Why: {c['why']}"]
    lines += ["", "## Time", "", *_timings_markdown(rep.rows, rep.runs),
              f"- Grades and figures of this report: {seconds:.0f} s.", "", "## Files", "",
              "- `runs.csv`: every run (training, provenance and grade; `run_dir` is relative to the runs folder); "
              "`table2.csv`, `fig8.csv`, `fixed_angles.csv`: the tables above; `claims.json`: the verdicts."]
    if shipped:
        lines.append("- Shipped checkpoints (policy only): " + ", ".join(f"`{p}`" for p in shipped) + ".")
    path = out / "report.md"
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return path


def _ship(rep: Reproduction, out: Path) -> list[str]:
    """Strip every planned run (each model, speed ratio and seed) into
    ``<out>/checkpoints/`` (the report writes nothing outside ``out``)."""
    shipped = []
    for model, eta, seed in planned_runs(rep.preset):
        if (model, eta, seed) in rep.by_run:
            name = ship.shipped_name(model, eta, seed)
            folder = run_dir(rep.runs, model, eta, seed)
            ship.strip_checkpoint(folder / CHECKPOINT, out / "checkpoints" / name, collect.load_results(folder / RESULTS),
                                  folder.relative_to(rep.runs).as_posix())
            shipped.append(f"checkpoints/{name}")
    return shipped
