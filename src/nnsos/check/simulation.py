"""Falsification by simulation: does the closed loop really satisfy what the certificate claims?

The certificate's polynomial identities are proven by :mod:`nnsos.sos.certificate`; this module checks,
on the *numeric* closed loop (the networks' forward passes, not their semialgebraic description), that along
trajectories from many initial states

* the decrease condition ``V(x) - V(x+) - ||x||^2 >= 0`` holds (``eq:LyapunovDecreaseCond``),
* ``V >= 0``, and, for local results, the claimed region is invariant (``x in R => x+ in R``).

A mismatch means the model that was certified is not the loop that runs (a sign error, a wrong shift, ...).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from nnsos.models.loop import NeuralLoop

REL_TOL = 1e-7


@dataclass
class SimulationReport:
    """Counts of violations over the simulated samples."""

    n_samples: int
    steps: int
    decrease_violations: int
    negativity_violations: int
    invariance_violations: int
    min_decrease_margin: float
    converged_fraction: float

    @property
    def violations(self) -> int:
        """Number of samples with any violation."""
        return self.decrease_violations + self.negativity_violations + self.invariance_violations

    def to_dict(self) -> dict:
        """JSON-ready form."""
        d = asdict(self)
        d["violations"] = self.violations
        return d


def sample_global(n: int, count: int, scales: tuple[float, ...] = (0.01, 0.1, 1.0, 10.0, 100.0, 1000.0),
                  seed: int = 0) -> np.ndarray:
    """Initial states spread over several scales (for global claims)."""
    rng = np.random.default_rng(seed)
    per = int(np.ceil(count / len(scales)))
    pts = [rng.uniform(-s, s, size=(per, n)) for s in scales]
    return np.vstack(pts)[:count]


def sample_region(inside: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, count: int,
                  seed: int = 0, max_rounds: int = 200) -> np.ndarray:
    """Uniform samples of ``{x in [lo, hi] : inside(x)}`` by rejection."""
    rng = np.random.default_rng(seed)
    out, have = [], 0
    for _ in range(max_rounds):
        cand = rng.uniform(lo, hi, size=(4 * count, lo.size))
        keep = cand[inside(cand)]
        out.append(keep)
        have += keep.shape[0]
        if have >= count:
            break
    pts = np.vstack(out) if out else np.zeros((0, lo.size))
    return pts[:count]


def check_trajectories(loop: NeuralLoop, lyap: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, steps: int,
                       inside: Callable[[np.ndarray], np.ndarray] | None = None) -> SimulationReport:
    """Simulate from ``x0`` for ``steps`` steps and count violated certificate conditions.

    A sample counts once per kind of violation. Tolerances are relative: ``REL_TOL * (1 + |V(x)|)``.
    """
    x = np.atleast_2d(np.asarray(x0, dtype=float))
    n_pts = x.shape[0]
    dec = np.zeros(n_pts, dtype=bool)
    neg = np.zeros(n_pts, dtype=bool)
    inv = np.zeros(n_pts, dtype=bool)
    active = np.ones(n_pts, dtype=bool) if inside is None else inside(x)
    min_margin = np.inf
    start_norm = np.linalg.norm(x, axis=1)
    v = lyap(x)
    for _ in range(steps):
        xp = loop.step(x)
        vp = lyap(xp)
        margin = v - vp - np.sum(x * x, axis=1)
        tol = REL_TOL * (1.0 + np.abs(v))
        dec |= active & (margin < -tol)
        neg |= active & (v < -tol)
        if active.any():
            min_margin = min(min_margin, float((margin / (1.0 + np.abs(v)))[active].min()))
        if inside is not None:
            now_in = inside(xp)
            inv |= active & ~now_in
            active = active & now_in
        x, v = xp, vp
    conv = np.linalg.norm(x, axis=1) < np.maximum(1e-3, 0.5 * start_norm)
    return SimulationReport(n_pts, steps, int(dec.sum()), int(neg.sum()), int(inv.sum()),
                            float(min_margin) if np.isfinite(min_margin) else 0.0, float(conv.mean()) if n_pts else 0.0)


def converged(loop: NeuralLoop, x0: np.ndarray, steps: int = 400, tol: float = 1e-3) -> np.ndarray:
    """Which initial states end within ``tol`` of the origin after ``steps`` steps (diverging ones do not)."""
    x = np.atleast_2d(np.asarray(x0, dtype=float))
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(steps):
            x = loop.step(x)
            x = np.where(np.isfinite(x), np.clip(x, -1e8, 1e8), 1e8)
    return np.linalg.norm(x, axis=1) < tol


def box_grid(lo: np.ndarray, hi: np.ndarray, grid: int) -> tuple[np.ndarray, float]:
    """Cell centres of a ``grid^n`` lattice of the box and the cell volume."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    cell = (hi - lo) / grid
    axes = [lo[i] + cell[i] * (np.arange(grid) + 0.5) for i in range(lo.size)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, lo.size)
    return pts, float(np.prod(cell))


def empirical_roa(loop: NeuralLoop, box: tuple, grid: int = 200, steps: int = 300, tol: float = 1e-3
                  ) -> tuple[np.ndarray, float]:
    """Empirical region of attraction on a lattice of the box: the convergence mask and its area (volume)."""
    pts, cell = box_grid(box[0], box[1], grid)
    mask = converged(loop, pts, steps, tol)
    return mask, float(mask.sum() * cell)
