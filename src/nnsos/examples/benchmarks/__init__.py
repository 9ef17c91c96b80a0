"""Public benchmarks as built-in examples: published controllers on their true (non-polynomial) plants.

The data of each benchmark (weights, the peer's Lyapunov matrix, licence, README) is shipped in
``data/<folder>`` (:data:`DATA`). Each example is a :class:`~nnsos.problem.Problem` with method ``sequential``
(Algorithm 1 over a ``bounds_box``) whose post-processing (:class:`BenchmarkAreas`) adds, all inside the
benchmark's box and computed in the same run,

* ``areas``: the certified region, the peer's region (the ``iqc`` ellipse of the same run, or the published
  ``{x^T P x < level}``), the empirical region of attraction (simulation of the real loop) and the box, on one
  lattice, with the ratios ``certified_over_peer`` and ``certified_over_empirical``;
* the figure ``regions.png`` with the three regions.

The empirical region simulates the loop by :func:`direct_step` (the network's forward pass and the plant's
equations; equal to the neuron form's ``step`` to rounding, tested), since the neuron form's step, one neuron at
a time, is too slow for a lattice of 64-neuron loops over a thousand steps.

:mod:`~nnsos.examples.benchmarks.pendulum_yin` and :mod:`~nnsos.examples.benchmarks.lsnc` build the loops.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from nnsos.analysis.result import AnalysisResult
from nnsos.check.simulation import box_grid
from nnsos.errors import InputError
from nnsos.models.activations import make_activation
from nnsos.models.networks import FeedForward
from nnsos.models.plant import PlantExpressions
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.problem import Problem

DATA = Path(__file__).parent / "data"
"""The shipped benchmark folders (``pendulum-yin2021``, ``pendulum-lsnc2024``, ``path-tracking-lsnc2024``)."""

StateFn = Callable[[np.ndarray], np.ndarray]


def data_dir(folder: str) -> Path:
    """The shipped data folder of one benchmark (an :class:`InputError` when it is missing)."""
    path = DATA / folder
    if not path.is_dir():
        raise InputError(f"benchmark data {folder!r}: expected the folder {path}, not found")
    return path


def quadratic_form(p: np.ndarray) -> StateFn:
    """``x -> x^T P x`` for a batch of states."""
    p = np.asarray(p, dtype=float)
    return lambda x: np.einsum("ni,ij,nj->n", x, p, x)


def direct_step(plant: PlantExpressions, controller: FeedForward, clamp: tuple[float, float] | None = None
                ) -> StateFn:
    """The loop ``x+ = f(x, u, s)``, ``u = clamp(phi(x))`` evaluated directly (network forward pass, lifts by their
    functions, plant polynomials): the same map as the neuron form, fast enough for the empirical region."""
    acts = [make_activation(lift.activation_spec()) for lift in plant.lifts]
    n, p = plant.n, plant.n_inputs

    def step(x: np.ndarray) -> np.ndarray:
        u = controller.forward(x)
        z = np.hstack([x, u if clamp is None else np.clip(u, *clamp), np.zeros((x.shape[0], len(acts)))])
        for k, (lift, act) in enumerate(zip(plant.lifts, acts)):
            z[:, n + p + k] = act.forward(lift.arg(z))
        return np.column_stack([f(z) for f in plant.polys])

    return step


def converged(step: StateFn, x0: np.ndarray, steps: int, tol: float = 1e-3, escape: float = 1e6) -> np.ndarray:
    """Which initial states are within ``tol`` of the origin after ``steps`` steps; a state leaving the ball of
    radius ``escape`` counts as diverged and is no longer simulated."""
    x = np.array(x0, dtype=float)
    alive = np.arange(len(x))
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(steps):
            x[alive] = step(x[alive])
            alive = alive[np.all(np.abs(x[alive]) < escape, axis=1)]
    return np.linalg.norm(np.where(np.isfinite(x), x, escape), axis=1) < tol


@dataclass
class Peer:
    """The region another work certified: ``{x : x^T P x < level}`` with a fixed ``P`` (``P = None``: the ``iqc``
    ellipse ``{x^T P x <= 1}`` of the same run, read from its comparison record)."""

    label: str
    P: np.ndarray | None = None
    level: float = 1.0

    def form(self, result: AnalysisResult) -> tuple[np.ndarray | None, float]:
        """``(P, level)`` of the peer's region for this run (``P`` ``None`` when the peer found none)."""
        if self.P is not None:
            return self.P, self.level
        record = result.extra.get("comparison", {}).get("iqc", {})
        details = record.get("details") or {}
        if record.get("verdict") != "LAS" or "P" not in details:
            return None, self.level
        return np.asarray(details["P"], dtype=float), 1.0


@dataclass
class BenchmarkAreas:
    """Post-processing of a benchmark (module docstring): areas on a ``grid x grid`` lattice of the box and the
    figure ``regions.png``. Of the last run it keeps the masks (the areas) and, for the figure's smooth contours,
    the fields ``value - level`` of the certified and the peer's region on the same lattice."""

    box: tuple[np.ndarray, np.ndarray]
    peer: Peer
    step: StateFn
    grid: int = 150
    steps: int = 1000
    masks: dict[str, np.ndarray] = field(default_factory=dict)
    fields: dict[str, np.ndarray] = field(default_factory=dict)

    def __call__(self, problem: Problem, result: AnalysisResult) -> dict:
        pts, cell = box_grid(self.box[0], self.box[1], self.grid)
        self.masks = {"empirical": converged(self.step, pts, self.steps)}
        self.fields = {}
        if result.region is not None and result.region_level is not None:
            sets = build_loop_sets(problem.loop)
            self.fields["certified"] = sets.evaluator(result.region, result.region_vars)(pts) - result.region_level
            self.masks["certified"] = self.fields["certified"] <= 0.0
        p, level = self.peer.form(result)
        if p is not None:
            self.fields["peer"] = quadratic_form(p)(pts) - level
            self.masks["peer"] = self.fields["peer"] < 0.0
        areas: dict = {key: float(self.masks[key].sum() * cell) if key in self.masks else None
                       for key in ("certified", "peer", "empirical")}
        areas["box"] = float(np.prod(self.box[1] - self.box[0]))
        areas["lattice"] = f"{self.grid} x {self.grid} cell centres, {self.steps} simulation steps"
        for other in ("peer", "empirical"):
            num, den = areas["certified"], areas[other]
            areas[f"certified_over_{other}"] = num / den if num is not None and den else None
        return {"areas": areas, "peer": {"label": self.peer.label, "P": None if p is None else p.tolist(),
                                         "level": level}}

    def figure(self, problem: Problem) -> Callable[[Path], Path]:
        """The figure function of the problem (draws the regions of the last post-processing and the box of
        Algorithm 1's cuts)."""
        from nnsos.examples.benchmarks.figure import regions_figure

        cuts = problem.settings.sequential.bounds_box
        return lambda out: regions_figure(self.box, self.grid, self.masks, self.fields, self.peer.label, problem,
                                          out / "regions.png", cuts)


def benchmark_problem(name: str, loop, box: tuple[np.ndarray, np.ndarray], settings, peer: Peer, step: StateFn,
                      compare: tuple[str, ...] = ()) -> Problem:
    """The :class:`~nnsos.problem.Problem` of a benchmark: method ``sequential``, the areas and the figure
    (``step``: the loop's map for the empirical region, :func:`direct_step`)."""
    post = BenchmarkAreas(box, peer, step)
    problem = Problem(name, loop, "sequential", box=box, settings=settings, compare=compare, postprocess=post)
    problem.figures = [post.figure(problem)]
    return problem
