"""The benchmark figure: certified region, the peer's region and the empirical region of attraction in the box."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from nnsos.problem import Problem

STYLES = {"empirical": ("tab:gray", "empirical region of attraction (simulation)"),
          "peer": ("tab:orange", "{peer}"), "certified": ("tab:blue", "certified (Algorithm 1)")}


def regions_figure(box: tuple[np.ndarray, np.ndarray], grid: int, masks: dict[str, np.ndarray], peer: str,
                   problem: Problem, path: Path) -> Path:
    """Draw the lattice masks (``certified``, ``peer``, ``empirical``; each optional) of a 2-state benchmark."""
    lo, hi = box
    cell = (hi - lo) / grid
    axes = [lo[i] + cell[i] * (np.arange(grid) + 0.5) for i in range(2)]
    g1, g2 = np.meshgrid(axes[0], axes[1], indexing="ij")
    fig = Figure(figsize=(6.4, 5.2))
    ax = fig.subplots()
    for key, (colour, label) in STYLES.items():
        if key not in masks:
            continue
        field = masks[key].reshape(grid, grid).astype(float)
        if key == "empirical":
            ax.contourf(g1, g2, field, levels=[0.5, 1.5], colors=[colour], alpha=0.25)
        else:
            ax.contour(g1, g2, field, levels=[0.5], colors=[colour], linewidths=1.8)
        ax.plot([], [], color=colour, lw=6 if key == "empirical" else 1.8, alpha=0.4 if key == "empirical" else 1,
                label=label.format(peer=peer))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel(problem.loop.state_names[0])
    ax.set_ylabel(problem.loop.state_names[1])
    ax.set_title(f"{problem.name}: regions in the box")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    return path
