"""A mock backend with preset answers, for testing the logic around solvers without running one.

:class:`MockBackend` (registered as ``"mock"``) returns whatever its *responder* returns: a callable
``(data, options) -> SolverResult``. A responder is set per instance (``MockBackend(responder)``) or for the
class, which is what ``get_backend("mock")`` and ``SOSProgram.solve(solver="mock")`` see::

    with MockBackend.preset(status_only(Status.INFEASIBLE)):
        sol = prog.solve(solver="mock")

The factories below build responders for the usual failure modes: every non-optimal status
(:func:`status_only`), a point full of NaNs (:func:`nan_x`), a given point in conic order (:func:`fixed_x`)
and a real solver's answer passed through a corrupting transform (:func:`delegate`, with
:func:`perturb` and :func:`negate_gram_diagonal`).

The class is only :meth:`~MockBackend.available` while a class-level responder is preset, so that
``available_backends()`` does not offer it to code that iterates over real solvers. The module is not in
the fixed import list of :func:`nnsos.solvers.base._load_builtin`; importing it registers the backend.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, ClassVar, Iterator

import numpy as np

from nnsos.solvers.base import Backend, SolverOptions, SolverResult, Status, get_backend, register
from nnsos.solvers.standard_form import ConicData

Responder = Callable[[ConicData, SolverOptions], SolverResult]
Transform = Callable[[ConicData, np.ndarray], np.ndarray]


@register
class MockBackend(Backend):
    """Backend returning a preset :class:`~nnsos.solvers.base.SolverResult`.

    Parameters
    ----------
    responder
        Instance-level answer; when ``None`` the class-level :attr:`responder` is used.
    """

    NAME = "mock"
    REQUIRED_MODULES = ()
    PSD_TRIANGLE = "upper, column-major"
    SQRT2_SCALING = True
    NEEDS_INDEPENDENT_ROWS = False
    STATUS_MAP = {s.value: s for s in Status}

    responder: ClassVar[Responder | None] = None
    """Class-level answer used by instances created without one (e.g. by ``get_backend``)."""

    last_data: ClassVar[ConicData | None] = None
    """The conic data of the most recent call, for building points in conic order."""

    def __init__(self, responder: Responder | None = None) -> None:
        self._responder = responder

    @classmethod
    def available(cls) -> bool:
        """True while a class-level responder is preset (see :meth:`preset`)."""
        return cls.responder is not None

    @classmethod
    @contextmanager
    def preset(cls, responder: Responder) -> Iterator[type["MockBackend"]]:
        """Context manager installing ``responder`` as the class-level answer, restoring the old one after."""
        old = cls.responder
        cls.responder = staticmethod(responder)
        try:
            yield cls
        finally:
            cls.responder = old

    def solve(self, data: ConicData, options: SolverOptions) -> SolverResult:
        """Like :meth:`Backend.solve`; an instance responder makes the backend available."""
        if self._responder is None:
            return super().solve(data, options)
        return self.solve_guarded(data, options)

    def _solve(self, data: ConicData, options: SolverOptions) -> SolverResult:
        type(self).last_data = data
        responder = self._responder if self._responder is not None else type(self).responder
        if responder is None:
            return SolverResult(Status.SOLVER_ERROR, None, self.NAME, "no preset", 0.0,
                                message="mock backend has no preset answer")
        return responder(data, options)


# ------------------------------------------------------------------------------------------ responders
def status_only(status: Status, raw: str | None = None, x: np.ndarray | None = None) -> Responder:
    """Answer ``status`` with no point (or with ``x`` in conic order, if given)."""
    def respond(data: ConicData, options: SolverOptions) -> SolverResult:
        pt = None if x is None else _checked(data, x)
        return SolverResult(status, pt, MockBackend.NAME, raw or status.value, 0.0)
    return respond


def fixed_x(x: np.ndarray, status: Status = Status.OPTIMAL) -> Responder:
    """Answer ``status`` with the given point ``x`` (conic order, length ``data.n``)."""
    return status_only(status, x=np.asarray(x, dtype=float))


def nan_x(status: Status = Status.OPTIMAL) -> Responder:
    """Answer ``status`` with a point made entirely of NaNs."""
    def respond(data: ConicData, options: SolverOptions) -> SolverResult:
        return SolverResult(status, np.full(data.n, np.nan), MockBackend.NAME, "nan", 0.0)
    return respond


def delegate(solver: str = "clarabel", transform: Transform | None = None,
             status: Status | None = None) -> Responder:
    """Solve with a real backend, then corrupt its point with ``transform`` and/or override its status."""
    def respond(data: ConicData, options: SolverOptions) -> SolverResult:
        res = get_backend(solver).solve(data, options)
        x = res.x
        if x is not None and transform is not None:
            x = transform(data, np.array(x, dtype=float))
        return SolverResult(status or res.status, x, MockBackend.NAME, f"{solver}:{res.raw_status}",
                            res.solve_seconds, res.iterations, res.objective, res.message)
    return respond


# ------------------------------------------------------------------------------------------ transforms
def perturb(index: int, delta: float) -> Transform:
    """Add ``delta`` to entry ``index`` of the conic point (negative indices count from the end)."""
    def apply(data: ConicData, x: np.ndarray) -> np.ndarray:
        x = x.copy()
        x[index] += delta
        return x
    return apply


def negate_gram_diagonal(block: int = 0, entry: int = 0) -> Transform:
    """Make diagonal ``entry`` of PSD block ``block`` negative (``-(|v| + 1)``): a wrong-sign Gram matrix."""
    def apply(data: ConicData, x: np.ndarray) -> np.ndarray:
        x = x.copy()
        pos = data.psd_slices()[block].start + entry * (entry + 1) // 2 + entry
        x[pos] = -(abs(x[pos]) + 1.0)
        return x
    return apply


def _checked(data: ConicData, x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape != (data.n,):
        raise ValueError(f"mock point has shape {x.shape}, the conic data has {data.n} variables")
    return x
