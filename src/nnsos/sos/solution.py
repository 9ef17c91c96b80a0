"""Solving an SOS program end to end and mapping the answer back (the inverse half of the reduction chain).

``solve_program``: program -> :func:`~nnsos.sos.conic.assemble` ->
:func:`~nnsos.solvers.standard_form.presolve` -> backend -> ``PresolveMap.to_full`` -> ``ConicMap.to_program``
-> :class:`SOSSolution`, whose Gram matrices and multiplier polynomials are what the certificate check
(:mod:`nnsos.sos.certificate`) re-examines.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from nnsos.poly.affine import AffinePoly
from nnsos.poly.polynomial import Polynomial
from nnsos.solvers.base import SolverOptions, SolverResult, Status, failure_result, get_backend
from nnsos.solvers.standard_form import PresolveInfeasible, presolve
from nnsos.sos.facial import facial_reduce
from nnsos.sos.program import GramBlock, SOSProgram
from nnsos.sos.refine import refine_free


@dataclass
class SOSSolution:
    """A solved (or failed) SOS program.

    Attributes
    ----------
    status
        Common :class:`~nnsos.solvers.base.Status`.
    x
        Decision vector in program order, or ``None`` when the solver returned no usable point.
    timing
        ``assemble_s``, ``presolve_s``, ``solve_s`` (seconds).
    """

    program: SOSProgram
    status: Status
    x: np.ndarray | None
    result: SolverResult
    timing: dict = field(default_factory=dict)
    presolve_info: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """A primal point is available (status optimal or inaccurate)."""
        return self.x is not None

    @property
    def point(self) -> np.ndarray:
        """The primal point; raises ``ValueError`` when the solver returned none (see :attr:`ok`)."""
        if self.x is None:
            raise ValueError(f"no primal point to read: solver status {self.status.value}")
        return self.x

    def gram(self, block: GramBlock | int) -> np.ndarray:
        """The Gram matrix of a block."""
        blk = self.program.blocks[block] if isinstance(block, int) else block
        return blk.gram(self.point)

    def value(self, expr: AffinePoly) -> Polynomial:
        """Polynomial value of an affine expression at the solution."""
        return expr.value(self.point)

    def scalar(self, expr: AffinePoly) -> float:
        """Value of a scalar expression."""
        return float(expr.value(self.point).coefficient([0] * expr.nvars))


def solve_program(program: SOSProgram, solver: str = "clarabel", **options) -> SOSSolution:
    """Assemble, presolve, solve and invert. Solver failures become statuses, never exceptions."""
    backend = get_backend(solver)
    facial = options.pop("facial_reduction", True)
    opts = options.pop("solver_options", None) or SolverOptions(**options)
    t0 = time.perf_counter()
    try:
        data, cmap = program.to_conic()
        fmap = None
        if facial:
            data, fmap = facial_reduce(data)
        t1 = time.perf_counter()
        reduced, pmap = presolve(data, remove_dependent=backend.NEEDS_INDEPENDENT_ROWS)
    except MemoryError as exc:  # NumPy/SciPy during assembly or presolve: a status, like the solver's own
        res = failure_result(solver, exc)
        return SOSSolution(program, res.status, None, res, {"assemble_s": time.perf_counter() - t0,
                                                            "presolve_s": 0.0, "solve_s": 0.0})
    except PresolveInfeasible as exc:
        res = SolverResult(Status.INFEASIBLE, None, solver, "presolve", 0.0, message=str(exc))
        return SOSSolution(program, res.status, None, res, {"assemble_s": t1 - t0, "presolve_s": 0.0, "solve_s": 0.0})
    t2 = time.perf_counter()
    res = backend.solve(reduced, opts)
    if res.x is not None and not np.all(np.isfinite(res.x)):
        res = SolverResult(Status.NUMERICAL_ERROR, None, res.solver, res.raw_status, res.solve_seconds,
                           res.iterations, None, "solver returned non-finite values")
    t3 = time.perf_counter()
    x = None
    if res.x is not None and res.status.has_solution:
        xc = pmap.to_full(res.x)
        x = cmap.to_program(fmap.to_full(xc) if fmap is not None else xc)
    refine_info: dict = {}
    if x is not None:
        x, refine_info = refine_free(program, x)
    timing = {"assemble_s": t1 - t0, "presolve_s": t2 - t1, "solve_s": t3 - t2, "refine_s": time.perf_counter() - t3}
    info = {"dropped_rows": pmap.dropped_rows, "pinned_free": pmap.pinned_free,
            "dependent_check_skipped": pmap.dependent_check_skipped, "refinement": refine_info,
            "facial_reduction": {"rounds": fmap.rounds, "removed_monomials": fmap.removed_monomials,
                                 "removed_scalars": fmap.removed_scalars} if fmap else None, **reduced.summary()}
    return SOSSolution(program, res.status, x, res, timing, info)
