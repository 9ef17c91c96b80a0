"""Reference SOS problems, written once and used by the backend, conic and certificate tests.

Each builder returns ``(program, expected)``: an :class:`~nnsos.sos.program.SOSProgram` and an
:class:`Expected` describing what every correct backend must report. ``expected.sound`` is ``True`` when a
correct solve must give a certificate that :func:`~nnsos.sos.certificate.check_certificate` proves,
``False`` when no point may ever be certified (infeasible problems), and ``None`` when soundness is not
asserted: at an optimum the binding Gram matrix is singular, so the margin test cannot pass there (certify
a backed-off value instead, as :func:`lower_bound_certificate` does).

``LIBRARY`` maps a short name to each builder.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.solvers.standard_form import svec
from nnsos.sos.program import SOSProgram


@dataclass
class Expected:
    """What a correct backend reports for a reference problem.

    Attributes
    ----------
    feasible
        Whether the program has a solution.
    sound
        Certificate expectation (see the module docstring).
    value
        Optimal value of the named scalar ``value_of`` (``None``: feasibility problem).
    value_of
        Name under which the problem's ``handles`` hold the scalar expression whose value is ``value``.
    exact_rows
        The certificate depends on ``add_zero`` rows (or rows outside a Gram support), which the checker
        only accepts up to rounding error (a first-order solver might not meet that; SCS does here).
    unbounded
        The objective is unbounded (the program is feasible but has no optimum).
    handles
        Expressions and blocks of the program, by name, for the tests.
    """

    feasible: bool
    sound: bool | None
    value: float | None = None
    value_of: str = "t"
    exact_rows: bool = False
    unbounded: bool = False
    handles: dict = field(default_factory=dict)


def _poly(nvars: int, terms: dict[tuple[int, ...], float]) -> Polynomial:
    return Polynomial.from_terms(np.array(list(terms.keys()), dtype=np.int64).reshape(-1, nvars),
                                 np.array(list(terms.values()), dtype=float), nvars=nvars)


def gram_form(basis: np.ndarray, q: np.ndarray) -> Polynomial:
    """The polynomial ``nu^T Q nu`` on ``basis``."""
    s, n = basis.shape
    return Polynomial.from_terms((basis[:, None, :] + basis[None, :, :]).reshape(s * s, n), q.ravel(), nvars=n)


def x_with_grams(program: SOSProgram, grams: dict[int, np.ndarray], base: np.ndarray | None = None) -> np.ndarray:
    """A decision vector (program order) with the given Gram matrices placed in their blocks."""
    x = np.zeros(program.ndec) if base is None else np.array(base, dtype=float)
    for bid, q in grams.items():
        blk = program.blocks[bid]
        x[blk.offset: blk.offset + blk.nsvec] = svec(q)
    return x


# ------------------------------------------------------------------------------------------ (a) feasible
KNOWN_GRAM_FACTOR = np.array([[1.0, 0.0, 0.5, 0.0, 0.0, 0.0],
                              [0.0, 1.0, 0.0, -0.5, 0.0, 0.0],
                              [0.5, 0.0, 1.0, 0.0, 0.5, 0.0],
                              [0.0, 0.0, 0.0, 1.0, 0.0, 0.5],
                              [0.0, -0.5, 0.0, 0.0, 1.0, 0.0],
                              [0.0, 0.0, 0.5, 0.0, 0.0, 1.0]])


def sos_quartic() -> tuple[SOSProgram, Expected]:
    """A quartic in two variables built as ``nu^T G nu`` with a known positive definite ``G`` (feasible)."""
    basis = monomials(2, 2)  # 1, x, y, x^2, xy, y^2
    g = KNOWN_GRAM_FACTOR @ KNOWN_GRAM_FACTOR.T + 0.1 * np.eye(6)
    p = gram_form(basis, g)
    prog = SOSProgram(2, ["x", "y"])
    blk = prog.add_sos(AffinePoly.from_poly(p), basis, name="quartic")
    return prog, Expected(True, True, handles={"block": blk, "gram": g, "poly": p})


# ------------------------------------------------------------------------------------------ (b) Motzkin
def motzkin() -> tuple[SOSProgram, Expected]:
    """The Motzkin polynomial (non-negative, not SOS) on the basis of degree <= 3: infeasible."""
    p = _poly(2, {(4, 2): 1.0, (2, 4): 1.0, (2, 2): -3.0, (0, 0): 1.0})
    prog = SOSProgram(2, ["x", "y"])
    prog.add_sos(AffinePoly.from_poly(p), monomials(2, 3), name="motzkin")
    return prog, Expected(False, False)


# ------------------------------------------------------------------------------------------ (c) lower bound
LOWER_BOUND_POLY = {(4,): 1.0, (2,): -3.0, (0,): 1.0}
LOWER_BOUND_VALUE = -1.25  # x^4 - 3x^2 + 1 = (x^2 - 3/2)^2 - 5/4


def lower_bound() -> tuple[SOSProgram, Expected]:
    """Maximise ``t`` s.t. ``x^4 - 3x^2 + 1 - t`` is SOS; the optimum is the global minimum ``-5/4``."""
    prog = SOSProgram(1, ["x"])
    t = prog.scalar("t")
    prog.add_sos(AffinePoly.from_poly(_poly(1, LOWER_BOUND_POLY)) - t, monomials(1, 2), name="bound")
    prog.maximize(t)
    return prog, Expected(True, None, LOWER_BOUND_VALUE, handles={"t": t})


def lower_bound_certificate(backoff: float = 1e-3) -> tuple[SOSProgram, Expected]:
    """``x^4 - 3x^2 + 1 - (t* - backoff)`` is SOS: the backed-off bound has a strictly feasible certificate."""
    p = _poly(1, LOWER_BOUND_POLY) - (LOWER_BOUND_VALUE - backoff)
    prog = SOSProgram(1, ["x"])
    prog.add_sos(AffinePoly.from_poly(p), monomials(1, 2), name="bound")
    return prog, Expected(True, True)


# ------------------------------------------------------------------------------------------ (d) scalars
def _nonneg_program() -> tuple[SOSProgram, AffinePoly, AffinePoly]:
    prog = SOSProgram(1, ["x"])
    t = prog.scalar("t")
    s = prog.scalar("s", nonneg=True)
    x2 = _poly(1, {(2,): 1.0})
    p = AffinePoly.from_poly(_poly(1, {(2,): 1.0, (1,): -2.0, (0,): 2.0}))  # (x - 1)^2 + 1
    prog.add_sos(p - t - s * x2, monomials(1, 1), name="shifted")  # (1-s) x^2 - 2x + (2-t)
    prog.add_nonneg(t - 0.5, name="t_lower")
    prog.add_nonneg(0.5 - s, name="s_upper")
    return prog, t, s


def nonneg_feasibility() -> tuple[SOSProgram, Expected]:
    """A non-negative scalar ``s``, a free ``t`` and two scalar inequalities; strictly feasible, no objective."""
    prog, t, s = _nonneg_program()
    return prog, Expected(True, True, handles={"t": t, "s": s})


NONNEG_OPT_VALUE = 4.0 - 2.0 * np.sqrt(2.0)  # at s = 1 - 1/sqrt(2), t = 2 - sqrt(2)


def nonneg_optimum() -> tuple[SOSProgram, Expected]:
    """Maximise ``t + 2 s`` over the set of :func:`nonneg_feasibility`: value ``4 - 2 sqrt(2)``."""
    prog, t, s = _nonneg_program()
    obj = t + s * 2.0
    prog.maximize(obj)
    return prog, Expected(True, None, NONNEG_OPT_VALUE, "objective", handles={"objective": obj, "t": t, "s": s})


# ------------------------------------------------------------------------------------------ (e) dependent rows
def dependent_rows() -> tuple[SOSProgram, Expected]:
    """The same zero identity ``q = (x^2 + 1)^2 + x^2`` added twice (duplicate rows), and ``q`` SOS."""
    prog = SOSProgram(1, ["x"])
    q = prog.free_poly(monomials(1, 4), name="q")
    target = _poly(1, {(4,): 1.0, (2,): 3.0, (0,): 1.0})
    prog.add_zero(q - target, name="match")
    prog.add_zero(q - target, name="match_again")
    prog.add_sos(q, monomials(1, 2), name="q_sos")
    return prog, Expected(True, True, exact_rows=True, handles={"q": q, "duplicate_rows": 5})


# ------------------------------------------------------------------------------------------ (f) infeasible
def infeasible() -> tuple[SOSProgram, Expected]:
    """``x^2 - 1`` is SOS on ``[1, x]``: infeasible (the constant coefficient would be a negative square)."""
    prog = SOSProgram(1, ["x"])
    prog.add_sos(AffinePoly.from_poly(_poly(1, {(2,): 1.0, (0,): -1.0})), monomials(1, 1), name="neg")
    return prog, Expected(False, False)


# ------------------------------------------------------------------------------------------ (g) unbounded
def unbounded() -> tuple[SOSProgram, Expected]:
    """Maximise ``t`` s.t. ``(1 + t) x^2`` is SOS: feasible for every ``t >= -1``, so unbounded."""
    prog = SOSProgram(1, ["x"])
    t = prog.scalar("t")
    x2 = _poly(1, {(2,): 1.0})
    prog.add_sos(t * x2 + x2, monomials(1, 1, 1), name="scaled")
    prog.maximize(t)
    return prog, Expected(True, None, unbounded=True, handles={"t": t})


# ------------------------------------------------------------------------------------------ sized problems
def random_sos(nvars: int = 4, half_degree: int = 3, seed: int = 0) -> tuple[SOSProgram, Expected]:
    """A random positive definite Gram form on all monomials of degree <= ``half_degree`` (feasible).

    With the defaults the Gram block has side 35 and there are 210 coefficient rows: small enough for the
    test suite, large enough that a tiny time limit stops an interior-point solver early.
    """
    basis = monomials(nvars, half_degree)
    rng = np.random.default_rng(seed)
    f = rng.standard_normal((basis.shape[0], basis.shape[0]))
    g = f @ f.T / basis.shape[0] + 0.5 * np.eye(basis.shape[0])
    prog = SOSProgram(nvars)
    blk = prog.add_sos(AffinePoly.from_poly(gram_form(basis, g)), basis, name="random")
    return prog, Expected(True, True, handles={"block": blk, "gram": g})


LIBRARY: dict[str, Callable[[], tuple[SOSProgram, Expected]]] = {
    "sos_quartic": sos_quartic,
    "motzkin": motzkin,
    "lower_bound": lower_bound,
    "lower_bound_certificate": lower_bound_certificate,
    "nonneg_feasibility": nonneg_feasibility,
    "nonneg_optimum": nonneg_optimum,
    "dependent_rows": dependent_rows,
    "infeasible": infeasible,
    "unbounded": unbounded,
}
"""Every reference problem by name (the sized :func:`random_sos` is kept out: tests call it directly)."""
