"""PNG figures of the oracle: the paper's Fig. 2 with the exact escapable set, and
escape maps of any sheep beside the oracle's. Matplotlib with the Agg backend."""

from __future__ import annotations

import math

import numpy as np

from .. import rules
from ..atomic import atomic_write
from ..evaluation import play
from ..ops import NUMPY
from ..params import GameParams
from ..policies import ScriptedDog
from ..rules import Outcome, Region
from .oracle import dog_from_policy, solve
from ..rules import region

REGION_COLOURS = {Region.M0: "#8fd18f", Region.M1: "#e88a8a", Region.MR_MINUS_M1: "#8fb4e8"}
OUTCOME_COLOURS = {Outcome.CAPTURED: "#e88a8a", Outcome.ESCAPED: "#8fb4e8", Outcome.TRUNCATED: "#f2d16b"}
DOG_ANGLE = math.pi / 2  # Fig. 2 draws the dog at the top of the circle


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _title(params: GameParams) -> str:
    return (f"η = {params.speed_ratio:g}, R = {params.radius:g}, Vd = {params.dog_speed:g}, "
            f"c = {params.capture_distance:g}, sheep {params.sheep_action}")


def plot_fig2(params: GameParams, path, solution=None, pixels: int = 600):
    """The paper's Fig. 2 for ``params``: M0 (green), M1 (red, eq. 13) and
    Mr∖M1 (blue) over the disk, the dog at the top, with the oracle's exact
    escapable set against the scripted dog drawn over them (its boundary in
    black, the sheep's capturable starts hatched). ``solution`` defaults to
    :func:`solve` of ``params``. Writes a PNG to ``path`` and returns it."""
    plt = _pyplot()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    solution = solution if solution is not None else solve(params)
    R = params.radius
    axis = np.linspace(-R, R, pixels)
    x, y = np.meshgrid(axis, axis)
    rs = np.hypot(x, y)
    inside = rs < R
    dtheta = rules.relative_angle(np.arctan2(y, x), DOG_ANGLE, NUMPY)
    codes = np.where(inside, region(rs, dtheta, params, NUMPY), -1).astype(float)
    codes[~inside] = np.nan
    margin = np.full(rs.shape, np.nan)
    margin[inside] = solution.value(rs[inside], dtheta[inside])

    fig, ax = plt.subplots(figsize=(6.4, 6.4), dpi=110)
    cmap = ListedColormap([REGION_COLOURS[r] for r in Region])
    ax.imshow(codes, origin="lower", extent=(-R, R, -R, R), cmap=cmap, vmin=-0.5, vmax=2.5, interpolation="nearest")
    ax.contourf(x, y, np.where(inside, margin, np.nan), levels=[-np.inf, 0.0], colors="none", hatches=["////"])
    ax.contour(x, y, np.where(inside, margin, np.nan), levels=[0.0], colors="black", linewidths=1.4)
    circle = np.linspace(0, 2 * math.pi, 400)
    ax.plot(R * np.cos(circle), R * np.sin(circle), color="black", linewidth=1.0)
    ax.plot(params.r0 * np.cos(circle), params.r0 * np.sin(circle), color="black", linewidth=0.6, linestyle=":")
    ax.plot([R * math.cos(DOG_ANGLE)], [R * math.sin(DOG_ANGLE)], marker="o", markersize=9, color="saddlebrown")
    ax.annotate("dog", (R * math.cos(DOG_ANGLE), R * math.sin(DOG_ANGLE)), xytext=(8, 6), textcoords="offset points")
    handles = [
        Patch(color=REGION_COLOURS[Region.M0], label="M0 (rs < r0)"),
        Patch(color=REGION_COLOURS[Region.M1], label="M1 (eq. 13)"),
        Patch(color=REGION_COLOURS[Region.MR_MINUS_M1], label="Mr∖M1"),
        Patch(facecolor="white", edgecolor="black", hatch="////", label="oracle: not escapable"),
    ]
    ax.legend(handles=handles, loc="lower left", fontsize=8, framealpha=0.9)
    ax.set_aspect("equal")
    ax.set_xlim(-1.05 * R, 1.05 * R)
    ax.set_ylim(-1.05 * R, 1.05 * R)
    ax.set_title(f"Fig. 2 with the exact escapable set\n{_title(params)}", fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png"))
    plt.close(fig)
    return path


def escape_map(policy, params: GameParams, dog=None, n_rs: int = 100, n_theta: int = 180):
    """The outcome of ``policy`` (a sheep) against ``dog`` (a dog policy,
    default the scripted dog) from every start of an ``n_rs × n_theta`` grid of
    cell centres in ``(rs, Δθ)``: ``(rs, Δθ, outcome codes (n_rs, n_theta))``."""
    rs = (np.arange(n_rs) + 0.5) * params.radius / n_rs
    dtheta = -math.pi + (np.arange(n_theta) + 0.5) * 2 * math.pi / n_theta
    start_rs, start_dtheta = np.meshgrid(rs, dtheta, indexing="ij")
    dog = dog if dog is not None else ScriptedDog(params)
    if hasattr(policy, "seed"):
        policy.seed(0)
    episodes = play(policy, dog, params, (start_rs.ravel(), start_dtheta.ravel(), np.zeros(start_rs.size)))
    return rs, dtheta, episodes["outcome"].reshape(start_rs.shape)


def plot_escape_map(policy, params: GameParams, path, dog=None, solution=None, n_rs: int = 100, n_theta: int = 180):
    """Two panels over the starting ``(Δθ, rs)``: the outcome of ``policy``
    against ``dog`` (escaped blue, captured red, truncated yellow) with the
    oracle's boundary in black, and the oracle's exact escapable set. The
    oracle is solved against the same dog (:func:`dog_from_policy` for a given
    dog policy) unless ``solution`` is given. Writes a PNG and returns ``path``."""
    plt = _pyplot()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    if solution is None:
        solution = solve(params) if dog is None else solve(params, dog=dog_from_policy(dog, params))
    rs, dtheta, outcome = escape_map(policy, params, dog, n_rs, n_theta)
    grid_rs, grid_dtheta = np.meshgrid(rs, dtheta, indexing="ij")
    margin = solution.value(grid_rs, grid_dtheta)
    escaped = np.mean(outcome == Outcome.ESCAPED)
    oracle_share = np.mean(margin > 0)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), dpi=110, sharey=True)
    extent = (-180, 180, 0, params.radius)
    outcome_cmap = ListedColormap([OUTCOME_COLOURS[o] for o in (Outcome.CAPTURED, Outcome.ESCAPED, Outcome.TRUNCATED)])
    axes[0].imshow(outcome, origin="lower", extent=extent, aspect="auto", cmap=outcome_cmap,
                   vmin=0.5, vmax=3.5, interpolation="nearest")
    axes[0].set_title(f"{policy!r}: escapes from {100 * escaped:.1f}% of the grid", fontsize=9)
    axes[1].imshow((margin > 0).astype(float), origin="lower", extent=extent, aspect="auto",
                   cmap=ListedColormap([OUTCOME_COLOURS[Outcome.CAPTURED], OUTCOME_COLOURS[Outcome.ESCAPED]]),
                   vmin=-0.5, vmax=1.5, interpolation="nearest")
    axes[1].set_title(f"oracle (DP): escapable from {100 * oracle_share:.1f}% of the grid", fontsize=9)
    degrees = np.degrees(dtheta)
    for ax in axes:
        ax.contour(degrees, rs, margin, levels=[0.0], colors="black", linewidths=1.0)
        ax.axhline(params.r0, color="black", linewidth=0.6, linestyle=":")
        ax.set_xlabel("Δθ at the start (degrees; the dog at 0)")
        ax.set_xticks(range(-180, 181, 60))
    axes[0].set_ylabel("rs at the start")
    handles = [Patch(color=OUTCOME_COLOURS[o], label=o.name.lower()) for o in OUTCOME_COLOURS]
    axes[0].legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
    fig.suptitle(f"Escape map (cell centres of a {n_rs} × {n_theta} grid; dotted: r0)\n{_title(params)}", fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png"))
    plt.close(fig)
    return path
