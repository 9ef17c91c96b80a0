"""What a method claims to have proven, as a value: the one input of the verdict pipeline.

Every method (global, two-step, reduced, sequential) *searches*: it builds and solves SOS programs — one, or many
in line searches and bisections — and proves each candidate with the run's own identity check
(:func:`~nnsos.sos.certificate.check_certificate`) to steer the search. What it hands on is a :class:`Claim`:

* the solved programs behind the verdict (:class:`Proof`), each with the loop data its identities use (the
  constraint polynomials ``g >= 0``, ``h = 0`` and the successor map: the :class:`~nnsos.models.semialgebraic.LoopSets`
  or :class:`~nnsos.models.semialgebraic.SuccessorSets` it was built from);
* which Gram block is ``V`` and which polynomial and level is the region ``{p <= level}``;
* the hypotheses of the method's theorem that are not identities (two-step: ``V(zeta(0)) < gamma``), each with
  whether it holds;
* or, when the search found nothing, the reason (``failure``).

:func:`nnsos.check.pipeline.conclude` then checks, binds, simulates and decides for every method alike; a claim
is never a verdict by itself.
"""
from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field

from nnsos.models.semialgebraic import LoopSets, SuccessorSets
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.certificate import CertificateReport, check_certificate
from nnsos.sos.program import SOSProgram
from nnsos.sos.solution import SOSSolution


@dataclass
class Proof:
    """One solved SOS program behind a claim.

    Attributes
    ----------
    label
        Name of the certificate in ``result.json`` (``decrease``, ``local_sdp``, ``sublevel``, ``sequential``).
    solution
        The solver's answer; its ``program`` holds the identities.
    sets
        The loop data the identities use (``g``, ``h``, successor map), for binding the certificate to the loop;
        ``None`` for a program in the state alone that uses none (the two-step method's sublevel step when ``V``
        depends on ``x`` only).
    report
        The run's own identity check at the solver's point (computed once, by the search or the pipeline).
    """

    label: str
    solution: SOSSolution
    sets: LoopSets | SuccessorSets | None
    report: CertificateReport | None = None

    @property
    def program(self) -> SOSProgram:
        """The solved program."""
        return self.solution.program

    def checked(self) -> CertificateReport | None:
        """The identity check of this proof (``None`` when the solver returned no point)."""
        if self.report is None and self.solution.ok:
            self.report = check_certificate(self.program, self.solution.x)
        return self.report


@dataclass
class Claim:
    """What a method asserts, to be checked and decided by :func:`nnsos.check.pipeline.conclude`.

    Attributes
    ----------
    method
        Method name (``global``, ``local``, ``local-sdp-only``, ``reduced``, ``sequential``).
    verdict
        What the method's theorem gives when every part holds: ``"GAS"`` or ``"LAS"``.
    sets
        The loop sets the method started from (shifted lifted coordinates ``dz = [x, dlambda]``).
    proofs
        The solved programs whose identities, together, are the theorem's hypotheses.
    lyapunov, lyapunov_block
        ``V`` in the coordinates of ``sets`` and ``(proof label, Gram block name)`` of its Gram matrix.
    region, region_level
        The claimed region ``{dz : region(dz) <= region_level}`` (local methods), or ``None``.
    stated_region
        The problem's polynomials ``q_i`` of ``Q = {x : q_i(x) >= 0}`` that the identities use (two-step methods).
    conditions
        Further hypotheses of the theorem as ``(statement, holds)``.
    failure
        Why the search produced nothing to claim (then ``proofs`` may be empty).
    diagnostic
        A reason why the proven identities are, by design, no certificate (``local-sdp-only``).
    summary
        What the search did, put before the verdict's reason (``Algorithm 1 (4 iterations, 40 SDPs)``).
    solver_status, sizes
        Status and sizes of the main program, for the report.
    timing
        Seconds spent by the search: ``build_s``, ``solve_s`` and ``check_s`` (the search's own identity checks),
        summed over all its programs.
    extra
        Method-specific entries for ``result.json``.
    """

    method: str
    verdict: str
    sets: LoopSets
    proofs: list[Proof] = field(default_factory=list)
    lyapunov: Polynomial | None = None
    lyapunov_block: tuple[str, str] | None = None
    region: Polynomial | None = None
    region_level: float | None = None
    stated_region: list[Polynomial] = field(default_factory=list)
    conditions: list[tuple[str, bool]] = field(default_factory=list)
    failure: str | None = None
    diagnostic: str | None = None
    summary: str = ""
    solver_status: str = "none"
    sizes: dict = field(default_factory=dict)
    timing: dict = field(default_factory=lambda: {"build_s": 0.0, "solve_s": 0.0, "check_s": 0.0})
    extra: dict = field(default_factory=dict)

    @property
    def local(self) -> bool:
        """The claim is about a region (``LAS``), not the whole state space."""
        return self.verdict == "LAS"


def size_line(sizes: dict) -> str:
    """A program's size in one line: PSD blocks as a histogram of their sizes (``12 x 5x5, 1 x 20x20``), rows,
    variables (never the per-block list, which has thousands of entries on large networks)."""
    blocks = Counter(int(b) for b in sizes.get("psd_blocks") or [])
    hist = ", ".join(f"{count} x {side}x{side}" for side, count in sorted(blocks.items()))
    return (f"{sum(blocks.values())} PSD blocks ({hist or 'none'}), {sizes.get('n_eq')} rows, "
            f"{sizes.get('n_vars')} variables")


class SearchClock:
    """Adds up build, solve and check seconds over the programs a search solves (``Claim.timing``).

    Each mark charges the time since the previous mark to one category; a solution's ``assemble_s`` (coefficient
    matching into conic form) counts as building.
    """

    def __init__(self) -> None:
        self.spent = {"build_s": 0.0, "solve_s": 0.0, "check_s": 0.0}
        self._start = time.perf_counter()

    def _charge(self, key: str) -> float:
        now = time.perf_counter()
        elapsed, self._start = now - self._start, now
        self.spent[key] += elapsed
        return elapsed

    def built(self) -> None:
        """A program was built since the last mark."""
        self._charge("build_s")

    def solved(self, solution: SOSSolution) -> SOSSolution:
        """A program was solved since the last mark (returns it, for chaining)."""
        elapsed = self._charge("solve_s")
        assemble = min(float(solution.timing.get("assemble_s", 0.0)), elapsed)
        self.spent["solve_s"] -= assemble
        self.spent["build_s"] += assemble
        return solution

    def checked(self) -> None:
        """Identities were checked since the last mark."""
        self._charge("check_s")

    def timing(self) -> dict:
        """``{"build_s", "solve_s", "check_s"}``."""
        return dict(self.spent)
