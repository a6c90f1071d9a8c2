"""The paper's claims (§6 and §7) held against the reproduction's numbers.

Each check takes the numbers the report computed and returns a verdict, its
evidence, the metric it is judged on, and, from the oracles' ceilings, the
reason a claim can or cannot hold in this game. A verdict is one of:

* **holds** / **does not hold**: decided by every seed. "A beats B" holds when
  the worst seed of A is above the best seed of B, and does not hold when the
  best seed of A is below the worst of B, each with at least
  :data:`MIN_SEEDS` seeds. A claim that the oracle itself cannot meet does not
  hold whatever the seeds (the ceiling is the DP's, up to its resolution).
* **not resolved**: the seeds' ranges overlap, or there are fewer than
  :data:`MIN_SEEDS` seeds.

The paper gives no intervals; no Student-t interval is drawn from a few seeds.
"""

from __future__ import annotations

MIN_SEEDS = 5  # seeds a verdict needs
ABOUT_50 = 40.0  # "a large margin of about 50%": read as an improvement of at least 40 (points or per cent)
TIMED_OUT = 0.05  # a share of time-outs worth naming as a reason: the oracle and the baselines have none
HOLDS, FAILS, UNRESOLVED = "holds", "does not hold", "not resolved"


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def _seeds(s: dict) -> str:
    return f"{_pct(s['mean'])} (seeds {_pct(s['low'])}–{_pct(s['high'])}, n = {s['n']})" if s["n"] > 1 else _pct(s["mean"])


def compare(a: dict, b: dict) -> str:
    """``a`` against ``b`` (summaries over seeds: ``low``, ``high``, ``n``): ``"above"``,
    ``"below"`` (every seed of one beyond every seed of the other, with
    :data:`MIN_SEEDS` each) or :data:`UNRESOLVED`."""
    if min(a["n"], b["n"]) < MIN_SEEDS:
        return UNRESOLVED
    if a["low"] > b["high"]:
        return "above"
    if a["high"] < b["low"]:
        return "below"
    return UNRESOLVED


def _few_seeds(*summaries) -> str:
    n = min(s["n"] for s in summaries)
    return f" With {n} seed(s) no verdict is drawn (one needs {MIN_SEEDS})." if n < MIN_SEEDS else ""


def improvement_over_baselines(models: dict, baselines: dict, ceiling: float) -> dict:
    """§6: "Compared to the two baseline models, all DRL methods improve the
    escape rate by a large margin of about 50%." ``models``: label -> escape
    summary over seeds; ``baselines``: straight and random escape rates on the
    same starts; ``ceiling``: the best oracle's escape rate on them."""
    lines, per_baseline = [], {}
    for name, rate in baselines.items():
        gains = {"points": lambda v: 100 * (v - rate), "per cent": lambda v: 100 * (v / rate - 1)}
        units = {}
        for unit, gain in gains.items():
            if gain(ceiling) < ABOUT_50:
                units[unit] = FAILS  # not even the best possible sheep gains that much
            elif all(s["n"] >= MIN_SEEDS and gain(s["low"]) >= ABOUT_50 for s in models.values()):
                units[unit] = HOLDS
            elif any(s["n"] >= MIN_SEEDS and gain(s["high"]) < ABOUT_50 for s in models.values()):
                units[unit] = FAILS
            else:
                units[unit] = UNRESOLVED
        per_baseline[name] = units
    for label, s in models.items():
        parts = [f"{100 * (s['mean'] - r):+.1f} points ({100 * (s['mean'] / r - 1):+.0f}%) over {n}" for n, r in baselines.items()]
        lines.append(f"{label} {_seeds(s)}: " + ", ".join(parts))
    # Over one baseline the claim holds in either unit; it must hold over both baselines.
    over = {n: HOLDS if HOLDS in units.values() else FAILS if set(units.values()) == {FAILS} else UNRESOLVED
            for n, units in per_baseline.items()}
    verdict = FAILS if FAILS in over.values() else HOLDS if set(over.values()) == {HOLDS} else UNRESOLVED
    lines.append("; ".join(f"over the {n} sheep: {over[n]} (" + ", ".join(f"in {u}: {v}" for u, v in units.items()) + ")"
                           for n, units in per_baseline.items()))
    why = (f"The best possible sheep (the oracle, {_pct(ceiling)} on the same starts) is "
           + ", ".join(f"{100 * (ceiling - r):.1f} points ({100 * (ceiling / r - 1):.0f}%) above the {n} sheep"
                       for n, r in baselines.items()) + ".")
    for unit in ("points", "per cent"):
        capped = [n for n, units in per_baseline.items() if units[unit] == FAILS and
                  (100 * (ceiling - baselines[n]) if unit == "points" else 100 * (ceiling / baselines[n] - 1)) < ABOUT_50]
        if capped:
            why += f" No sheep can gain {ABOUT_50:.0f} {unit} over the {' or '.join(capped)} sheep in this game."
    why += _few_seeds(*models.values())
    return {"claim": "The DRL sheep improve the escape rate by about 50% over the two baselines at η = 2.",
            "metric": "escape rate", "verdict": verdict, "evidence": lines, "why": why}


def dqn_versus_ddpg(dqn: dict, ddpg: dict, dqn_ceiling: float, ddpg_ceiling: float) -> dict:
    """§6–7: "the refined DQN model outperforms the DDPG model by a small margin"."""
    place = compare(dqn, ddpg)
    verdict = HOLDS if place == "above" else FAILS if place == "below" else UNRESOLVED
    if dqn_ceiling < ddpg["low"] and ddpg["n"] >= MIN_SEEDS:
        verdict = FAILS  # every DDPG seed is above what any attenuated sheep can reach
    why = (f"DQN acts in the attenuated two-action set (eq. 19), whose oracle escapes {_pct(dqn_ceiling)} on the same "
           f"starts; DDPG's continuous deflections allow {_pct(ddpg_ceiling)}. A DQN sheep can beat a DDPG sheep only if "
           "the DDPG sheep stays more than that gap below its own ceiling." + _few_seeds(dqn, ddpg))
    return {"claim": "The refined DQN does at least as well as DDPG.", "metric": "escape rate", "verdict": verdict,
            "evidence": [f"DQN {_seeds(dqn)} against DDPG {_seeds(ddpg)}: {place}"], "why": why}


def refined_beat_ablations(refined: dict, ablations: dict, ceilings: dict, fixed_angles: dict | None = None) -> dict:
    """§6: the refined DQN beats DQN-T and DQN-A, DDPG beats DDPG-T, and "the DDPG
    and DQN models both outperform" the others. ``refined``: DQN, DDPG summaries;
    ``ablations``: DQN-T, DQN-A, DDPG-T summaries; ``ceilings``: label -> oracle rate."""
    lines, places = [], []
    for r_label, r in refined.items():
        for a_label, a in ablations.items():
            place = compare(r, a)
            places.append(place)
            lines.append(f"{r_label} {_seeds(r)} against {a_label} {_seeds(a)}: {place}")
    verdict = HOLDS if all(p == "above" for p in places) else FAILS if "below" in places else UNRESOLVED
    why = ("The time-out reward (eq. 20) changes only the per-step reward, not which states are escapable, so it "
           "can change how fast a sheep learns but not its ceiling; the fixed π/4 turns of DQN-A have a ceiling of "
           f"{_pct(ceilings.get('DQN-A', float('nan')))} against {_pct(ceilings.get('DQN', float('nan')))} for the "
           "attenuated set, so the attenuation can add at most that gap."
           + _few_seeds(*refined.values(), *ablations.values()))
    return {"claim": "DQN and DDPG both beat DQN-T, DDPG-T and DQN-A.", "metric": "escape rate", "verdict": verdict,
            "evidence": lines, "why": why}


def attenuation_versus_timeout(dqn: dict, dqn_t: dict, dqn_a: dict, fixed_angles: dict) -> dict:
    """§6: "Compared to the time-out reward strategy, the attenuation mechanism of
    the deflection angle causes greater enhancement" (DQN − DQN-A > DQN − DQN-T).
    ``fixed_angles``: label -> the oracle's escape probability of that action
    set (the attenuated one and each fixed angle), at the same η."""
    from_attenuation = {"low": dqn["low"] - dqn_a["high"], "high": dqn["high"] - dqn_a["low"], "n": min(dqn["n"], dqn_a["n"])}
    from_timeout = {"low": dqn["low"] - dqn_t["high"], "high": dqn["high"] - dqn_t["low"], "n": min(dqn["n"], dqn_t["n"])}
    place = compare(from_attenuation, from_timeout)
    verdict = HOLDS if place == "above" else FAILS if place == "below" else UNRESOLVED
    attenuated = fixed_angles["attenuated"]
    fixed = {k: v for k, v in fixed_angles.items() if k != "attenuated"}
    best = max(fixed, key=fixed.get)
    why = (f"Ceilings (the oracle's escape probability): attenuated {_pct(attenuated)}; "
           + ", ".join(f"{k} {_pct(v)}" for k, v in fixed.items())
           + f". The paper does not give DQN-A's angle; against the best fixed angle ({best}) the attenuation can add at "
           f"most {100 * (attenuated - fixed[best]):+.1f} points, against π/4 "
           f"{100 * (attenuated - fixed_angles.get('fixed π/4', float('nan'))):+.1f}." + _few_seeds(dqn, dqn_t, dqn_a))
    return {"claim": "The attenuation mechanism helps DQN more than the time-out reward does.", "metric": "escape rate",
            "verdict": verdict,
            "evidence": [f"DQN − DQN-A = {100 * (dqn['mean'] - dqn_a['mean']):+.1f} points (seeds "
                         f"{100 * from_attenuation['low']:+.1f} to {100 * from_attenuation['high']:+.1f}), DQN − DQN-T = "
                         f"{100 * (dqn['mean'] - dqn_t['mean']):+.1f} points (seeds {100 * from_timeout['low']:+.1f} to "
                         f"{100 * from_timeout['high']:+.1f})"],
            "why": why}


def improvement_grows(speed_ratios, series: dict, ceilings: dict, timeouts: dict | None = None,
                      gammas: dict | None = None) -> dict:
    """§6: "As the speed ratio increases ... the average improvement of escape
    probability increases." ``series``: label -> per ratio a summary over
    seeds of the improvement over the straight sheep (``None`` where missing);
    ``ceilings``: label -> the oracle's improvement per ratio; ``timeouts``:
    label -> the share of the model's episodes that timed out; ``gammas``:
    label -> the discounts its runs trained with (read from their configs)."""
    lines, steps = [], []
    for label, points in series.items():
        have = [(eta, p) for eta, p in zip(speed_ratios, points) if p is not None]
        text = ", ".join(f"η={eta:g}: {100 * p['mean']:+.1f}" for eta, p in have)
        if len(have) < 2:
            lines.append(f"{label}: {text} (one speed ratio only: not counted)")
            continue
        own = [compare(b, a) for (_, a), (_, b) in zip(have, have[1:])]
        steps += own
        lines.append(f"{label}: {text}; step by step: " + ", ".join(own))
    verdict = HOLDS if steps and all(s == "above" for s in steps) else FAILS if "below" in steps else UNRESOLVED
    peaks = {label: speed_ratios[max(range(len(c)), key=lambda i: c[i])] for label, c in ceilings.items()}
    ceiling_text = "; ".join(f"{label}'s oracle: " + ", ".join(f"{100 * v:+.1f}" for v in c) + f" (largest at η = {peaks[label]:g})"
                             for label, c in ceilings.items())
    why = ("The ceiling itself (the oracle's improvement over the straight sheep, same starts) is " + ceiling_text
           + ". Where it falls, no learned sheep's improvement can keep growing.")
    waiting = {label: [(eta, share) for eta, share in zip(speed_ratios, shares) if share is not None and share >= TIMED_OUT]
               for label, shares in (timeouts or {}).items()}
    waiting = {label: points for label, points in waiting.items() if points}
    if waiting:
        text = "; ".join(f"{label} at " + ", ".join(f"η={eta:g}: {100 * share:.0f}%" for eta, share in points)
                         for label, points in waiting.items())
        discounts = "; ".join(f"{label} trained with γ = {', '.join(f'{g:g}' for g in sorted((gammas or {}).get(label, [])))}"
                              for label in waiting if (gammas or {}).get(label))
        why += (" Below its ceiling a sheep can also lose by waiting: share of episodes ended by the time-out, "
                f"{text}. Such a sheep stays inside rather than risk capture"
                + (f" ({discounts}; with a discount, the time-out reward of eq. 20 can make waiting cheaper than a "
                   "capture, docs/reproduce.md)" if discounts else "") + ".")
    n = min((p["n"] for pts in series.values() for p in pts if p is not None), default=0)
    if n < MIN_SEEDS:
        why += f" With {n} seed(s) per point no step is resolved (one needs {MIN_SEEDS})."
    return {"claim": "The improvement over the straight sheep grows with the speed ratio η.", "metric": "escape rate",
            "verdict": verdict, "evidence": lines, "why": why}


# -- the algorithm table (issue #28) -------------------------------------------------------------
def reaches(s: dict, level: float) -> str:
    """"Every seed reaches ``level``" for a summary over seeds ``s`` (``low``, ``n``):
    :data:`HOLDS` when its worst seed is at or above it, :data:`FAILS` when its worst seed
    is below it, each with at least :data:`MIN_SEEDS` seeds; else :data:`UNRESOLVED`."""
    if s["n"] < MIN_SEEDS:
        return UNRESOLVED
    return HOLDS if s["low"] >= level else FAILS


def best_of(summaries: dict) -> tuple[str, str, list[str]]:
    """Which of ``summaries`` (name -> summary over seeds) is the best, by its mean, and
    whether it is so by every seed: :data:`HOLDS` when its worst seed is above every
    other's best (:func:`compare`: each with :data:`MIN_SEEDS` seeds), else
    :data:`UNRESOLVED`; with the names it is not resolved from. (Being the best by the
    mean, it is never below all the others: "does not hold" does not arise.)"""
    best = max(summaries, key=lambda k: summaries[k]["mean"])
    ties = [k for k, s in summaries.items() if k != best and compare(summaries[best], s) != "above"]
    return best, (HOLDS if not ties else UNRESOLVED), ties
