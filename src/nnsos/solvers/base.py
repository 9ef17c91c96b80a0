"""Solver backends: the common status enum, options, result type, and the registry.

Each backend is a subclass of :class:`Backend` that declares its conventions as class constants (in the
spirit of cvxpy's solver interfaces): ``NAME``, ``REQUIRED_MODULES``, ``PSD_TRIANGLE`` (which triangle and
order the solver's PSD cone uses), ``SQRT2_SCALING``, ``NEEDS_INDEPENDENT_ROWS`` and ``STATUS_MAP`` from
the solver's own status strings to :class:`Status`. Backends import their solver lazily, so a missing
optional solver only matters when it is asked for.
"""
from __future__ import annotations

import enum
import importlib
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from nnsos.errors import SolverUnavailableError
from nnsos.solvers.standard_form import ConicData


class Status(str, enum.Enum):
    """Outcome of a solve, common to all backends."""

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    NUMERICAL_ERROR = "numerical_error"
    TIME_LIMIT = "time_limit"
    ITERATION_LIMIT = "iteration_limit"
    SOLVER_ERROR = "solver_error"
    OUT_OF_MEMORY = "out_of_memory"

    @property
    def has_solution(self) -> bool:
        """Whether a primal point worth checking may come with this status."""
        return self in (Status.OPTIMAL, Status.INACCURATE)


@dataclass
class SolverOptions:
    """Options every backend honours.

    Parameters
    ----------
    time_limit
        Wall-clock limit in seconds (``None``: no limit).
    tol
        Target relative accuracy (feasibility and gap).
    max_iter
        Iteration limit.
    verbose
        Print the solver's own log.
    threads
        Threads for the solver's linear algebra (1 is fastest on small SDPs on 2-core machines).
    term_sparsity
        Let the backend drop Gram entries pinned to zero and exploit the resulting sparsity (Clarabel: its
        chordal decomposition); ``False`` keeps dense Gram blocks.
    second_order
        Hand 2x2 PSD blocks to the solver as second-order cones (Clarabel; the other backends keep PSD blocks).
        Off by default: measured, it saves 0 to 5 % of Clarabel's time per SDP on the examples, whose time goes
        to the large remainder blocks, while the slightly different points change Algorithm 1's path.
    extra
        Backend-specific settings passed through unchanged.
    """

    time_limit: float | None = None
    tol: float = 1e-8
    max_iter: int = 200
    verbose: bool = False
    threads: int = 1
    term_sparsity: bool = True
    second_order: bool = False
    extra: dict = field(default_factory=dict)


@dataclass
class SolverResult:
    """What a backend returns: status, primal point in conic order (or ``None``), and diagnostics."""

    status: Status
    x: np.ndarray | None
    solver: str
    raw_status: str
    solve_seconds: float
    iterations: int = 0
    objective: float | None = None
    message: str = ""


SOLVER_FAILURES: tuple[type[BaseException], ...] = (ArithmeticError, ValueError, RuntimeError, MemoryError)
"""Exceptions by which a solver call reports its own failure."""


def is_solver_failure(exc: BaseException) -> bool:
    """One of :data:`SOLVER_FAILURES`, or a Rust panic surfacing through pyo3 (``PanicException``, which
    derives from ``BaseException``)."""
    return isinstance(exc, SOLVER_FAILURES) or type(exc).__name__ == "PanicException"


def failure_result(solver: str, exc: BaseException) -> SolverResult:
    """The result of a solver call (or of assembly) that failed with ``exc``.

    Allocation failures (NumPy's or SciPy's ``MemoryError``, a solver's "memory allocation ... failed")
    give ``OUT_OF_MEMORY``, other failures ``SOLVER_ERROR``. A Rust allocation failure that *aborts* the
    process (Clarabel: ``memory allocation of N bytes failed``, exit 134) cannot be caught;
    :mod:`nnsos.sos.size` refuses such programs before they are built.
    """
    text = str(exc)
    oom = isinstance(exc, MemoryError) or "memory allocation" in text.lower() or "out of memory" in text.lower()
    status = Status.OUT_OF_MEMORY if oom else Status.SOLVER_ERROR
    return SolverResult(status, None, solver, type(exc).__name__, 0.0,
                        message=f"{type(exc).__name__}: {text}" if text else type(exc).__name__)


class Backend:
    """Base class of solver backends; subclasses implement :meth:`_solve`."""

    NAME: ClassVar[str] = ""
    REQUIRED_MODULES: ClassVar[tuple[str, ...]] = ()
    PSD_TRIANGLE: ClassVar[str] = ""
    SQRT2_SCALING: ClassVar[bool] = True
    NEEDS_INDEPENDENT_ROWS: ClassVar[bool] = False
    STATUS_MAP: ClassVar[dict[str, Status]] = {}

    @classmethod
    def available(cls) -> bool:
        """True when the solver's modules import (and, for commercial solvers, a licence is found)."""
        try:
            for mod in cls.REQUIRED_MODULES:
                importlib.import_module(mod)
        except ImportError:
            return False
        return True

    def solve(self, data: ConicData, options: SolverOptions) -> SolverResult:
        """Solve ``data``; never raises for solver-side failures, which become statuses."""
        if not self.available():
            raise SolverUnavailableError(
                f"solver {self.NAME!r} is not available (needs {', '.join(self.REQUIRED_MODULES)}); "
                f"install it or choose one of: {', '.join(available_backends())}")
        return self.solve_guarded(data, options)

    def solve_guarded(self, data: ConicData, options: SolverOptions) -> SolverResult:
        """:meth:`_solve`, with solver failures turned into statuses (:func:`failure_result`)."""
        try:
            return self._solve(data, options)
        except BaseException as exc:  # noqa: BLE001 - solver failures become statuses, the rest is re-raised
            if not is_solver_failure(exc):
                raise
            return failure_result(self.NAME, exc)

    def map_status(self, raw: str) -> Status:
        """Translate the solver's status string (unknown strings become ``SOLVER_ERROR``)."""
        return self.STATUS_MAP.get(raw, Status.SOLVER_ERROR)

    def _solve(self, data: ConicData, options: SolverOptions) -> SolverResult:
        raise NotImplementedError


_REGISTRY: dict[str, type[Backend]] = {}


def register(cls: type[Backend]) -> type[Backend]:
    """Class decorator adding a backend to the registry under ``cls.NAME``."""
    _REGISTRY[cls.NAME] = cls
    return cls


def _load_builtin() -> None:
    for mod in ("clarabel_backend", "scs_backend", "cvxopt_backend", "mosek_backend", "mock_backend"):
        try:
            importlib.import_module(f"nnsos.solvers.{mod}")
        except ImportError:  # a backend module that is not written yet or cannot be imported
            continue


def backend_names() -> list[str]:
    """Names of all registered backends."""
    _load_builtin()
    return sorted(_REGISTRY)


def available_backends() -> list[str]:
    """Names of the registered backends whose solver is installed (and licensed)."""
    return [n for n in backend_names() if _REGISTRY[n].available()]


def get_backend(name: str) -> Backend:
    """Instantiate a backend by name, with a clear error for unknown names."""
    _load_builtin()
    if name not in _REGISTRY:
        raise SolverUnavailableError(f"unknown solver {name!r}; known solvers: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name]()
