"""A verification problem: a closed loop plus the settings of every analysis method.

Problem files (:mod:`nnsos.io.problem_file`) and built-in examples (:mod:`nnsos.examples`) both produce a
:class:`Problem`; :func:`run_method` dispatches to the analysis a method name selects.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from nnsos.analysis.global_stability import GlobalOptions, verify_global
from nnsos.analysis.local_two_step import LocalOptions, verify_local
from nnsos.analysis.reductions import Reductions
from nnsos.analysis.result import AnalysisResult
from nnsos.analysis.sequential import SequentialOptions, verify_sequential
from nnsos.errors import InputError
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.polynomial import Polynomial

METHODS = ("global", "local", "local-sdp-only", "reduced", "sequential")


@dataclass
class Problem:
    """A closed loop and its analysis settings.

    Parameters
    ----------
    name
        Used for the default output folder ``results/<name>/``.
    loop
        The closed loop in neuron form.
    method
        Default method when none is given on the command line.
    region
        Polynomials ``q_i`` in the state defining ``Q = {x : q_i(x) >= 0}`` (local methods).
    box
        ``(lo, hi)`` plotting and sampling box.
    settings
        Per-method option overrides, e.g. ``{"global": {"lyapunov_degree": 4}}``.
    """

    name: str
    loop: NeuralLoop
    method: str = "global"
    region: list[Polynomial] = field(default_factory=list)
    box: tuple[np.ndarray, np.ndarray] | None = None
    settings: dict = field(default_factory=dict)
    description: str = ""
    source: dict = field(default_factory=dict)  # {"example": name} or {"file": path}: how to rebuild the loop
    compare: tuple[str, ...] = ()  # further methods run in the same job, summarised under "comparison"
    postprocess: Callable[["Problem", AnalysisResult], dict] | None = None  # problem-specific outputs
    curves: list[tuple[np.ndarray, str]] = field(default_factory=list)  # extra closed curves for the plots

    def plot_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box for plots (default ``[-1, 1]^n``)."""
        if self.box is not None:
            return self.box
        return -np.ones(self.loop.n), np.ones(self.loop.n)


def run_method(problem: Problem, method: str | None = None, solver: str = "clarabel",
               solver_options: dict | None = None, progress=None) -> AnalysisResult:
    """Run one analysis method on a problem."""
    method = method or problem.method
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose one of: {', '.join(METHODS)}")
    bounded = sorted({a.name for a in problem.loop.activations if getattr(a, "domain_bound", None) is not None})
    if bounded:
        # an enclosure valid only for |v| <= B proves nothing where the certified set leaves that domain, and
        # nothing here proves that it does not
        return AnalysisResult("not_certified", f"activations {bounded} are enclosed only on a bounded domain "
                              "(domain_bound); certificates cannot use such enclosures yet", method, solver, "none",
                              {"sound": False, "residual_max": None, "gram_min_eig": None, "simulation_violations": None})
    reductions = Reductions.from_settings(problem.settings.get("reductions"))
    solver_options = {**reductions.solver_kwargs(), **(solver_options or {})}
    seq = dict(problem.settings.get("sequential", {})) if method == "sequential" else {}
    # cuts valid on a box of states: only Algorithm 1 proves that its region lies inside that box
    bounds_box = seq.pop("bounds_box", None)
    sets = build_loop_sets(problem.loop, eliminate=reductions.eliminate, bounds_box=bounds_box,
                           **problem.settings.get("model", {}))
    overrides = dict(problem.settings.get("global" if method == "global" else "local", {}))
    if method == "global":
        result = verify_global(sets, GlobalOptions(**overrides), solver, solver_options)
    elif method == "sequential":
        sopts = SequentialOptions(box=problem.box, reductions=reductions, **seq)
        result = verify_sequential(sets, sopts, solver, solver_options, progress or (lambda s: None))
    elif not problem.region:
        raise InputError(f"method {method!r} needs a region Q (problem entry 'analysis.region')")
    else:
        opts = LocalOptions(q=list(problem.region), box=problem.box, reductions=reductions, **overrides)
        result = verify_local(sets, opts, solver, solver_options, sdp_only=(method == "local-sdp-only"),
                              reduced=(method == "reduced"))
    result.extra["reductions"] = reductions.to_dict()
    return result


def region_area(problem: Problem, result: AnalysisResult, grid: int = 400) -> float | None:
    """Area (volume) of the certified region inside the problem's box, on a lattice (``None`` if no region)."""
    from nnsos.check.simulation import box_grid

    if result.region is None or problem.box is None:
        return None
    sets = build_loop_sets(problem.loop)
    pts, cell = box_grid(problem.box[0], problem.box[1], grid if problem.loop.n <= 2 else 20)
    inside = sets.evaluator(result.region, result.region_vars)(pts) <= result.region_level
    return float(inside.sum() * cell)


def run_problem(problem: Problem, method: str | None = None, solver: str = "clarabel",
                solver_options: dict | None = None, progress=None) -> AnalysisResult:
    """The main method, then the comparison methods and the problem's own post-processing, in one job."""
    result = run_method(problem, method, solver, solver_options, progress)
    area = region_area(problem, result)
    if area is not None:
        result.extra["certified_area_in_box"] = area
    comparison = {}
    for other in problem.compare:
        if other == (method or problem.method):
            continue
        if progress:
            progress(f"comparison: method {other}")
        res = run_method(problem, other, solver, solver_options, progress)
        comparison[other] = {"verdict": res.verdict, "reason": res.reason, "timing": res.timing, "sdp": res.sdp,
                             "certified_area_in_box": region_area(problem, res)}
    if comparison:
        result.extra["comparison"] = comparison
    if problem.postprocess is not None:
        result.extra.update(problem.postprocess(problem, result))
    return result
