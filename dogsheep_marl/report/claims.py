"""The paper's claims (§6 and §7) held against the reproduction's numbers.

Each check takes the numbers the report computed and returns a verdict with
its evidence and, from the oracles' ceilings, the reason a claim can or cannot
hold in this game. The paper gives no intervals, so "beats" is read as a
higher mean over seeds, and "clearly" when the two 95% intervals over seeds
do not overlap.
"""

from __future__ import annotations

import math

ABOUT_50 = 40.0  # "a large margin of about 50%": read as an improvement of at least 40 (points or per cent)


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def _comparison(a: dict, b: dict) -> str:
    """How summary ``a`` stands against ``b``: above/below, clearly or not."""
    if a["mean"] >= b["mean"]:
        clear = a["n"] > 1 and b["n"] > 1 and a["low"] > b["high"]
        return "clearly above" if clear else "above (intervals overlap)" if a["n"] > 1 and b["n"] > 1 else "above"
    clear = a["n"] > 1 and b["n"] > 1 and a["high"] < b["low"]
    return "clearly below" if clear else "below (intervals overlap)" if a["n"] > 1 and b["n"] > 1 else "below"


def improvement_over_baselines(models: dict, baselines: dict, ceiling: float) -> dict:
    """§6: "Compared to the two baseline models, all DRL methods improve the
    escape rate by a large margin of about 50%." ``models``: label -> escape
    summary; ``baselines``: straight and random escape rates; ``ceiling``: the
    best oracle's escape rate."""
    lines = []
    met = {name: {"points": True, "per cent": True} for name in baselines}  # every model's gain >= ABOUT_50
    for label, s in models.items():
        parts = []
        for name, rate in baselines.items():
            points, relative = 100 * (s["mean"] - rate), 100 * (s["mean"] / rate - 1)
            met[name]["points"] &= points >= ABOUT_50
            met[name]["per cent"] &= relative >= ABOUT_50
            parts.append(f"{points:+.1f} points ({relative:+.0f}%) over {name}")
        lines.append(f"{label} {_pct(s['mean'])}: " + ", ".join(parts))
    held = {name: [unit for unit, ok in m.items() if ok] for name, m in met.items()}
    if all(held.values()):
        verdict = "holds"
    elif any(held.values()):
        verdict = "holds only " + ", ".join(f"over the {name} sheep (in {' and '.join(units)})"
                                            for name, units in held.items() if units)
    else:
        verdict = "does not hold"
    best_points = {name: 100 * (ceiling - rate) for name, rate in baselines.items()}
    why = (f"The best possible sheep (the oracle, {_pct(ceiling)}) is "
           + ", ".join(f"{p:.1f} points ({100 * (ceiling / baselines[n] - 1):.0f}%) above the {n} sheep" for n, p in best_points.items())
           + f"; the straight sheep alone escapes {_pct(baselines['straight'])}.")
    for unit, gains in (("points", best_points),
                        ("per cent", {n: 100 * (ceiling / rate - 1) for n, rate in baselines.items()})):
        capped = [n for n, g in gains.items() if g < ABOUT_50]
        if capped:
            why += f" No sheep can gain {ABOUT_50:.0f} {unit} over the {' or '.join(capped)} sheep in this game."
    return {"claim": "The DRL sheep improve the escape rate by about 50% over the two baselines at η = 2.",
            "verdict": verdict, "evidence": lines, "why": why}


def dqn_versus_ddpg(dqn: dict, ddpg: dict, dqn_ceiling: float, ddpg_ceiling: float) -> dict:
    """§6–7: "the refined DQN model outperforms the DDPG model by a small margin"."""
    place = _comparison(dqn, ddpg)
    verdict = "holds" if place.startswith("above") or place.startswith("clearly above") else \
        "does not hold" if place == "clearly below" else "not resolved"
    why = (f"DQN acts in the attenuated two-action set (eq. 19), whose oracle escapes {_pct(dqn_ceiling)}; DDPG's "
           f"continuous deflections allow {_pct(ddpg_ceiling)}. A DQN sheep can beat a DDPG sheep only if the DDPG "
           "sheep stays more than that gap below its own ceiling.")
    return {"claim": "The refined DQN does at least as well as DDPG.", "verdict": verdict,
            "evidence": [f"DQN {_pct(dqn['mean'])} is {place} DDPG {_pct(ddpg['mean'])}"], "why": why}


def refined_beat_ablations(refined: dict, ablations: dict, ceilings: dict) -> dict:
    """§6: the refined DQN beats DQN-T and DQN-A, DDPG beats DDPG-T, and "the DDPG
    and DQN models both outperform" the others. ``refined``: DQN, DDPG summaries;
    ``ablations``: DQN-T, DQN-A, DDPG-T summaries; ``ceilings``: label -> oracle rate."""
    lines, all_above, all_clear = [], True, True
    for r_label, r in refined.items():
        for a_label, a in ablations.items():
            place = _comparison(r, a)
            all_above &= "above" in place
            all_clear &= place == "clearly above"
            lines.append(f"{r_label} {_pct(r['mean'])} is {place} {a_label} {_pct(a['mean'])}")
    verdict = "holds" if all_clear else "partly holds (not every difference is clear)" if all_above else "does not hold"
    why = ("The time-out reward (eq. 20) changes only the per-step reward, not which states are escapable, so it "
           "can change how fast a sheep learns but not its ceiling; the fixed π/4 turns of DQN-A have a ceiling of "
           f"{_pct(ceilings.get('DQN-A', math.nan))} against {_pct(ceilings.get('DQN', math.nan))} for the attenuated "
           "set, so the attenuation can add at most that gap.")
    return {"claim": "DQN and DDPG both beat DQN-T, DDPG-T and DQN-A.", "verdict": verdict, "evidence": lines, "why": why}


def attenuation_versus_timeout(dqn: dict, dqn_t: dict, dqn_a: dict) -> dict:
    """§6: "Compared to the time-out reward strategy, the attenuation mechanism of
    the deflection angle causes greater enhancement" (DQN − DQN-A > DQN − DQN-T)."""
    from_attenuation, from_timeout = dqn["mean"] - dqn_a["mean"], dqn["mean"] - dqn_t["mean"]
    verdict = "holds" if from_attenuation > from_timeout else "does not hold"
    return {"claim": "The attenuation mechanism helps DQN more than the time-out reward does.", "verdict": verdict,
            "evidence": [f"DQN − DQN-A = {100 * from_attenuation:+.1f} points, DQN − DQN-T = {100 * from_timeout:+.1f} points"],
            "why": "Both gains are differences of noisy means over few seeds; see the intervals in the table."}


TIMED_OUT = 0.05  # a share of time-outs worth naming as a reason: the oracle and the baselines have none


def improvement_grows(speed_ratios, series: dict, ceilings: dict, timeouts: dict | None = None) -> dict:
    """§6: "As the speed ratio increases ... the average improvement of escape
    probability increases." ``series``: label -> improvement per ratio (``None``
    where missing); ``ceilings``: label -> the oracle's improvement per ratio;
    ``timeouts``: label -> the share of the model's episodes that timed out."""
    lines, grows = [], True
    for label, values in series.items():
        have = [(eta, v) for eta, v in zip(speed_ratios, values) if v is not None]
        points = ", ".join(f"η={eta:g}: {100 * v:+.1f}" for eta, v in have)
        if len(have) < 2:
            lines.append(f"{label}: {points} (one speed ratio only: not counted)")
            continue
        monotone = all(b > a for (_, a), (_, b) in zip(have, have[1:]))
        grows &= monotone
        lines.append(f"{label}: {points}" + (" (grows at every step)" if monotone else " (does not grow at every step)"))
    peaks = {label: speed_ratios[max(range(len(c)), key=lambda i: c[i])] for label, c in ceilings.items()}
    ceiling_text = "; ".join(f"{label}'s oracle: " + ", ".join(f"{100 * v:+.1f}" for v in c) + f" (largest at η = {peaks[label]:g})"
                             for label, c in ceilings.items())
    verdict = "holds" if grows else "does not hold"
    why = ("The ceiling itself (the oracle's improvement over the straight sheep) is " + ceiling_text
           + ". Where it falls, no learned sheep's improvement can keep growing.")
    waiting = {label: [(eta, share) for eta, share in zip(speed_ratios, shares) if share is not None and share >= TIMED_OUT]
               for label, shares in (timeouts or {}).items()}
    waiting = "; ".join(f"{label} at " + ", ".join(f"η={eta:g}: {100 * share:.0f}%" for eta, share in points)
                        for label, points in waiting.items() if points)
    if waiting:
        why += (" Below its ceiling a sheep can also lose by waiting: share of episodes ended by the time-out, "
                f"{waiting}. Such a sheep stays inside rather than risk capture; under the discount γ = 0.95 "
                "the time-out reward of eq. 20 makes waiting cheaper than a capture (docs/reproduce.md).")
    return {"claim": "The improvement over the straight sheep grows with the speed ratio η.", "verdict": verdict,
            "evidence": lines, "why": why}
