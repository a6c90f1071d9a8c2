"""The self-play report's figures: both sides' exploitability against training frames.

Each curve is a run's periodic gradings (``learning_curve.eval`` of its ``results.json``:
``frames``, ``dog_exploitability``, ``sheep_exploitability``, on the validation starts) with
its final grade last (on the graded starts), in escape points against the game's value.
"""

from __future__ import annotations

import math

from .figures import agg_pyplot, save_figure

SIDE_STYLES = {"dog": "-", "sheep": "--"}


def mean_curve(curves: list[list[tuple]]) -> list[tuple]:
    """The seeds' curves (each ``[(frames, dog, sheep), ...]``, one point per grading) averaged
    point by point over the gradings all seeds have: ``[(frames, dog, sheep, dog range, sheep range)]``."""
    n = min((len(c) for c in curves), default=0)
    out = []
    for i in range(n):
        pts = [c[i] for c in curves]
        dogs, sheep = [p[1] for p in pts], [p[2] for p in pts]
        out.append((sum(p[0] for p in pts) / len(pts), sum(dogs) / len(dogs), sum(sheep) / len(sheep),
                    (min(dogs), max(dogs)), (min(sheep), max(sheep))))
    return out


def schemes(lines: dict[str, list[list[tuple]]], targets: tuple[float, float], title: str, path) -> str:
    """One panel per side, one line per scheme (``lines``: scheme -> its seeds' curves), the mean
    over seeds drawn thick with the seeds' range shaded; the targets as grey lines."""
    plt = agg_pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    for k, (scheme, curves) in enumerate(lines.items()):
        colour = plt.get_cmap("tab10")(k % 10)
        mean = mean_curve(curves)
        for side, ax, j in (("dog", axes[0], 1), ("sheep", axes[1], 2)):
            for c in curves:
                ax.plot([p[0] for p in c], [p[j] for p in c], color=colour, lw=0.6, alpha=0.5)
            if mean:
                ax.fill_between([p[0] for p in mean], [p[j + 2][0] for p in mean], [p[j + 2][1] for p in mean],
                                color=colour, alpha=0.15, lw=0)
                ax.plot([p[0] for p in mean], [p[j] for p in mean], "o-", color=colour, lw=2, ms=3, label=scheme)
    for ax, side, target in zip(axes, ("dog", "sheep"), targets):
        ax.axhline(target, color="grey", ls="--", lw=1, label=f"target ≤ {target:g}")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_title(f"the {side}'s exploitability ({'above' if side == 'dog' else 'below'} the game value)", fontsize=9)
        ax.set_xlabel("training frames", fontsize=8)
        ax.set_ylabel("escape points", fontsize=8)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def exploitability_curves(panels: dict[float, list[list[tuple]]], targets: tuple[float, float], title: str, path) -> str:
    """A pair's curves: one panel per speed ratio (``panels``: η -> its seeds' curves), the dog's
    exploitability solid and the sheep's dashed, a colour per seed, the targets grey."""
    plt = agg_pyplot()
    etas = sorted(panels)
    cols = min(3, max(1, len(etas)))
    rows = math.ceil(len(etas) / cols) if etas else 1
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 3.3 * rows + 0.8), dpi=100, squeeze=False)
    for ax, eta in zip(axes.flat, etas):
        for s, c in enumerate(panels[eta]):
            colour = plt.get_cmap("tab10")(s % 10)
            for side, j in (("dog", 1), ("sheep", 2)):
                ax.plot([p[0] for p in c], [p[j] for p in c], SIDE_STYLES[side], color=colour, lw=1, marker=".",
                        label=f"seed {s}: {side}")
        for target, style in zip(targets, ("-", "--")):
            ax.axhline(target, color="grey", ls=style, lw=0.8)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_title(f"η = {eta:g}", fontsize=9)
        ax.set_xlabel("training frames", fontsize=8)
        ax.set_ylabel("escape points", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(etas):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if handles:
        axes.flat[0].legend(handles, labels, fontsize=6)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)
