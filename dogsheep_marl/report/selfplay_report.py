"""The self-play report (issue #29): ``results/<preset>/report.md`` of a ``kind: selfplay`` preset.

Every number is read from the runs' own ``results.json`` (:mod:`.selfplay_table`): the table
per pair and η (the game's value, both sides' exploitability and NashConv, smallest–largest
seed, each target on every seed), the schemes compared (:mod:`.selfplay_figures`, and a
sentence derived from the curves saying which converged fastest and to what), cross-play at
the preset's speed ratios (:mod:`dogsheep_marl.training.selfplay_crossplay`), the
fixed-deflection experiment (the learned dog's exact best response against the target and
eq. 11's, by the DP and on the graded starts), and where a target is missed, the curve and
the reason from the run's own numbers. It ships the seed-0 dogs and sheep (:mod:`.ship`).
"""

from __future__ import annotations

import collections
import json
import time
from pathlib import Path

from ..atomic import write_json
from ..training.selfplay_crossplay import cross_play, write_cross_play
from . import collect, selfplay_figures, selfplay_preset, ship
from .report import TIMINGS
from .selfplay_table import cell, points, read_runs, runs_of, still_falling, verdict

DEFAULT_EPISODES = 3_000  # self-play's own budget (configs/budget/selfplay.yaml)


def _budget_lines(preset: dict, found) -> list[str]:
    lines = ["| runs | part | training episodes | gradings every | starts per grading | final grade starts "
             "| mean frames per run | mean wall seconds per run |", "|---|---|---|---|---|---|---|---|"]
    for folder, where in selfplay_preset.folders(preset).items():
        mine = [r for r in found if r.folder == folder]
        if not mine:
            continue
        b = mine[0].results["config"]["budget"]
        frames = collect.seed_summary(r.results["train_frames"] for r in mine)["mean"]
        wall = collect.seed_summary(r.results["wall_seconds"] for r in mine)["mean"]
        cut = " (cut from 3,000)" if b["train_episodes"] < DEFAULT_EPISODES else ""
        lines.append(f"| `{folder}` | {where['part']} | {b['train_episodes']:,}{cut} | {b['eval_every']} "
                     f"| {b['periodic_eval_episodes']:,} | {b['eval_episodes']:,} | {frames:,.0f} | {wall:.0f} |")
    return lines


def _table(preset: dict, found) -> tuple[list[str], list[dict]]:
    table, lines, cells = preset["table"], [], []
    for pair, row in table["pairs"].items():
        lines += [f"### `{pair}` (sheep `{row['model']}`, dog `{row['dog_model']}`)", "",
                  f"Targets: the dog ≤ {table['dog_target']:g} points above the value, the sheep ≤ "
                  f"{row['sheep_target']:g} below it, on every seed. Mean over seeds (smallest – largest seed). "
                  "\"The last graded dog\" is the exploitability of each run's dog at its last grading, the one "
                  "`selfplay.dog_selection=last` would end with.", "",
                  "| η | seeds | game value | dog: points above | the last graded dog | sheep: points below | NashConv "
                  "| dog target | sheep target |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for eta in table["speed_ratios"]:
            runs = runs_of(found, pair, eta)
            if not runs:
                lines.append(f"| {eta:g} | — | — | — | — | — | — | not run | not run |")
                continue
            c = cell(runs, table["dog_target"], row["sheep_target"])
            cells.append({"pair": pair, "speed_ratio": eta, **c})
            lines.append(f"| {eta:g} | {len(runs)} | {100 * c['value']:.2f}% | {points(c['dog'])} | {points(c['dog_last'])} "
                         f"| {points(c['sheep'])} "
                         f"| {points(c['nash_conv'])} | {verdict(c['dog_misses'], len(runs))} "
                         f"| {verdict(c['sheep_misses'], len(runs))} |")
        lines += ["", f"![{pair}](curves_{pair}.png)", ""]
    return lines, cells


def scheme_sentence(lines: dict, threshold: float, frames_of: dict) -> str:
    """Which scheme's mean NashConv first fell to ``threshold`` points, and each one's final numbers."""
    reached = {}
    for scheme, curves in lines.items():
        mean = selfplay_figures.mean_curve(curves)
        hit = next((p[0] for p in mean if p[1] + p[2] <= threshold), None)
        if hit is not None:
            reached[scheme] = hit
    finals = {s: frames_of[s] for s in lines}
    tail = "; ".join(f"{s}: NashConv {f['nash']:+.2f} (dog {f['dog']:+.2f}, sheep {f['sheep']:+.2f})"
                     for s, f in finals.items())
    if reached:
        best = min(reached, key=reached.get)
        others = ", ".join(f"{s} at {reached[s]:,.0f}" for s in reached if s != best)
        never = [s for s in lines if s not in reached]
        return (f"**{best} converged fastest**: its mean NashConv over seeds first fell to ≤ {threshold:g} points "
                f"at {reached[best]:,.0f} training frames" + (f" ({others})" if others else "")
                + (f"; {', '.join(never)} never did within the budget" if never else "")
                + f". At the end (the final grade, mean over seeds): {tail}.")
    best = min(finals, key=lambda s: finals[s]["nash"])
    return (f"**No scheme converged** to a mean NashConv ≤ {threshold:g} points within the budget; the lowest at the "
            f"end was {best}'s. At the end (the final grade, mean over seeds): {tail}.")


def _schemes(preset: dict, found, out: Path) -> list[str]:
    s, pair = preset["schemes"], preset["schemes"]["pair"]
    targets = (preset["table"]["dog_target"], preset["table"]["pairs"][pair]["sheep_target"])
    lines, finals = {}, {}
    for scheme in s["schemes"]:
        runs = [r for r in runs_of(found, selfplay_preset.scheme_folder(preset, scheme), s["speed_ratio"])
                if r.seed in s["seeds"]]
        if runs:
            lines[scheme] = [r.curve for r in runs]
            e = [r.exploitability for r in runs]
            finals[scheme] = {k: sum(x[key] for x in e) / len(e) for k, key in
                              (("nash", "nash_conv"), ("dog", "dog"), ("sheep", "sheep"))}
    if not lines:
        return ["No scheme's runs finished."]
    selfplay_figures.schemes(lines, targets, f"the schemes at η = {s['speed_ratio']:g}, `{pair}`: mean over seeds "
                             "(thin: each seed; shaded: their range); the last point is the final grade",
                             out / "schemes.png")
    rows = ["| scheme | overrides | seeds | dog: points above | sheep: points below | NashConv |", "|---|---|---|---|---|---|"]
    for scheme, runs_curves in lines.items():
        runs = runs_of(found, selfplay_preset.scheme_folder(preset, scheme), s["speed_ratio"])
        c = cell([r for r in runs if r.seed in s["seeds"]], *targets)
        rows.append(f"| {scheme} | `{' '.join(s['schemes'][scheme])}` | {len(runs_curves)} | {points(c['dog'])} "
                    f"| {points(c['sheep'])} | {points(c['nash_conv'])} |")
    return ["![schemes](schemes.png)", "", scheme_sentence(lines, sum(targets), finals), "", *rows]


def _crossplay(preset: dict, found, runs: Path, out: Path) -> list[str]:
    c, lines = preset["crossplay"], []
    for pair in preset["table"]["pairs"]:
        for eta in c["speed_ratios"]:
            mine = runs_of(found, pair, eta)
            if len(mine) < 2:
                continue
            folders = [str(runs / r.results_dir) for r in mine]
            result = cross_play(folders, c["episodes"], c["seed"])
            result["run_dirs"] = [r.results_dir for r in mine]  # relative to the runs folder: no machine path
            where = out / "crossplay" / f"{pair}_eta{eta:g}"
            write_cross_play(result, str(where))
            rates = result["escape_rate"]
            diag = [rates[i][i] for i in range(len(rates))]
            off = [rates[i][j] for i in range(len(rates)) for j in range(len(rates)) if i != j]
            lines += [f"**`{pair}`, η = {eta:g}** (game value {100 * result['game_value']:.2f}%; rows: dogs, columns: "
                      f"sheep; {c['episodes']:,} same starts): the diagonal {100 * min(diag):.2f}–{100 * max(diag):.2f}%, "
                      f"off it {100 * min(off):.2f}–{100 * max(off):.2f}%. "
                      f"[`crossplay/{where.name}/crossplay.png`](crossplay/{where.name}/crossplay.png)", "",
                      "| dog \\ sheep | " + " | ".join(f"seed {r.seed}" for r in mine) + " |",
                      "|---|" + "---|" * len(mine)]
            lines += [f"| seed {r.seed} | " + " | ".join(f"{100 * x:.2f}%" for x in row) + " |" for r, row in zip(mine, rates)]
            lines.append("")
    return lines or ["No cross-play: fewer than two finished seeds at its speed ratios."]


def _fixed(preset: dict, found) -> tuple[list[str], list[str]]:
    f = preset["fixed_deflection"]
    runs = runs_of(found, selfplay_preset.fixed_folder(preset), f["speed_ratio"])
    if not runs:
        return ["Not run."], []
    first = runs[0].results
    eq11, value = first["reference_dog"]["best_response"], first["game_value"]
    lines = [f"Sheep `{f['model']}` (the fixed ±π/4 set), dog `{f['dog_model']}`, η = {f['speed_ratio']:g}, both learning "
             f"from scratch. The learned dog's exact best response (the DP's oracle against it, an escape probability "
             f"over the spawn) against the target ≤ {100 * f['target']:.1f}% and eq. 11's {100 * eq11['escape_probability']:.2f}% "
             f"(its own exact best response, same spawn `{first['params']['sheep_spawn']}`); the game's value, the "
             f"min-max dog's, is {100 * value:.2f}%. *On the graded starts*: the same best-response sheep played "
             f"against each dog on the final grade's {first['config']['budget']['eval_episodes']:,} starts "
             f"(eq. 11: {100 * eq11['same_starts']:.2f}%).", "",
             "| seed | best response escapes (DP) | on the graded starts | share of eq. 11's excess recovered | target |",
             "|---|---|---|---|---|"]
    misses = []
    excess = eq11["escape_probability"] - value
    for r in runs:
        best = r.results["dog"]["best_response"]
        recovered = eq11["escape_probability"] - best["escape_probability"]
        share = ("—" if excess < 1e-3 else  # eq. 11 concedes nothing above the value here: nothing to recover
                 f"none ({100 * -recovered:.2f} points above eq. 11's)" if recovered <= 0 else
                 f"{100 * recovered / excess:.0f}%")
        ok = best["escape_probability"] <= f["target"]
        lines.append(f"| {r.seed} | {100 * best['escape_probability']:.2f}% | {100 * best['same_starts']:.2f}% "
                     f"| {share} | {'holds' if ok else '**missed**'} |")
        if not ok:
            misses.append(r)
    why = []
    if misses:
        episodes = misses[0].results["train_episodes"]
        falling = [r.seed for r in misses if still_falling(r, 1)]
        why.append(f"The fixed-deflection dog misses ≤ {100 * f['target']:.1f}% on seed(s) "
                   f"{', '.join(str(r.seed) for r in misses)}: its best response escapes "
                   + ", ".join(f"{100 * r.results['dog']['best_response']['escape_probability']:.2f}%" for r in misses)
                   + f" against eq. 11's {100 * eq11['escape_probability']:.2f}%. Its budget is {episodes:,} episodes"
                   + (f" (cut from {DEFAULT_EPISODES:,})" if episodes < DEFAULT_EPISODES else "")
                   + (f"; its curve was still falling at the end on seed(s) {', '.join(map(str, falling))}" if falling else
                      "; its curve had stopped falling")
                   + ". Beating eq. 11 here needs the dog to run slower or the other way round when the sheep is "
                   "nearly opposite (docs/game_value.md), which a dog that learns only from captures must find from "
                   f"few such states. Its curve: `curves_{selfplay_preset.fixed_folder(preset)}.png`.")
    return lines, why


def _why(preset: dict, cells: list[dict], found) -> list[str]:
    """Each missed table target, said plainly from the runs' own numbers."""
    out = []
    for c in cells:
        sheep_target = preset["table"]["pairs"][c["pair"]]["sheep_target"]
        runs = runs_of(found, c["pair"], c["speed_ratio"])
        for side, misses, target, j in (("dog", c["dog_misses"], preset["table"]["dog_target"], 1),
                                        ("sheep", c["sheep_misses"], sheep_target, 2)):
            if not misses:
                continue
            missed = [r for r in runs if r.seed in misses]
            values = ", ".join(f"seed {r.seed} {r.exploitability[side]:+.2f}" for r in missed)
            falling = [r.seed for r in missed if still_falling(r, j)]
            reasons = []
            if side == "dog":
                best = [r.results["dog"]["best_response"]["escape_probability"] for r in missed]
                reasons.append(f"its exact best response escapes {', '.join(f'{100 * b:.1f}%' for b in best)} against the "
                               f"value's {100 * c['value']:.1f}%" + ("; where it is above 95%, the dog has not learned to "
                                                                     "catch" if max(best) >= 0.95 else ""))
            reasons.append(f"its budget is {c['episodes'][0]:,} episodes"
                       + (f", cut from self-play's {DEFAULT_EPISODES:,} to fit 30 minutes" if c["episodes"][0] <
                          DEFAULT_EPISODES else ""))
            reasons.append(f"its curve was still falling at its last point on seed(s) {', '.join(map(str, falling))}"
                           if falling else "its curve was flat or rising at its end")
            if side == "sheep" and c["sheep_within_interval"]:
                reasons.append(f"on seed(s) {', '.join(map(str, c['sheep_within_interval']))} the target lies within the "
                               f"95% interval of its worst case on {c['grade_episodes'][0]:,} starts: a miss by sampling "
                               "error as much as by play")
            out.append(f"`{c['pair']}` at η = {c['speed_ratio']:g}, the {side} (target ≤ {target:g} points): {values} — "
                       + "; ".join(reasons) + f". Its curve: `curves_{c['pair']}.png`.")
    return out


def _curves(preset: dict, found, out: Path) -> None:
    targets = preset["table"]["dog_target"]
    for folder in selfplay_preset.folders(preset):
        mine = [r for r in found if r.folder == folder]
        if mine:
            etas = sorted({r.speed_ratio for r in mine})
            sheep_target = preset["table"]["pairs"].get(folder, {}).get("sheep_target", 2.0)
            selfplay_figures.exploitability_curves({eta: [r.curve for r in runs_of(found, folder, eta)] for eta in etas},
                                                   (targets, sheep_target), f"`{folder}`: both sides' exploitability "
                                                   "(solid: the dog, dashed: the sheep; grey: the targets)",
                                                   out / f"curves_{folder}.png")


def _selection_lines(found) -> list[str]:
    """One sentence on which graded iterate each side's runs end with (``selfplay.*_selection``)."""
    if not found:
        return []
    parts = []
    for side in ("sheep", "dog"):
        rules = collections.Counter(r.results[side].get("selection", "last") for r in found)
        chosen = [r.results[side].get("selected") for r in found]
        earlier = sum(1 for r, c in zip(found, chosen) if c and c["episodes"] < r.results["train_episodes"])
        said = ", ".join(f"`{rule}` in {n}" for rule, n in sorted(rules.items()))
        parts.append(f"the {side}: {said} (an earlier graded iterate than the last in {earlier})")
    return ["Which policy a run ends with (`selfplay.sheep_selection`, `selfplay.dog_selection`; "
            "`least_exploitable`: the graded sheep that kept most against its strongest dog on the validation starts, "
            "the graded dog whose exact best response escaped least): " + "; ".join(parts) + ".", ""]


def _timing(runs: Path) -> str:
    path = runs / TIMINGS
    if not path.is_file():
        return "No timing recorded."
    trained = [t for t in json.loads(path.read_text()) if t.get("sweeps")]
    if not trained:
        return "No training recorded (`runs/<preset>/timings.json`)."
    t = trained[-1]
    report = f", then wrote the report in {t['report_wall_seconds']:.0f} s" if "report_wall_seconds" in t else ""
    return (f"The last invocation that trained (started {t['started']}, n_jobs={t['n_jobs']}) trained for "
            f"{t['train_wall_seconds']:.0f} s wall{report} (`timings.json` of the runs folder).")


def build(preset: dict, runs, out) -> Path:
    """Read, tabulate, plot, ship and write ``<out>/report.md``; returns its path."""
    start = time.perf_counter()
    runs, out = Path(runs), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    found, missing = read_runs(runs, selfplay_preset.planned_runs(preset))
    table_lines, cells = _table(preset, found)
    write_json(out / "table.json", cells)
    _curves(preset, found, out)
    fixed_lines, fixed_why = _fixed(preset, found)
    misses = _why(preset, cells, found) + fixed_why
    shipped = ship.ship_selfplay(runs, out, seeds=(min(preset["table"]["seeds"]),)) if preset["ship_checkpoints"] \
        else []
    lines = [f"# Self-play to the game's value, `{preset['name']}` preset", "",
             f"Written by `python train/reproduce.py {preset['name']}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}). "
             f"{len(found)} finished runs. Every run's final grade plays its greedy sheep and dog on the same "
             f"{', '.join(f'{n:,}' for n in sorted({r.results['config']['budget']['eval_episodes'] for r in found}))} "
             "starts: the dog's exploitability is what its exact best response (the DP's, over the spawn) escapes "
             "above the game's value; the sheep's is the value minus what it escapes against the stronger of its own "
             "DP best-response dog and the min-max dog on those starts; NashConv is their sum (escape points; "
             "docs/selfplay.md).", "", *_selection_lines(found), _timing(runs), ""]
    if missing:
        lines += [f"**Missing runs** ({len(missing)} planned, not finished): "
                  + ", ".join(f"{f} η={e:g} seed {s}" for f, e, s in missing) + ".", ""]
    lines += ["## Budgets", "", *_budget_lines(preset, found), "",
              "## The table per pair and η", "", *table_lines,
              f"## The schemes at η = {preset['schemes']['speed_ratio']:g}", "", *_schemes(preset, found, out), "",
              "## Cross-play", "", "Every seed's final dog against every seed's final sheep on the same starts. Where "
              "the seeds found the same equilibrium, every cell is near the game's value.", "",
              *_crossplay(preset, found, runs, out),
              f"## The fixed-deflection dog at η = {preset['fixed_deflection']['speed_ratio']:g}", "", *fixed_lines, "",
              "## Where a target is missed, and why", ""]
    lines += [f"- {m}" for m in misses] or ["- Nowhere: every target holds on every seed."]
    lines += ["", "## Files", "", f"- `runs.csv`: every run; `table.json`: every pair × η; `curves_*.png`, `schemes.png`, "
              f"`crossplay/`. Report written in {time.perf_counter() - start:.0f} s."]
    return collect.write_report(out, lines, shipped, "`dogsheep evaluate --dog checkpoint:PATH`, "
                                "`--sheep checkpoint:PATH`")
