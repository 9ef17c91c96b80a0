"""Figures: phase portraits with Lyapunov level sets and certified regions, the activation comparison, and
the counterexample's figure (``fig:CounterexampleLASLyapunovDecrease``). Figures are built without pyplot
(backend-independent: a notebook displays them, a script saves them as PNG)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from nnsos.models.activations import SoftplusApprox, TanhApprox
from nnsos.models.loop import NeuralLoop
from nnsos.poly.polynomial import Polynomial

StateFn = Callable[[np.ndarray], np.ndarray]
VIRIDIS = matplotlib.colormaps["viridis"]


def _grid(lo: np.ndarray, hi: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    g1, g2 = np.meshgrid(np.linspace(lo[0], hi[0], k), np.linspace(lo[1], hi[1], k))
    return g1, g2, np.column_stack([g1.ravel(), g2.ravel()])


def phase_portrait(loop: NeuralLoop, lo: np.ndarray, hi: np.ndarray, lyapunov: StateFn | None = None,
                   regions: Sequence[tuple[StateFn, float, str]] = (), title: str = "",
                   extra_curves: Sequence[tuple[np.ndarray, str]] = ()) -> Figure:
    """Phase portrait of a 2-state loop (step directions and trajectories), level sets of ``V``, regions.

    ``lyapunov`` and the region functions map a batch of states to values (a polynomial in the state, or
    ``x -> p(x, lambda(x))`` through the forward pass); ``regions`` holds ``(p, level, label)`` for sets
    ``{p <= level}``; ``extra_curves`` closed polylines (e.g. the MPC's feasible set). The figure is not
    registered with pyplot: save it with ``savefig`` or let a notebook display it.
    """
    fig = Figure(figsize=(6.4, 5.2))
    ax = fig.subplots()
    g1, g2, pts = _grid(lo, hi, 25)
    step = loop.step(pts) - pts
    norm = np.linalg.norm(step, axis=1, keepdims=True)
    d = step / np.maximum(norm, 1e-12)
    ax.quiver(g1, g2, d[:, 0].reshape(g1.shape), d[:, 1].reshape(g1.shape), color="tab:blue", alpha=0.35,
              angles="xy", width=0.0025)
    rng = np.random.default_rng(1)
    starts = rng.uniform(lo, hi, size=(12, 2))
    traj = loop.simulate(starts, 400)
    for k in range(starts.shape[0]):
        ax.plot(traj[:, k, 0], traj[:, k, 1], color="tab:blue", lw=0.8)
    f1, f2, fpts = _grid(lo, hi, 200)
    if lyapunov is not None:
        vals = lyapunov(fpts).reshape(f1.shape)
        levels = np.quantile(vals[vals > 0], [0.02, 0.05, 0.1, 0.2, 0.35, 0.55]) if np.any(vals > 0) else 6
        cs = ax.contour(f1, f2, vals, levels=levels, colors="tab:red", linewidths=1.0)
        ax.clabel(cs, fontsize=7, fmt="%.3g")
    for k, (poly, level, label) in enumerate(regions):
        vals = poly(fpts).reshape(f1.shape)
        ax.contour(f1, f2, vals, levels=[level], colors=[VIRIDIS(k / max(1, len(regions) - 1))],
                   linewidths=1.6)
        ax.plot([], [], color=VIRIDIS(k / max(1, len(regions) - 1)), label=label)
    for curve, label in extra_curves:
        ax.plot(curve[:, 0], curve[:, 1], "k--", lw=1.4, label=label)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel(loop.state_names[0])
    ax.set_ylabel(loop.state_names[1])
    ax.set_title(title or f"{loop.name}: phase portrait")
    if regions or extra_curves:
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def activation_comparison(path: Path) -> Path:
    """``fig:ApproximateActivationFunctions``: lambda_sp vs softplus (c_sp = ln 2^2), lambda_tanh vs tanh (1.171)."""
    v = np.linspace(-5, 5, 400)
    fig = Figure(figsize=(9, 3.6))
    a1, a2 = fig.subplots(1, 2)
    a1.plot(v, np.log1p(np.exp(v)), label="softplus(x) = ln(1 + e^x)")
    a1.plot(v, SoftplusApprox(float(np.log(2) ** 2)).forward(v), "--", label="lambda_sp(x), c_sp = ln(2)^2")
    a2.plot(v, np.tanh(v), label="tanh(x)")
    a2.plot(v, TanhApprox(1.171).forward(v), "--", label="lambda_tanh(x), c_tanh = 1.171")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_xlabel("x")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    return path


def counterexample_figure(v: Polynomial, q_bound: float, path: Path, title: str = "") -> Path:
    """``fig:CounterexampleLASLyapunovDecrease``: ``V(x)``, the set ``Q`` and the step ``x -> 2x``."""
    xs = np.linspace(-3, 3, 600)
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    ax.plot(xs, v(xs[:, None]), color="tab:blue", label="V(x)")
    r = np.sqrt(q_bound)
    ax.axvspan(-r, r, color="gray", alpha=0.2, label="Q = {x^2 <= 1/4}")
    for x0 in (0.1, 0.2, -0.15):
        x1 = 2 * x0
        ax.annotate("", xy=(x1, float(v(np.array([x1])))), xytext=(x0, float(v(np.array([x0])))),
                    arrowprops={"arrowstyle": "->", "color": "k"})
    ax.set_xlabel("x")
    ax.set_ylabel("V(x)")
    ax.set_title(title or "x+ = 2x: V decreases along steps in Q, yet the loop is unstable")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    return path
