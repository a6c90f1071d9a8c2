"""A preset's pinned populations: which runs train together, written down, not left to the cost model.

A run's exact trajectory depends on the members of its population: they share its
random draws (``docs/population.md``). :func:`.sweep.packs` groups a preset's runs by
an estimate of their cost, whose constants change as the learners do, and a change
regroups the runs and gives each a new draw. A preset whose results ship therefore
pins its populations: ``populations``, a list of populations, each a list of *games*
``model@speed_ratio`` (every seed of that model at that speed ratio; in a self-play preset
``folder@speed_ratio``, the run folder of a pair, a scheme or the fixed-deflection runs), so
that its command gives the shipped numbers whatever the cost model says
(``configs/reproduce/paper.yaml`` pins the populations ``results/paper`` was trained in,
``configs/reproduce/selfplay.yaml`` those of ``results/selfplay``).

* The games of one pinned population must be able to share one: one algorithm, action
  set and learner config (the plan's populations, :func:`.sweep.planned_populations`).
* A game the preset does not train (a reduced preset: other speed ratios) is passed over.
* The games the list leaves out train as the plan groups them, one population each.
* A pinned population is never split. The populations go, costliest first, to the
  process whose estimated time is least (:func:`spread`).

A run's place in its population (its slot, which decides its share of the draws) is
its place in the plan's launch order, as with the cost model's packing.
"""

from __future__ import annotations

import re
from dataclasses import replace

from .preset import refuse

EXAMPLES = "(e.g. dqn@2.0; in a self-play preset 'folder@speed_ratio', e.g. dqn-vs-dqn_dog@2.0)"
GAME = re.compile(r"(?P<model>[A-Za-z0-9_-]+)@(?P<ratio>[0-9]+(\.[0-9]+)?)")


def check(value) -> list[list[tuple[str, float]]]:
    """The ``populations`` of a preset, as lists of ``(model, speed ratio)``; bad input is a
    :class:`~dogsheep_marl.errors.ConfigError` naming the entry and what is allowed."""
    if not isinstance(value, list) or not value:
        refuse("populations", value, "must be a non-empty list of populations, each a list of games 'model@speed_ratio'"
               f" {EXAMPLES}")
    groups, seen = [], {}
    for i, group in enumerate(value):
        if not isinstance(group, list) or not group:
            refuse(f"populations[{i}]", group, f"must be a non-empty list of games 'model@speed_ratio' {EXAMPLES}")
        games = []
        for text in group:
            match = GAME.fullmatch(text) if isinstance(text, str) else None
            if match is None:
                refuse(f"populations[{i}]", text, f"must be a game 'model@speed_ratio' {EXAMPLES}")
            game = (match["model"], float(match["ratio"]))
            if game in seen:
                refuse(f"populations[{i}]", text, f"is in populations[{seen[game]}] too: a game trains in one population")
            seen[game] = i
            games.append(game)
        groups.append(games)
    return groups


def pinned_populations(preset: dict, plans: list) -> list:
    """The populations a preset with ``populations`` trains (module docstring): the pinned
    ones, then the games left out, as :class:`.sweep.PopulationPlan`\\ s."""
    owner = {(model, eta): plan for plan in plans for model, eta, _ in plan.runs}
    out: list = []
    covered: set = set()
    for i, games in enumerate(check(preset["populations"])):
        present = [g for g in games if g in owner]
        mixed = sorted({owner[g].name for g in present})
        if len(mixed) > 1:
            refuse(f"populations[{i}]", [f"{m}@{eta:g}" for m, eta in games],
                    f"mixes games of the populations {mixed}: a population shares one algorithm, action set and "
                    "learner config")
        if present:
            plan = owner[present[0]]
            out.append(replace(plan, runs=[run for run in plan.runs if run[:2] in set(present)]))
            covered.update(present)
    for plan in plans:  # the games left out: as the plan groups them
        left = [run for run in plan.runs if run[:2] not in covered]
        if left:
            out.append(replace(plan, runs=left))
    return _named(out)


def _named(plans: list) -> list:
    """Each population's name: its plan's, with ``.k`` where the plan is in several; in the
    cost model a population pays the oracle's cold solves at all its speed ratios if an earlier
    population of its action set has not already got at least one of them (a row split in two
    pays each half's; one that shares only some speed ratios with earlier ones pays those again)."""
    count: dict = {}
    for plan in plans:
        count[plan.name] = count.get(plan.name, 0) + 1
    seen: dict = {}
    solved: set = set()  # (action set, speed ratio): solved by an earlier population
    out = []
    for plan in plans:
        k = seen[plan.name] = seen.get(plan.name, -1) + 1
        name = plan.name if count[plan.name] == 1 else f"{plan.name}.{k}"
        games = {(plan.action_set, eta) for _, eta, _ in plan.runs}
        first = plan.kind == "population" and not games <= solved
        if plan.kind == "population":
            solved |= games
        out.append(replace(plan, name=name, solves=first))
    return out


def spread(plans: list, n_jobs: int) -> list[list]:
    """Whole populations over at most ``n_jobs`` processes: costliest first, each to the
    process with the least estimated time; each process keeps the plan's order."""
    jobs: list[list] = [[] for _ in range(max(1, min(n_jobs, len(plans))))]
    seconds = [0.0] * len(jobs)
    for i in sorted(range(len(plans)), key=lambda i: -plans[i].cost):
        j = min(range(len(jobs)), key=lambda j: (seconds[j], j))
        jobs[j].append(i)
        seconds[j] += plans[i].cost
    return [[plans[i] for i in sorted(job)] for job in jobs if job]
