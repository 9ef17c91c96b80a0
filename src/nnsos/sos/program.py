"""SOS programs: decision variables, coefficient-matching constraints, objective.

An :class:`SOSProgram` owns a decision vector ``x`` made of free scalars, non-negative scalars and Gram
blocks. A Gram block is stored as ``svec(Q)``, the convention of the conic standard form
(:mod:`nnsos.solvers.standard_form`). Constraints are coefficient-wise polynomial identities:

* ``add_zero(p)``: every coefficient of the affine polynomial ``p`` vanishes;
* ``add_sos(p, basis)``: ``p = nu^T Q nu`` for a fresh PSD block ``Q`` on ``basis`` (the *remainder* block
  of the identity; the certificate check absorbs the identity's residual in it);
* ``add_nonneg(s)``: a scalar affine expression is non-negative.

:meth:`SOSProgram.to_conic` reduces the program to :class:`~nnsos.solvers.standard_form.ConicData`, and
:meth:`SOSProgram.solve` runs a backend and returns a :class:`~nnsos.sos.solution.SOSSolution`.
"""
from __future__ import annotations

from copy import deepcopy
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np
import scipy.sparse as sp

from nnsos.errors import InputError
from nnsos.poly.affine import AffinePoly, ConstExpr, GramLeaf, GramTimesExpr, LinearLeaf, MulExpr, SumExpr
from nnsos.poly.basis import normalize_basis
from nnsos.poly.batch import CHUNK_ENTRIES, PolyBatch
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.size import SizeGuard
from nnsos.solvers.standard_form import SQRT2, smat, svec_indices


@dataclass(frozen=True)
class GramBlock:
    """A PSD matrix variable ``Q`` on a monomial basis; ``offset`` is the start of ``svec(Q)`` in ``x``."""

    id: int
    name: str
    basis: np.ndarray
    offset: int
    remainder: bool

    @property
    def size(self) -> int:
        """Side length of ``Q``."""
        return self.basis.shape[0]

    @property
    def nsvec(self) -> int:
        """Number of scalars in ``svec(Q)``."""
        return self.size * (self.size + 1) // 2

    def gram(self, x: np.ndarray) -> np.ndarray:
        """``Q`` at the decision vector ``x`` (full symmetric matrix)."""
        return smat(x[self.offset: self.offset + self.nsvec], self.size)


@dataclass(frozen=True)
class Constraint:
    """A recorded constraint.

    ``kind`` is ``"zero"`` (``expr == 0``), ``"sos"`` (``expr == nu^T Q_block nu``) or ``"nonneg"``
    (scalar ``expr >= 0``, passed to the solver as ``expr - slack == 0`` with ``slack >= 0``).
    """

    name: str
    kind: str
    expr: AffinePoly
    block: GramBlock | None = None
    slack: AffinePoly | None = None

    def solver_expr(self, gram_polys: dict[int, AffinePoly]) -> AffinePoly:
        """The affine polynomial whose coefficients the solver must drive to zero."""
        if self.block is not None:  # kind "sos"
            return self.expr - gram_polys[self.block.id]
        if self.slack is not None:  # kind "nonneg"
            return self.expr - self.slack
        return self.expr


@dataclass
class _Var:
    kind: str  # "free" | "nonneg" | "psd"
    start: int
    length: int
    name: str
    side: int = 0  # "psd": the side of its Gram blocks (one block, or a batch of equal blocks)


def svec_terms(basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The monomial ``nu_i nu_j`` and the factor (1 on the diagonal, ``sqrt(2)`` off it) of each ``svec`` entry of a
    Gram block on ``basis``: ``nu^T Q nu = sum_k scale_k svec(Q)_k monos_k``."""
    rows, cols = svec_indices(basis.shape[0])
    return basis[rows] + basis[cols], np.where(rows == cols, 1.0, SQRT2)


def live_rows(q: np.ndarray) -> np.ndarray:
    """Indices of the rows of ``q`` that are not identically zero (a zero row and column add nothing to
    ``nu^T Q nu``, so PSD-ness, margins and the Gram support are decided on the remaining principal sub-matrix)."""
    return np.flatnonzero(np.any(q != 0, axis=1))


@dataclass
class SOSProgram:
    """A sum-of-squares program in ``nvars`` polynomial variables.

    Parameters
    ----------
    nvars
        Number of polynomial variables (the indeterminates of every identity).
    names
        Names of the polynomial variables, for display and export.
    """

    nvars: int
    names: list[str] = field(default_factory=list)
    ndec: int = 0
    variables: list[_Var] = field(default_factory=list)
    blocks: list[GramBlock] = field(default_factory=list)
    constraints: list[Constraint] = field(default_factory=list)
    gram_polys: dict[int, AffinePoly] = field(default_factory=dict)
    objective: AffinePoly | None = None
    sense: str = "min"
    size_guard: SizeGuard = field(default_factory=SizeGuard)

    def __post_init__(self) -> None:
        if not self.names:
            self.names = [f"z{i}" for i in range(self.nvars)]
        if len(self.names) != self.nvars:
            raise InputError(f"SOSProgram: expected {self.nvars} variable names, got {len(self.names)}")

    # ------------------------------------------------------------------ decision variables
    def _new(self, kind: str, length: int, name: str, side: int = 0) -> int:
        start = self.ndec
        self.variables.append(_Var(kind, start, length, name, side))
        self.ndec += length
        return start

    def _const_basis(self) -> np.ndarray:
        return np.zeros((1, self.nvars), dtype=np.int64)

    def scalar(self, name: str = "t", nonneg: bool = False) -> AffinePoly:
        """A scalar decision variable as a constant polynomial (``nonneg``: constrained ``>= 0``)."""
        i = self._new("nonneg" if nonneg else "free", 1, name)
        return AffinePoly.from_leaf(self._const_basis(), np.array([i]), np.array([1.0]), self.ndec,
                                    LinearLeaf(self._const_basis(), np.array([i]), np.array([1.0])))

    def free_poly(self, basis: np.ndarray, name: str = "p", nonneg: bool = False) -> AffinePoly:
        """A polynomial with free (``nonneg``: non-negative) coefficients on ``basis``."""
        basis = normalize_basis(basis)
        start = self._new("nonneg" if nonneg else "free", basis.shape[0], name)
        idx = np.arange(start, start + basis.shape[0])
        ones = np.ones(basis.shape[0])
        return AffinePoly.from_leaf(basis, idx, ones, self.ndec, LinearLeaf(basis, idx, ones))

    def _gram(self, basis: np.ndarray, name: str, remainder: bool) -> tuple[AffinePoly, GramBlock]:
        basis = normalize_basis(basis)
        s = basis.shape[0]
        if s == 0:
            raise InputError(f"Gram block {name!r}: empty monomial basis")
        self.size_guard.add_block(s, name)  # before the block's affine polynomial exists (ProgramTooLarge)
        start = self._new("psd", s * (s + 1) // 2, name, s)
        block = GramBlock(len(self.blocks), name, basis, start, remainder)
        self.blocks.append(block)
        mono, scale = svec_terms(basis)
        idx = np.arange(start, start + scale.size)
        poly = AffinePoly.from_leaf(mono, idx, scale, self.ndec, GramLeaf(basis, block.id))
        self.gram_polys[block.id] = poly
        return poly, block

    def sos_poly(self, basis: np.ndarray, name: str = "sigma") -> tuple[AffinePoly, GramBlock]:
        """An SOS polynomial ``nu^T Q nu`` with ``Q`` PSD on ``basis``; returns the polynomial and its block."""
        return self._gram(basis, name, remainder=False)

    def sos_times_batch(self, basis: np.ndarray, polys: PolyBatch, names: Sequence[str],
                        factors: Sequence[tuple[int, ...]] | None = None) -> AffinePoly:
        """``sum_k sigma_k P_k`` for SOS multipliers ``sigma_k = nu^T Q_k nu`` on one ``basis``, built at once:
        one Gram block per ``P_k`` (named ``names[k]``, contiguous in ``x``), one sparse matrix and one merge
        (no Python loop per multiplier), and one :class:`GramTimesExpr` node for the checks.

        Parameters
        ----------
        basis
            Monomials ``nu`` shared by every multiplier.
        polys
            The fixed polynomials ``P_k``.
        names
            Block names, one per polynomial.
        factors
            Optional hint per polynomial: the indices of the loop inequalities it is the product of.
        """
        basis = normalize_basis(basis)
        s, k = basis.shape[0], len(polys)
        if s == 0 or k == 0 or len(names) != k or (factors is not None and len(factors) != k):
            raise InputError(f"sos_times_batch: {k} polynomials, {len(names)} names, {s} basis monomials")
        self.size_guard.add_blocks(s, names)
        nsvec = s * (s + 1) // 2
        start = self._new("psd", k * nsvec, names[0], s)
        first = len(self.blocks)
        self.blocks.extend(GramBlock(first + i, nm, basis, start + i * nsvec, False) for i, nm in enumerate(names))
        total = self._times_rows(*svec_terms(basis), polys, start)
        expr = GramTimesExpr(basis, polys, tuple(range(first, first + k)),
                             None if factors is None else tuple(tuple(f) for f in factors))
        return AffinePoly(total.exps, total.A, total.b, expr)

    def free_times_batch(self, basis: np.ndarray, polys: Sequence[Polynomial], names: Sequence[str]) -> AffinePoly:
        """``sum_k p_k P_k`` for free multipliers ``p_k`` on one ``basis`` (the equality multipliers
        ``p^{Delta V}_eq``), built at once: one sparse matrix and one merge. The expression keeps one
        ``p_k * P_k`` node per member, as :meth:`free_poly` times ``P_k`` would, so the checks are unchanged."""
        basis = normalize_basis(basis)
        s, k = basis.shape[0], len(polys)
        if s == 0 or k == 0 or len(names) != k:
            raise InputError(f"free_times_batch: {k} polynomials, {len(names)} names, {s} basis monomials")
        start = self.ndec
        for nm in names:  # one named variable per multiplier, contiguous in x
            self._new("free", s, nm)
        ones = np.ones(s)
        total = self._times_rows(basis, ones, PolyBatch.of(list(polys), self.nvars), start)
        expr = SumExpr(tuple(MulExpr(LinearLeaf(basis, np.arange(start + i * s, start + (i + 1) * s), ones), p)
                             for i, p in enumerate(polys)))
        return AffinePoly(total.exps, total.A, total.b, expr)

    def _times_rows(self, monos: np.ndarray, scale: np.ndarray, polys: PolyBatch, start: int) -> AffinePoly:
        """The coefficient data of ``sum_k sum_j scale_j x[start + k m + j] monos_j P_k`` (``m`` monomials per
        member ``k``), built over the terms in chunks so that temporaries stay of bounded size; its expression is a
        placeholder the caller replaces."""
        width, owner, pieces = monos.shape[0], polys.owner, []
        step = max(1, CHUNK_ENTRIES // (width * max(1, self.nvars)))
        for lo in range(0, owner.size, step):
            sl = slice(lo, lo + step)
            exps = (polys.exps[sl].astype(np.int64)[:, None, :] + monos[None, :, :]).reshape(-1, self.nvars)
            col = (start + owner[sl, None] * width + np.arange(width)[None, :]).ravel()
            pieces.append(AffinePoly.from_leaf(exps, col, (polys.coefs[sl, None] * scale[None, :]).ravel(), self.ndec,
                                               ConstExpr(Polynomial.zero(self.nvars))))
        return pieces[0] if len(pieces) == 1 else AffinePoly.sum(pieces)

    # ------------------------------------------------------------------ constraints
    def _check_space(self, expr: AffinePoly, what: str) -> None:
        if expr.nvars != self.nvars:
            raise InputError(f"{what}: expression has {expr.nvars} variables, program has {self.nvars}")

    def add_zero(self, expr: AffinePoly, name: str = "eq") -> None:
        """Require every coefficient of ``expr`` to vanish."""
        self._check_space(expr, name)
        self.constraints.append(Constraint(name, "zero", expr))

    def add_sos(self, expr: AffinePoly, basis: np.ndarray, name: str = "sos") -> GramBlock:
        """Require ``expr = nu^T Q nu`` with a fresh PSD remainder block ``Q`` on ``basis``."""
        self._check_space(expr, name)
        _, block = self._gram(basis, name, remainder=True)
        self.constraints.append(Constraint(name, "sos", expr, block))
        return block

    def add_nonneg(self, expr: AffinePoly, name: str = "ineq") -> None:
        """Require the scalar (constant-polynomial) expression ``expr`` to be non-negative."""
        self._check_space(expr, name)
        if expr.exps.shape[0] and np.any(expr.exps.sum(axis=1) > 0):
            raise InputError(f"{name}: add_nonneg takes a scalar expression; use add_sos for polynomials")
        slack = self.scalar(f"{name}.slack", nonneg=True)
        self.constraints.append(Constraint(name, "nonneg", expr, slack=slack))

    def minimize(self, expr: AffinePoly) -> None:
        """Set a scalar objective to minimise."""
        self.objective, self.sense = expr, "min"

    def maximize(self, expr: AffinePoly) -> None:
        """Set a scalar objective to maximise."""
        self.objective, self.sense = expr, "max"

    def copy(self) -> "SOSProgram":
        """A copy to which decision variables and constraints can be added without changing this program (the
        recorded variables, blocks and constraints are shared: none is changed once added)."""
        return replace(self, names=list(self.names), variables=list(self.variables), blocks=list(self.blocks),
                       constraints=list(self.constraints), gram_polys=dict(self.gram_polys),
                       size_guard=deepcopy(self.size_guard))

    # ------------------------------------------------------------------ reduction
    def equality_rows(self) -> tuple[sp.csr_matrix, np.ndarray, list[tuple[str, int]]]:
        """Stack all coefficient-matching rows as ``A x = b``; also return (constraint, row count) pairs."""
        mats, rhs, sizes = [], [], []
        for con in self.constraints:
            e = con.solver_expr(self.gram_polys)
            a = e.A.copy()
            a.resize((a.shape[0], self.ndec))
            mats.append(a)
            rhs.append(-e.b)
            sizes.append((con.name, a.shape[0]))
        if not mats:
            return sp.csr_matrix((0, self.ndec)), np.zeros(0), sizes
        return sp.vstack(mats).tocsr(), np.concatenate(rhs), sizes

    def objective_vector(self) -> tuple[np.ndarray, float]:
        """``(c, c0)`` of the objective in minimisation form."""
        c = np.zeros(self.ndec)
        c0 = 0.0
        if self.objective is not None:
            a = self.objective.A.toarray().sum(axis=0)
            c[: a.size] = a
            c0 = float(self.objective.b.sum())
            if self.sense == "max":
                c, c0 = -c, -c0
        return c, c0

    def reserve_block(self, side: int, name: str) -> None:
        """Count a Gram block of at most ``side`` monomials that :meth:`add_sos` (or :meth:`sos_poly`) adds
        later under ``name`` -- an identity's remainder, before the identity is formed.

        Raises
        ------
        ProgramTooLarge
            When the estimate with the reserved block exceeds the memory limit (:mod:`nnsos.sos.size`).
        """
        self.size_guard.reserve(side, name)

    def check_size(self) -> dict:
        """The size estimate with the constraint matrix's non-zeros and rows (upper bounds: before the
        Gram polynomials are subtracted); raises ``ProgramTooLarge`` above the limit, else returns it."""
        nnz = rows = 0
        for con in self.constraints:
            nnz += con.expr.A.nnz
            rows += con.expr.exps.shape[0]
            if con.block is not None:
                nnz += self.gram_polys[con.block.id].A.nnz
                rows += self.gram_polys[con.block.id].exps.shape[0]
        self.size_guard.check("before assembly", nnz, rows)
        return self.size_guard.summary(nnz, rows)

    def to_conic(self):
        """Reduce to conic standard form after the final size check; see :func:`nnsos.sos.conic.assemble`."""
        from nnsos.sos.conic import assemble

        self.check_size()
        return assemble(self)

    def solve(self, solver: str = "clarabel", **options):
        """Assemble, presolve, run a backend, and map the answer back; returns an ``SOSSolution``."""
        from nnsos.sos.solution import solve_program

        return solve_program(self, solver, **options)

    def sizes(self) -> dict:
        """SDP size summary: PSD block sizes, equality rows, decision variables."""
        a, _, _ = self.equality_rows()
        return {"psd_blocks": [b.size for b in self.blocks], "n_eq": int(a.shape[0]), "n_vars": int(self.ndec)}
