"""A verification problem: a closed loop plus the settings of every analysis method.

Problem files (:mod:`nnsos.io.problem_file`) and built-in examples (:mod:`nnsos.examples`) both produce a
:class:`Problem`; :func:`run_method` runs the search of the method a name selects and decides its claim in the
one pipeline (:func:`nnsos.check.pipeline.conclude`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from nnsos.analysis.claim import Claim
from nnsos.analysis.methods import METHODS as METHOD_UNITS
from nnsos.analysis.options import Settings, validated
from nnsos.analysis.progress import Progress, ProgressFn
from nnsos.analysis.result import AnalysisResult
from nnsos.check.pipeline import Simulation, conclude
from nnsos.errors import InputError, ProgramTooLarge
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.polynomial import Polynomial

METHODS = tuple(METHOD_UNITS)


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
        The options of every method (:class:`~nnsos.analysis.options.Settings`), e.g.
        ``Settings(global_=GlobalOptions(lyapunov_degree=4))``; a mapping of sections
        (``{"global": {"lyapunov_degree": 4}}``) is validated into one.
    """

    name: str
    loop: NeuralLoop
    method: str = "global"
    region: list[Polynomial] = field(default_factory=list)
    box: tuple[np.ndarray, np.ndarray] | None = None
    settings: Settings = field(default_factory=Settings)
    description: str = ""
    source: dict = field(default_factory=dict)  # {"example": name} or {"file": path}: how to rebuild the loop
    compare: tuple[str, ...] = ()  # further methods run in the same job, summarised under "comparison"
    postprocess: Callable[["Problem", AnalysisResult], dict] | None = None  # problem-specific outputs
    curves: list[tuple[np.ndarray, str]] = field(default_factory=list)  # extra closed curves for the plots
    figures: list[Callable[[Path], Path]] = field(default_factory=list)  # problem-specific figures: out dir -> PNG

    def __post_init__(self) -> None:
        """Validate a mapping of settings sections into :class:`~nnsos.analysis.options.Settings`."""
        if not isinstance(self.settings, Settings):
            self.settings = validated(Settings, self.settings, "settings")

    def plot_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box for plots (default ``[-1, 1]^n``)."""
        if self.box is not None:
            return self.box
        return -np.ones(self.loop.n), np.ones(self.loop.n)


def run_method(problem: Problem, method: str | None = None, solver: str = "clarabel",
               solver_options: dict | None = None, progress: ProgressFn | None = None) -> AnalysisResult:
    """Run one analysis method on a problem: its search builds a claim, the one pipeline decides it.

    Parameters
    ----------
    problem
        The loop and its settings.
    method
        A name of :data:`~nnsos.analysis.methods.METHODS` (default: the problem's).
    solver, solver_options
        Backend name and options (the reductions' conic options are added).
    progress
        Receives the progress events of the search (:mod:`nnsos.analysis.progress`).

    Returns
    -------
    AnalysisResult
        From :func:`~nnsos.check.pipeline.conclude`: ``GAS``/``LAS`` only for a checked claim, else
        ``not_certified`` with the reason (a program refused by the size guard included).
    """
    started = time.perf_counter()
    method = method or problem.method
    unit = METHOD_UNITS.get(method)
    if unit is None:
        raise InputError(f"unknown method {method!r}; choose one of: {', '.join(METHODS)}")
    if unit.needs_region and not problem.region:
        raise InputError(f"method {method!r} needs a region Q (problem entry 'analysis.region')")
    reductions = problem.settings.reductions
    solver_options = {**reductions.solver_kwargs(), **(solver_options or {})}
    opts = problem.settings.for_method(method, problem.region, problem.box)
    # cuts valid on a box of states: only a method that proves its region inside that box may use them
    bounds_box = opts.cuts_box if unit.bounded_cuts else None
    try:
        sets = build_loop_sets(problem.loop, eliminate=reductions.eliminate, bounds_box=bounds_box,
                               **problem.settings.model.model_dump())
    except InputError as exc:
        if bounds_box is None or getattr(opts, "bounds_box", None) is not None:
            raise
        # the box defaulted to the problem's (iqc): a loop without interval bounds gets a reason, not an error
        sets = build_loop_sets(problem.loop, eliminate=reductions.eliminate, **problem.settings.model.model_dump())
        claim = Claim(method, unit.proves or "LAS", sets, failure=f"no local sectors over analysis.box: {exc}")
        claim.extra["options"] = opts.record()
        return conclude(claim, Simulation(opts.samples, opts.steps, opts.seed, problem.box), solver, started)
    bounded = sorted({a.name for a in problem.loop.activations if getattr(a, "domain_bound", None) is not None})
    if bounded:
        # an enclosure valid only for |v| <= B proves nothing where the certified set leaves that domain, and
        # nothing here proves that it does not
        claim = Claim(method, unit.proves or "LAS", sets, failure=f"activations {bounded} are enclosed only on a "
                      "bounded domain (domain_bound); certificates cannot use such enclosures yet")
    else:
        try:
            claim = unit.search(sets, opts, solver, solver_options, progress)
        except ProgramTooLarge as exc:  # the size guard refused a program before building it (nnsos.sos.size)
            claim = Claim(method, unit.proves or "LAS", sets, failure=str(exc), solver_status="too_large",
                          extra={"size": exc.details})
    claim.extra["reductions"] = reductions.to_dict()
    claim.extra["options"] = opts.record()
    return conclude(claim, Simulation(opts.samples, opts.steps, opts.seed, problem.box), solver, started)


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
                solver_options: dict | None = None, progress: ProgressFn | None = None) -> AnalysisResult:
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
            progress(Progress("method", f"comparison: method {other}", {"method": other, "comparison": True}))
        res = run_method(problem, other, solver, solver_options, progress)
        comparison[other] = {"verdict": res.verdict, "reason": res.reason, "timing": res.timing, "sdp": res.sdp,
                             "certified_area_in_box": region_area(problem, res), "details": res.extra.get(other)}
    if comparison:
        result.extra["comparison"] = comparison
    if problem.postprocess is not None:
        result.extra.update(problem.postprocess(problem, result))
    return result
