"""The learning curve: escape rate against training episodes, between the straight
sheep and the oracle."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt  # noqa: E402

from ..atomic import atomic_write  # noqa: E402


def learning_curve(path: str, history: dict, grade: dict, title: str) -> None:
    """Write a PNG of the greedy evaluations (with their 95% intervals) and the
    exploring training escape rate, with lines for the straight sheep and, if
    the grade has one, the oracle on the final grade's start states (what the
    final grade compares with, without sampling noise) and its robust part
    (margin > 2 distance units)."""
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    train = history["train"]
    if train:
        ax.plot([r["episodes"] for r in train], [r["escape_rate"] for r in train],
                color="0.6", lw=1, label="training (exploring, last 100 episodes)")
    evals = history["eval"]
    if evals:
        x = [r["episodes"] for r in evals]
        ax.fill_between(x, [r["ci_low"] for r in evals], [r["ci_high"] for r in evals], color="C0", alpha=0.2, lw=0)
        ax.plot(x, [r["escape_rate"] for r in evals], "o-", color="C0", ms=3, label="greedy evaluation (95% CI)")
    if grade["oracle_escape_rate"] is not None:
        ax.axhline(grade["oracle_escape_rate"], color="C2", ls="--",
                   label=f"oracle on the final grade's starts {grade['oracle_escape_rate']:.3f}")
        robust = grade["robust"]["2"]["ceiling"]
        ax.axhline(robust, color="C2", ls=":", lw=1, label=f"oracle, margin > 2 (robust part) {robust:.3f}")
    straight = grade["baselines"]["straight"]
    ax.axhline(straight, color="C3", ls=":", label=f"straight sheep {straight:.3f}")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("escape rate")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png"))
    plt.close(fig)
