"""``results/algorithms/report.md``: the algorithm table (issue #28), every learner graded against the oracle.

:func:`build` reads every run under the runs folder (:mod:`.algorithm_table`: its
row, algorithm and action set from its own files), and writes into ``out``:
``runs.csv`` (every run), ``table.csv`` (every row × η), ``learning_curves.png``
(one panel per η, the validation curves in fractions of the oracle, the imitation
rows as levels), ``claims.json`` (the verdicts) and ``report.md``; with the preset's
``ship_checkpoints``, every row's seed-0 checkpoints (policy only) in
``<out>/checkpoints/<row>_eta<η>_seed<seed>.pt``.

Verdicts (:mod:`.claims`): *holds* / *does not hold* when every seed decides it (with
:data:`.claims.MIN_SEEDS` seeds), else *not resolved*. The issue's targets: every RL
row at η ≤ 4 reaches 95% of the oracle by every seed; the best row at each η ≤ 4
(by its mean) is above every other by every seed, and reaches 98%; at η = 4.5 the
best continuous row reaches 90%. Where a row misses 95%, the report says why, from
its own numbers: its budget (cut below the paper's), its time-outs and saturation,
its validation curve (still rising at its end, or never reaching the mark), and the
imitation row of its network and action set (the network can hold it, or not).
"""

from __future__ import annotations

import time
from pathlib import Path

from .. import grading
from ..atomic import write_json
from ..runfiles import CHECKPOINT, RESULTS
from . import algorithm_preset, claims, collect, figures, ship
from .algorithm_table import CSV_COLUMNS, LEVELS, Row, csv_rows, read_runs, rows
from .report import label
from .sweep import COST_EPISODES, planned_runs

TARGET, BEST_TARGET, KNIFE_EDGE_TARGET = 0.95, 0.98, 0.90  # issue #28's targets, fractions of the oracle
TARGET_ETA, KNIFE_EDGE_ETA = 4.0, 4.5  # the targets hold at η <= 4; the knife-edge one at 4.5 (continuous)


def row_label(row: Row) -> str:
    """``DQN-181``, ``TD3``; an imitation row ``BC-DQN (imitation)``."""
    return label(row.name) + (" (imitation)" if row.kind == "imitation" else "")


def _pct(s: dict) -> str:
    return collect.summary_text(s, lambda x: f"{100 * x:.1f}%", lambda x: f"{100 * x:.1f}")


def _frames(n: float) -> str:
    return f"{n / 1000:.1f}k" if n >= 1000 else f"{n:.0f}"


def _reached(cell, level: float) -> str:
    s = cell.reached(level)
    if s["seeds"] == 0:
        return "—"
    if s["n"] == 0:
        return "not reached"
    text = _frames(s["low"]) if s["n"] == 1 else f"{_frames(s['low'])}–{_frames(s['high'])}"
    return text + (f" ({s['never']}/{s['seeds']} seeds not reached)" if s["never"] else "")


def _grid(table: list[Row], etas, cell_text) -> list[str]:
    lines = ["| row | action set | " + " | ".join(f"η = {eta:g}" for eta in etas) + " |",
             "|---|---|" + "---|" * len(etas)]
    for row in table:
        cells = [cell_text(row.cells[eta]) if eta in row.cells else "—" for eta in etas]
        lines.append(f"| {row_label(row)} | {row.action_set} | " + " | ".join(cells) + " |")
    return lines


def _fraction_text(cell) -> str:
    flag = f" ⚑ above the oracle: seeds {cell.above_oracle}" if cell.above_oracle else ""
    return _pct(cell.fraction) + flag


def _shares_text(cell) -> str:
    t, s = cell.summary("truncation_rate"), cell.summary("saturation_rate")
    sat = "—" if s["n"] == 0 else f"{100 * s['mean']:.1f}%"
    return f"{100 * t['mean']:.1f}% / {sat}" if t["n"] else "—"


def _budget_lines(table: list[Row]) -> list[str]:
    lines = ["| row | kind | algorithm | network | action set | training episodes per run | mean frames per run "
             "| mean training seconds per run |", "|---|---|---|---|---|---|---|---|"]
    for row in table:
        if row.kind == "imitation":
            fits, teacher = row.runs[0].grade["fits"], row.runs[0].grade["config"]["imitation"].get("teacher", "oracle")
            budget = f"the {teacher}'s labels on {fits[-1]['dataset']:,} states, {len(fits)} fit(s) (not RL)"
            if "teacher_grade" in row.runs[0].grade:
                shown = [r.grade["teacher_grade"]["fraction_of_oracle"] for r in row.runs]
                budget += f"; the {teacher} itself: {100 * min(shown):.1f}–{100 * max(shown):.1f}% of the oracle"
        else:
            episodes = ", ".join(f"{e:,}" for e in row.episodes)
            cut = [e for e in row.episodes if e < COST_EPISODES]
            budget = episodes + (f" (**cut** from the paper's {COST_EPISODES:,}; docs/algorithms.md)" if cut else "")
            if row.started_from:
                budget += f"; its actor started from {started_label(row, table)}"
        frames = "—" if row.mean_frames is None else f"{row.mean_frames:,.0f}"
        network = row.network + (f" on {row.inputs}" if row.inputs else "")
        lines.append(f"| {row_label(row)} | {row.kind} | {row.algorithm} | {network} | {row.action_set} | {budget} "
                     f"| {frames} | {row.mean_seconds:.0f} |")
    return lines


def started_label(row: Row, table: list[Row]) -> str:
    """Whose network started ``row``'s actors: a row of ``table`` (its run of the same seed), or a checkpoint."""
    start = next((r for r in table if r.name == row.started_from), None)
    return f"{row_label(start)}'s network of its seed" if start is not None else f"the network of {row.started_from}"


def _why(row: Row, eta: float, table: list[Row]) -> str:
    """Why ``row`` misses 95% of the oracle at ``eta``, from its own numbers."""
    cell = row.cells[eta]
    f = cell.fraction
    reasons = []
    cut = [e for e in row.episodes if e < COST_EPISODES]
    if cut:
        reasons.append(f"its budget is {', '.join(f'{e:,}' for e in cut)} episodes, cut from the paper's {COST_EPISODES:,}")
    t = cell.summary("truncation_rate")
    if t["n"] and t["mean"] >= claims.TIMED_OUT:
        reasons.append(f"it waits: {100 * t['mean']:.0f}% of its graded episodes end by the time-out")
    s = cell.summary("saturation_rate")
    if s["n"] and s["mean"] >= claims.TIMED_OUT:
        reasons.append(f"its first actions saturate on {100 * s['mean']:.0f}% of the starts")
    reached = cell.reached(TARGET)
    if reached["seeds"] and reached["never"]:
        rising = [r for r in cell.runs if len(r.curve) >= 2 and r.curve[-1][2] is not None and r.curve[-2][2] is not None
                  and r.curve[-1][2] > r.curve[-2][2]]
        reasons.append(f"its validation curve never reaches 95% in {reached['never']} of {reached['seeds']} seeds"
                       + (f", still rising at the end in {len(rising)}" if rising else ""))
    start = next((r for r in table if r.name == row.started_from and eta in r.cells), None)
    if start is not None:  # what it started from, not what another network holds, is its reference
        reasons.append(f"its actor started from {started_label(row, table)}, which reaches {_pct(start.cells[eta].fraction)}")
    twins = [r for r in table if start is None and r.kind == "imitation" and r.action_set == row.action_set
             and eta in r.cells]
    for twin in twins:
        g = twin.cells[eta].fraction
        if not g["n"]:
            continue
        shape = f"{' × '.join(map(str, twin.hidden))} {twin.network.upper()} network" + (
            f" on {twin.inputs}" if twin.inputs else "")
        if (twin.hidden, twin.inputs) != (row.hidden, row.inputs):  # another shape than the row's: no conclusion
            reasons.append(f"{row_label(twin)} (a {shape}) reaches {_pct(g)}")
            continue
        holds = g["mean"] >= TARGET
        reasons.append(f"{row_label(twin)}, the same {' × '.join(map(str, twin.hidden))} shape, reaches {_pct(g)}: "
                       + ("a network of this shape can hold it (the learner did not find it)" if holds
                          else "told the oracle's answer, a network of this shape falls short too (at the imitation "
                               "rows' budget), so the shortfall is not the learner's alone"))
    return (f"{row_label(row)} at η = {eta:g}: {_pct(f)} — " + ("; ".join(reasons) or "no cause in its numbers")
            + ". Its curve: learning_curves.png.")


def verdicts(table: list[Row], etas) -> list[dict]:
    """The issue's targets and the best row at each η (module docstring)."""
    rl = [r for r in table if r.kind == "rl"]
    out = []
    for row in rl:
        for eta in (e for e in etas if e <= TARGET_ETA and e in row.cells):
            f = row.cells[eta].fraction
            out.append({"claim": f"{row_label(row)} reaches {TARGET:.0%} of the oracle at η = {eta:g} by every seed",
                        "metric": "fraction of the oracle", "verdict": claims.reaches(f, TARGET),
                        "evidence": [_pct(f)], "row": row.name, "speed_ratio": eta})
    for eta in etas:
        here = {row_label(r): r.cells[eta].fraction for r in rl if eta in r.cells and r.cells[eta].fraction["n"]}
        if not here:
            continue
        best, verdict, ties = claims.best_of(here)
        out.append({"claim": f"{best} is the best learner at η = {eta:g} (above every other by every seed)",
                    "metric": "fraction of the oracle", "verdict": verdict, "speed_ratio": eta,
                    "evidence": [f"{name}: {_pct(s)}" for name, s in sorted(here.items(), key=lambda kv: -kv[1]["mean"])]
                    + ([f"not resolved from {', '.join(ties)}"] if ties else [])})
        if eta <= TARGET_ETA:
            out.append({"claim": f"the best learner at η = {eta:g} ({best}) reaches {BEST_TARGET:.0%} by every seed",
                        "metric": "fraction of the oracle", "verdict": claims.reaches(here[best], BEST_TARGET),
                        "evidence": [_pct(here[best])], "speed_ratio": eta})
    for started in (False, True):  # from its own draws; from an imitation row's network (pre-training, then RL)
        continuous = {row_label(r): r.cells[KNIFE_EDGE_ETA].fraction for r in rl if bool(r.started_from) == started
                      and r.action_set == "continuous" and KNIFE_EDGE_ETA in r.cells}
        if not continuous:
            continue
        best = max(continuous, key=lambda k: continuous[k]["mean"])
        how = ", its actor started from an imitation network" if started else ""
        out.append({"claim": f"at η = {KNIFE_EDGE_ETA:g} a continuous learner ({best}, the best{how}) takes the "
                             f"knife-edge escapes: {KNIFE_EDGE_TARGET:.0%} of the oracle by every seed",
                    "metric": "fraction of the oracle", "verdict": claims.reaches(continuous[best], KNIFE_EDGE_TARGET),
                    "evidence": [_pct(continuous[best])], "speed_ratio": KNIFE_EDGE_ETA})
    told = {row_label(r): r.cells[KNIFE_EDGE_ETA].fraction for r in table if r.kind == "imitation"
            and r.action_set == "continuous" and KNIFE_EDGE_ETA in r.cells and r.cells[KNIFE_EDGE_ETA].fraction["n"]}
    if told:  # can a network hold them when it is told the answer (not RL)
        best = max(told, key=lambda k: told[k]["mean"])
        out.append({"claim": f"at η = {KNIFE_EDGE_ETA:g} a network told the answer ({best}, the best imitation row) "
                             f"holds the knife-edge escapes: {KNIFE_EDGE_TARGET:.0%} of the oracle by every seed",
                    "metric": "fraction of the oracle", "verdict": claims.reaches(told[best], KNIFE_EDGE_TARGET),
                    "evidence": [_pct(told[best])], "speed_ratio": KNIFE_EDGE_ETA})
    return out


def _ship(table: list[Row], runs: Path, out: Path) -> list[str]:
    """Every row's seed-0 (its smallest seed's) runs, policy only, into ``<out>/checkpoints/``."""
    shipped = []
    for row in table:
        seed0 = min(r.seed for r in row.runs)
        for r in (r for r in row.runs if r.seed == seed0):
            name = ship.shipped_name(row.name, r.speed_ratio, r.seed)
            target = out / "checkpoints" / name
            target.parent.mkdir(parents=True, exist_ok=True)
            folder = runs / r.run_dir
            if r.kind == "imitation":  # already policy only (training/imitation.py)
                ship.relocate_checkpoint(folder / CHECKPOINT, target, r.run_dir)
            else:
                ship.strip_checkpoint(folder / CHECKPOINT, target, collect.load_results(folder / RESULTS), r.run_dir)
            shipped.append(f"checkpoints/{name}")
    return shipped


def build(preset: dict, runs, out) -> Path:
    """Read, tabulate, plot and write ``<out>/report.md``; returns its path."""
    start = time.perf_counter()
    runs, out = Path(runs), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    found = read_runs(runs, runs / "references")
    table = rows(found, [*preset["learners"], *preset["imitation"]])
    etas = sorted({eta for row in table for eta in row.cells} | set(preset["speed_ratios"]))
    have = {(r.row, r.speed_ratio, r.seed) for r in found}
    planned = planned_runs(preset) + algorithm_preset.planned_imitation(preset)
    missing = [run for run in planned if run not in have]
    collect.write_csv(csv_rows(found), out / "runs.csv", CSV_COLUMNS)
    cells = [{"row": row.name, "kind": row.kind, "algorithm": row.algorithm, "action_set": row.action_set,
              "speed_ratio": eta, "seeds": " ".join(str(r.seed) for r in cell.runs),
              **{f"fraction_{k}": cell.fraction[k] for k in ("mean", "low", "high")},
              **{f"frames_to_{round(100 * lv)}_{k}": cell.reached(lv)[k] for lv in LEVELS for k in ("low", "high", "never")},
              "truncation_mean": cell.summary("truncation_rate")["mean"],
              "saturation_mean": cell.summary("saturation_rate")["mean"]}
             for row in table for eta, cell in sorted(row.cells.items())]
    if cells:
        collect.write_csv(cells, out / "table.csv", tuple(cells[0]))
    panels = {eta: {row_label(row): [[(f, x) for f, _, x in r.curve if x is not None] for r in row.cells[eta].runs]
                    for row in table if row.kind == "rl" and eta in row.cells} for eta in etas}
    levels = {eta: {row_label(row): row.cells[eta].fraction["mean"] for row in table
                    if row.kind == "imitation" and eta in row.cells} for eta in etas}
    figures.learning_curves(panels, levels, f"{preset['name']} preset: validation escapes ÷ the oracle's on the same "
                            "validation starts\n(a line per seed; dotted: the imitation rows' graded fractions)",
                            out / "learning_curves.png")
    found_verdicts = verdicts(table, etas)
    write_json(out / "claims.json", found_verdicts)
    shipped = _ship(table, runs, out) if preset["ship_checkpoints"] else []
    misses = [_why(row, eta, table) for row in table if row.kind == "rl" for eta in sorted(row.cells)
              if row.cells[eta].fraction["n"] and row.cells[eta].fraction["low"] < TARGET]

    lines = [f"# The algorithm table, `{preset['name']}` preset", "",
             f"Written by `python train/reproduce.py {preset['name']}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}). "
             f"{len(found)} finished runs, {len(table)} rows, η ∈ {{{', '.join(f'{e:g}' for e in etas)}}}. Every sheep is "
             f"graded by `dogsheep_marl.grading.grade` (grade v{grading.GRADE_VERSION}) against the scripted dog (eq. 11), "
             "paired with the oracle of its own action set on the same starts: the *fraction of the oracle* is its "
             "escapes ÷ the oracle's there. Rows are read from the runs (their `model.name`, algorithm and action set). "
             "What each column means: docs/algorithms.md.", ""]
    if missing:
        lines += [f"**Missing runs** ({len(missing)} planned, not finished): "
                  + ", ".join(f"{label(m)} η={e:g} seed {s}" for m, e, s in missing) + ".", ""]
    lines += ["## Budgets", "", *_budget_lines(table), "",
              "## Fraction of the oracle", "",
              "The final grade's fraction of the oracle, mean over seeds (smallest–largest seed). ⚑: a seed above the "
              "oracle on the same starts (a bug, or the oracle's resolution: never hidden).", "",
              *_grid(table, etas, _fraction_text), "",
              "## Frames to 95% and 99% of the oracle", "",
              "The training frames at the first periodic evaluation whose validation escape rate is at least 95% "
              "(99%) of the oracle's on the same validation starts: smallest–largest seed; *not reached*: no seed did. "
              "Imitation rows have no curve (—).", "", "95%:", "", *_grid(table, etas, lambda c: _reached(c, 0.95)), "",
              "99%:", "", *_grid(table, etas, lambda c: _reached(c, 0.99)), "",
              "## Time-out and saturation shares", "",
              "Mean over seeds: the share of graded episodes ended by the time-out / the share of starts whose first "
              "action is clipped (continuous sets; — elsewhere).", "", *_grid(table, etas, _shares_text), "",
              "## Learning curves", "", "![learning curves](learning_curves.png)", "",
              "## Verdicts", "",
              f"*holds* or *does not hold* when every seed decides it (at least {claims.MIN_SEEDS} seeds); otherwise "
              "*not resolved*.", ""]
    lines += [f"- **{c['claim']}** ({c['metric']}) — *{c['verdict']}*: " + "; ".join(c["evidence"]) for c in found_verdicts]
    lines += ["", "## Where 95% is missed, and why", ""] + ([f"- {m}" for m in misses] or ["- Nowhere: every seed of "
                                                                                        "every RL row reaches 95%."])
    lines += ["", "## Files", "", "- `runs.csv`: every run; `table.csv`: every row × η; `claims.json`: the verdicts; "
              f"`learning_curves.png`. Report written in {time.perf_counter() - start:.0f} s."]
    return collect.write_report(out, lines, shipped, "`dogsheep evaluate --sheep checkpoint:PATH` grades them")
