"""The self-play curve: both learned policies' grades against training episodes, and both
sides' exploitability (:mod:`.selfplay_exploitability`) against frames."""

from __future__ import annotations

from ..grading import NAMED_SHEEP, TARGETS, conceded
from ..atomic import atomic_write
from .plot import plt


def selfplay_curve(path: str, history: dict, results: dict, title: str) -> None:
    """Write a PNG of two panels. Left, the dog: the escapes it concedes to its
    best response and to each named sheep at every periodic grading, with the
    reference dog's (dashed) beside them, and the game's value (what the
    min-max dog of ``solve_best_dog`` concedes) as the floor no dog can go
    below: the distance to it is the dog's exploitability. Right, the sheep:
    its greedy escape rate against the scripted dog (95% interval), with the
    oracle's escape rate and the target fraction of it, and where the run
    chooses its sheep by it (``selfplay.sheep_selection=least_exploitable``)
    what the sheep keeps against its best dog, with the game's value as its
    ceiling and the chosen grading marked. ``results`` may be a
    run's final results or, during training, only ``reference_dog`` and
    ``game_value``: the panels then show what is known so far. Third, both sides'
    exploitability and their sum against frames (:func:`exploitability_panel`)."""
    fig, (ax_dog, ax_sheep, ax_expl) = plt.subplots(1, 3, figsize=(16, 4.2), dpi=120)
    rows = history["eval"]
    x = [r["episodes"] for r in rows]
    reference = results["reference_dog"]
    best_ref = conceded(reference)
    best = [r["dog_best_response"] for r in rows]
    if rows and all(b is not None for b in best):
        ax_dog.plot(x, best, "o-", color="k", ms=3, label="best response (oracle)")
    final_best = conceded(results["dog"]) if "dog" in results else None
    if final_best is not None:
        ax_dog.plot([results["train_episodes"]], [final_best], "*", color="k", ms=9,
                    label=f"final best response: {results['dog']['best_response']['method']}")
    if best_ref is not None:
        ax_dog.axhline(best_ref, color="k", ls="--", lw=1, label=f"{reference['dog']} dog vs its oracle {best_ref:.3f}")
    if results.get("game_value") is not None:
        ax_dog.axhline(results["game_value"], color="C3", ls="-", lw=2, alpha=0.6,
                       label=f"game value (min-max dog) {results['game_value']:.3f}")
    for i, name in enumerate(NAMED_SHEEP):
        colour = f"C{i}"
        if rows:
            ax_dog.plot(x, [r["dog_against_named_sheep"][name] for r in rows], "-", color=colour, lw=1, label=f"{name} sheep")
        if name in reference["against_named_sheep"]:
            ax_dog.axhline(reference["against_named_sheep"][name], color=colour, ls="--", lw=0.8)
    ax_dog.set_title("learned dog: escapes conceded (dashed: reference dog)", fontsize=9)
    ax_dog.set_ylabel("escape rate")

    sheep = results["sheep"]["grade"] if "sheep" in results else None
    if rows:
        ax_sheep.fill_between(x, [r["sheep_ci_low"] for r in rows], [r["sheep_ci_high"] for r in rows],
                              color="C0", alpha=0.2, lw=0)
        ax_sheep.plot(x, [r["sheep_escape_rate"] for r in rows], "o-", color="C0", ms=3,
                      label="greedy sheep vs scripted dog (95% CI)")
        worst = [r.get("sheep_worst_case") for r in rows]
        if all(w is not None for w in worst):
            ax_sheep.plot(x, worst, "s-", color="C1", ms=3, label="greedy sheep's worst case: its strongest dog (validation starts)")
    chosen = results.get("sheep", {}).get("selected")
    if chosen:
        ax_sheep.axvline(chosen["episodes"], color="C1", ls=":", lw=1, label=f"sheep chosen ({chosen['episodes']})")
    if results.get("game_value") is not None:
        ax_sheep.axhline(results["game_value"], color="C3", ls="-", lw=2, alpha=0.6,
                         label=f"game value: the most a sheep keeps vs its strongest dog {results['game_value']:.3f}")
    oracle = results.get("oracle_escape_rate") if sheep is None else sheep["oracle_escape_rate"]
    if oracle is not None:
        ax_sheep.axhline(oracle, color="C2", ls="--", label=f"oracle against the scripted dog {oracle:.3f}")
        target = TARGETS["fraction_of_oracle"]
        ax_sheep.axhline(target * oracle, color="C2", ls=":", lw=1, label=f"{100 * target:.0f}% of the oracle")
    if sheep is not None:
        ax_sheep.axhline(sheep["baselines"]["straight"], color="C3", ls=":", label="straight sheep")
    ax_sheep.set_title("learned sheep against the scripted dog (and its worst case)", fontsize=9)
    for ax in (ax_dog, ax_sheep):
        ax.set_xlabel("training episodes")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=7)
    exploitability_panel(ax_expl, {"": rows})
    fig.suptitle(title)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png"))
    plt.close(fig)


EXPLOITABILITY_LINES = (("dog_exploitability", "-", "dog"), ("sheep_exploitability", "--", "sheep"),
                        ("nash_conv", ":", "NashConv (sum)"))


def exploitability_panel(ax, curves: dict) -> None:
    """Both sides' exploitability and their sum (escape points) at every periodic grading,
    against training frames: one colour per curve (``curves``: label → a run's
    ``learning_curve["eval"]`` rows), the dog solid, the sheep dashed (its 95% interval
    shaded), NashConv dotted; zero, an equilibrium, as a line."""
    for i, (label, rows) in enumerate(curves.items()):
        colour = f"C{i}"
        x = [r.get("frames", r["episodes"]) for r in rows]
        for key, style, side in EXPLOITABILITY_LINES:
            y = [r.get(key) for r in rows]
            if rows and all(v is not None for v in y):
                ax.plot(x, y, style, color=colour, marker="o", ms=2, label=f"{label} {side}".strip())
        ci = [r.get("sheep_exploitability_ci") for r in rows]
        if rows and all(c is not None for c in ci):
            ax.fill_between(x, [c[0] for c in ci], [c[1] for c in ci], color=colour, alpha=0.12, lw=0)
    ax.axhline(0, color="k", lw=1)
    ax.set_title("exploitability (escape points): dog's, sheep's, their sum", fontsize=9)
    ax.set_xlabel("training frames")
    ax.set_ylabel("escape points")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=7)


def exploitability_figure(path: str, curves: dict, title: str) -> None:
    """A PNG of :func:`exploitability_panel` alone: several runs' exploitability curves
    (``curves``: label → the run's ``learning_curve["eval"]`` rows), one colour each, e.g. one
    line per self-play scheme."""
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    exploitability_panel(ax, curves)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png"))
    plt.close(fig)
