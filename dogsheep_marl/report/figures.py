"""The report's figures as PNGs (Matplotlib, Agg backend): Table 2 / Fig. 6 as
bars, Fig. 7's trajectories, Fig. 8's improvement over the straight sheep with
the oracle's ceiling, Fig. 2 with the DP's escapable set
(:func:`dogsheep_marl.analysis.plots.plot_fig2`), and the algorithm table's
learning curves in fractions of the oracle (:func:`learning_curves`)."""

from __future__ import annotations

import math

import numpy as np

from .. import dogsheep_v0, evaluation, rules
from ..analysis.plots import plot_fig2
from ..atomic import atomic_path
from ..ops import NUMPY
from ..params import GameParams
from ..policies import ScriptedDog, StraightSheep
from ..rules import Outcome

SHEEP_COLOUR, DOG_COLOUR = "tab:blue", "tab:red"  # the paper's Fig. 7
KIND_COLOURS = {"model": "#4c72b0", "baseline": "#999999", "oracle": "#dd8452"}
SERIES_COLOURS = ("#4c72b0", "#55a868", "#c44e52", "#8172b2")
DOG_START = math.pi / 2  # trajectories are rotated so that the dog starts at the top

__all__ = ["fig2", "fig6", "fig7", "fig8", "figure7_starts", "learning_curves", "trajectory"]


def agg_pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path) -> str:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    agg_pyplot().close(fig)
    return str(path)


def fig6(entries: list[dict], title: str, path) -> str:
    """Table 2 / Fig. 6: escape rate and mean reward of every entry as bars with
    95% intervals. ``entries``: dicts with ``label``, ``kind`` (model, baseline
    or oracle), ``escape`` and ``reward`` (``mean, low, high``) and
    ``paper_escape`` (the 500-episode escape rate of each seed, drawn as dots)."""
    plt = agg_pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), dpi=100)
    x = np.arange(len(entries))
    colours = [KIND_COLOURS[e["kind"]] for e in entries]
    for ax, field, name in ((axes[0], "escape", "escape rate"), (axes[1], "reward", "mean reward (paper's reward)")):
        mean = np.array([e[field]["mean"] for e in entries])
        err = np.array([[m - e[field]["low"], e[field]["high"] - m] for m, e in zip(mean, entries)]).T
        ax.bar(x, mean, color=colours, yerr=err, capsize=3, ecolor="black", linewidth=0)
        ax.set_xticks(x, [e["label"] for e in entries], rotation=40, ha="right", fontsize=8)
        ax.set_ylabel(name)
        ax.grid(axis="y", alpha=0.3)
    for i, e in enumerate(entries):
        dots = e.get("paper_escape") or []
        axes[0].plot([i] * len(dots), dots, "k.", markersize=4)
    axes[0].set_ylim(0, 1)
    if any(e.get("paper_escape") for e in entries):
        axes[0].plot([], [], "k.", label="500 episodes, one seed each")
        axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def fig8(speed_ratios, series: dict, seeds: dict, ceilings: dict, title: str, path) -> str:
    """Fig. 8: the escape-rate improvement over the straight sheep (percentage
    points) against the speed ratio. ``series``: label -> per-ratio
    ``{mean, low, high}`` (or ``None`` where no run finished); ``ceilings``:
    label -> per-ratio improvement of that series' oracle, drawn dashed;
    ``seeds``: label -> per-ratio list of each seed's improvement, drawn as dots.
    The line is the mean over seeds; the intervals over seeds are in the report's
    table, not here, because with three seeds one outlier stretches a Student-t
    interval across the whole axis."""
    plt = agg_pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=100)
    etas = np.asarray(speed_ratios, float)
    for colour, (label, points) in zip(SERIES_COLOURS, series.items()):
        have = [i for i, p in enumerate(points) if p is not None]
        ax.plot(etas[have], [100 * points[i]["mean"] for i in have], color=colour, marker="o", label=f"{label} (mean)")
        for i in have:
            ax.scatter([etas[i]] * len(seeds[label][i]), 100 * np.asarray(seeds[label][i]), color=colour, s=12,
                       alpha=0.6, zorder=3)
        ax.plot(etas, 100 * np.asarray(ceilings[label]), color=colour, linestyle="--", linewidth=1,
                label=f"{label}'s oracle (ceiling)")
    ax.scatter([], [], color="grey", s=12, alpha=0.6, label="one seed")
    ax.axhline(0, color="black", linewidth=0.6)
    ax.set_xlabel("speed ratio η = Vd / vs")
    ax.set_ylabel("escape rate − straight sheep's (points)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def trajectory(sheep, dog, params: GameParams, start) -> dict:
    """One episode from ``start = (rs, θs, θd)`` in the PettingZoo env: the
    states ``rs, theta_s, theta_d`` after every step (the start first) and the outcome."""
    env = dogsheep_v0.parallel_env(**params.as_dict())
    rs, theta_s, theta_d = (float(v) for v in start)
    obs, info = env.reset(options={"sheep_r": rs, "sheep_theta": theta_s, "dog_theta": theta_d})
    states = [(env.rs, env.theta_s, env.theta_d)]
    while env.agents:
        chosen = {"sheep_0": sheep(obs["sheep_0"][None])[0], "dog_0": dog(obs["dog_0"][None])[0]}
        obs, _, _, _, info = env.step(chosen)
        states.append((env.rs, env.theta_s, env.theta_d))
    env.close()
    rs_path, ts_path, td_path = (np.array(column) for column in zip(*states))
    return {"rs": rs_path, "theta_s": ts_path, "theta_d": td_path, "outcome": int(info["sheep_0"]["outcome"])}


def figure7_starts(params: GameParams, solution, k: int, seed: int = 0, pool: int = 2000):
    """Fig. 7's start states: the first ``k`` of the protocol's starts from which
    the oracle ``solution`` escapes but the straight sheep is caught (where a
    strategy shows), as ``(rs, θs, θd)`` arrays."""
    straight = params.replace(sheep_action="continuous")
    rs, ts, td = evaluation.start_states(pool, straight, seed)
    caught = evaluation.play(StraightSheep(straight), ScriptedDog(straight), straight, (rs, ts, td))["outcome"] == Outcome.CAPTURED
    chosen = np.flatnonzero(caught & solution.escapable(rs, rules.relative_angle(ts, td, NUMPY)))[:k]
    return rs[chosen], ts[chosen], td[chosen]


def fig7(columns: dict, params: GameParams, title: str, path) -> str:
    """Fig. 7: one panel per policy (``columns``: label -> list of
    :func:`trajectory` results from the same starts), sheep blue, dog red; each
    episode rotated so that its dog starts at the top. Circles mark escapes,
    crosses captures; the dotted circle is ``r0``."""
    plt = agg_pyplot()
    n = len(columns)
    fig, axes = plt.subplots(1, n, figsize=(3.1 * n, 3.4), dpi=100)
    R = params.radius
    ring = np.linspace(0, 2 * math.pi, 300)
    for ax, (label, episodes) in zip(np.atleast_1d(axes), columns.items()):
        ax.plot(R * np.cos(ring), R * np.sin(ring), color="black", linewidth=0.8)
        ax.plot(params.r0 * np.cos(ring), params.r0 * np.sin(ring), color="black", linewidth=0.5, linestyle=":")
        escaped = 0
        for ep in episodes:
            turn = DOG_START - ep["theta_d"][0]
            sx, sy = ep["rs"] * np.cos(ep["theta_s"] + turn), ep["rs"] * np.sin(ep["theta_s"] + turn)
            dx, dy = 1.03 * R * np.cos(ep["theta_d"] + turn), 1.03 * R * np.sin(ep["theta_d"] + turn)
            ax.plot(sx, sy, color=SHEEP_COLOUR, linewidth=1.2)
            ax.plot(dx, dy, color=DOG_COLOUR, linewidth=2.0, alpha=0.8)
            ax.plot(sx[0], sy[0], ".", color=SHEEP_COLOUR)
            ax.plot(dx[0], dy[0], ".", color=DOG_COLOUR)
            won = ep["outcome"] == Outcome.ESCAPED
            escaped += won
            ax.plot(sx[-1], sy[-1], "o" if won else "x", color=SHEEP_COLOUR if won else DOG_COLOUR, markersize=6,
                    fillstyle="none")
        ax.set_title(f"{label}: {escaped}/{len(episodes)} escape", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(-1.1 * R, 1.1 * R)
        ax.set_ylim(-1.1 * R, 1.1 * R)
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def fig2(params: GameParams, path) -> str:
    """Fig. 2 with the DP's escapable set (the oracle against the scripted dog)."""
    return str(plot_fig2(params, path, pixels=400))


def learning_curves(panels: dict, levels: dict, title: str, path) -> str:
    """The algorithm table's learning curves: one panel per speed ratio (``panels``: η ->
    row label -> one curve per seed, each a list of ``(frames, fraction of the oracle)``),
    a line per seed in its row's colour; ``levels``: η -> label -> a level drawn across
    the panel, dotted (the imitation rows' final fractions of the oracle). The oracle
    (1) and the 95% and 99% marks are grey."""
    plt = agg_pyplot()
    etas = sorted(panels)
    cols = min(4, max(1, len(etas)))
    rows = math.ceil(len(etas) / cols) if etas else 1
    fig, axes = plt.subplots(rows, cols, figsize=(max(4.2 * cols, 10.0), 3.4 * rows + 1.2), dpi=100, squeeze=False)
    names = list(dict.fromkeys(name for eta in etas for name in (*panels[eta], *levels.get(eta, {}))))
    colours = {name: plt.get_cmap("tab10")(i % 10) for i, name in enumerate(names)}
    for ax, eta in zip(axes.flat, etas):
        for name, curves in panels[eta].items():
            for i, curve in enumerate(curves):
                if curve:
                    x, y = zip(*curve)
                    ax.plot(x, y, color=colours[name], linewidth=1, alpha=0.8, label=name if i == 0 else None)
        for name, level in levels.get(eta, {}).items():
            ax.axhline(level, color=colours[name], linestyle=":", linewidth=1.2, label=name)
        for mark in (1.0, 0.99, 0.95):
            ax.axhline(mark, color="grey", linewidth=0.6, linestyle="-" if mark == 1.0 else "--")
        ax.set_title(f"η = {eta:g}", fontsize=9)
        ax.set_xscale("log")  # the off-policy learners' few thousand frames beside PPO's hundred thousand
        ax.set_xlabel("training frames (log scale)", fontsize=8)
        ax.set_ylabel("validation escapes ÷ oracle's", fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(etas):]:
        ax.axis("off")
    seen: dict = {}
    for ax in axes.flat:
        for handle, name in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(name, handle)
    handles, labels = list(seen.values()), list(seen)
    free = list(axes.flat)[len(etas):]
    if handles and free:  # in the grid's first free panel
        free[0].legend(handles, labels, fontsize=7, loc="center")
    elif handles:
        fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=min(5, len(labels)))
    fig.suptitle(title, fontsize=9)
    below = 0.0 if free or not handles else 0.1 + 0.04 * math.ceil(len(labels) / 5) / rows
    fig.tight_layout(rect=(0, below, 1, 1))
    return save_figure(fig, path)
