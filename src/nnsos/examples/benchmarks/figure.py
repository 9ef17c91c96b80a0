"""The benchmark figure: certified region, the peer's region and the empirical region of attraction in the box."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from nnsos.problem import Problem

STYLES = {"empirical": ("tab:gray", "empirical region of attraction (simulation)"),
          "peer": ("tab:orange", "{peer}"), "certified": ("tab:blue", "certified (Algorithm 1)")}
CUTS_STYLE = ("tab:green", "box of the cuts (the certified region is proven inside it)")


def regions_figure(box: tuple[np.ndarray, np.ndarray], grid: int, masks: dict[str, np.ndarray],
                   fields: dict[str, np.ndarray], peer: str, problem: Problem, path: Path,
                   cuts: tuple[np.ndarray, np.ndarray] | None = None) -> Path:
    """Draw a 2-state benchmark's regions on its ``grid x grid`` lattice: the empirical region filled (its mask),
    the certified and the peer's region as the zero contour of their ``value - level`` fields (interpolated
    between lattice points, so smooth), and the box ``cuts`` of Algorithm 1's cuts dashed (each optional)."""
    lo, hi = box
    cell = (hi - lo) / grid
    axes = [lo[i] + cell[i] * (np.arange(grid) + 0.5) for i in range(2)]
    g1, g2 = np.meshgrid(axes[0], axes[1], indexing="ij")
    fig = Figure(figsize=(6.4, 5.2))
    ax = fig.subplots()
    for key, (colour, label) in STYLES.items():
        if key == "empirical" and key in masks:
            ax.contourf(g1, g2, masks[key].reshape(grid, grid).astype(float), levels=[0.5, 1.5], colors=[colour],
                        alpha=0.25)
            ax.plot([], [], color=colour, lw=6, alpha=0.4, label=label)
        elif key in fields and np.any(fields[key] < 0.0):
            ax.contour(g1, g2, fields[key].reshape(grid, grid), levels=[0.0], colors=[colour], linewidths=1.8)
            ax.plot([], [], color=colour, lw=1.8, label=label.format(peer=peer))
    if cuts is not None:
        c_lo, c_hi = (np.asarray(c, dtype=float).reshape(-1) for c in cuts)
        ax.add_patch(Rectangle((c_lo[0], c_lo[1]), c_hi[0] - c_lo[0], c_hi[1] - c_lo[1], fill=False,
                               edgecolor=CUTS_STYLE[0], linestyle="--", linewidth=1.2))
        ax.plot([], [], color=CUTS_STYLE[0], ls="--", lw=1.2, label=CUTS_STYLE[1])
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel(problem.loop.state_names[0])
    ax.set_ylabel(problem.loop.state_names[1])
    ax.set_title(f"{problem.name}: regions in the box")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    return path
