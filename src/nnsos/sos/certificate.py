"""Independent re-check of an SOS certificate (never repairs it).

For a decision vector ``x`` returned by a solver, :func:`check_certificate` rebuilds every identity of the
program with plain :class:`~nnsos.poly.polynomial.Polynomial` arithmetic from the construction trees (not
from the sparse matrices the solver saw) and decides whether the numbers *prove* the identities:

1. **Multiplier blocks** (Gram blocks that are not an identity's remainder) must be PSD. A block whose
   computed smallest eigenvalue is below the eigenvalue error bound ``delta = 2 s eps ||Q||_F`` is lifted to
   ``Q + t I`` with ``t = 2 delta - lambda_min``, which is provably PSD (with room for a later re-check); the
   lift changes the identities and so enters their residuals below. Non-negative scalars are likewise raised
   to 0. Each lift is reported. Fixed Gram matrices in the trees (multipliers frozen at an earlier program's
   proven point, :class:`~nnsos.poly.affine.FixedGramLeaf`) are never lifted: each must be proven PSD as given.
2. **Residual.** For an SOS identity ``p(x) = nu^T Q nu`` the residual ``r = p - nu^T Q nu`` is computed
   together with, per monomial, the sum of the magnitudes of all contributions and their number ``K``,
   which bound the rounding error of the computation by ``gamma_{K + 64} * |contributions|`` plus
   ``(K + 1) 64 eta`` for products that fall below the normal range (``eta = 2^-1074``, the smallest
   subnormal: relative bounds fail there). The magnitudes are those of every product the check itself sums,
   never of a sum computed before (so contributions that cancel exactly still count); a fixed polynomial that
   was composed with ``x+`` must therefore enter the program as the composition of its construction tree
   (:meth:`~nnsos.poly.affine.AffinePoly.compose`), not as the already-composed result. A residual larger than
   this bound is real: e.g. a ``1e-30`` linear coefficient left in ``V`` where ``(I - A^T) b = 0`` forces
   ``b = 0`` is a defect of that point (the refinement snaps such values to zero), not rounding.
3. **Confinement and margin.** Residual on monomials outside ``{nu_i nu_j}`` cannot be covered by a PSD
   margin: it must vanish up to that rounding bound (a residual of rounding size there is accepted as
   rounding: the one tolerance of the check, stated here on purpose). Inside, ``r = nu^T R nu`` for a matrix
   ``R`` built by placing each coefficient on one pair ``(i, j)``; the identity is *sound* when
   ``lambda_min(Q) - eig_err(Q) > ||R||_F >= ||R||_2``, since then ``p = nu^T (Q + R) nu`` with ``Q + R`` PSD.
4. Zero identities must vanish up to rounding, each monomial within its own bound; scalar inequalities must
   hold with the rounding bound.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from nnsos.poly.affine import Expr, FixedGramLeaf, GramTimesExpr
from nnsos.poly.basis import contains_rows, gram_support, values_on
from nnsos.poly.channels import evaluate_modes, gram_modes
from nnsos.poly.polynomial import Polynomial, pair_exponents, unique_rows
from nnsos.solvers.standard_form import svec_indices
from nnsos.sos.program import SOSProgram, live_rows

EPS = float(np.finfo(float).eps)
DEPTH = 64  # allowance for the multiplications along one product chain (degree, compositions)
ETA = 2.0 ** -1074  # the smallest subnormal: twice the absolute error of one product below the normal range


def _gamma(k: np.ndarray | float) -> np.ndarray | float:
    k = np.asarray(k, dtype=float) + DEPTH
    return k * EPS / (1 - k * EPS)


def rounding_bound(magnitude: np.ndarray | float, count: np.ndarray | float) -> np.ndarray:
    """Bound on the rounding error of a sum of ``count`` products whose magnitudes sum to ``magnitude``:
    ``gamma_{K + DEPTH} |contributions| + (K + 1) DEPTH eta`` where ``K > 0`` (0 without contributions)."""
    k = np.asarray(count, dtype=float)
    return _gamma(k) * np.asarray(magnitude, dtype=float) + np.where(k > 0, (k + 1) * DEPTH * ETA, 0.0)


def _bound(abs_poly: Polynomial, count_poly: Polynomial, exps: np.ndarray) -> np.ndarray:
    """:func:`rounding_bound` on the rows ``exps``."""
    return rounding_bound(_coefs_on(abs_poly, exps), _coefs_on(count_poly, exps))


@dataclass
class IdentityCheck:
    """Check of one constraint."""

    name: str
    kind: str
    sound: bool
    residual_max: float
    rounding_bound: float
    outside_support_max: float = 0.0
    gram_min_eig: float | None = None
    margin_needed: float | None = None
    reason: str = ""


@dataclass
class CertificateReport:
    """Outcome of :func:`check_certificate`; ``sound`` only if every identity is proven."""

    sound: bool
    residual_max: float
    gram_min_eig: float | None
    identities: list[IdentityCheck] = field(default_factory=list)
    multiplier_min_eig: float | None = None
    lifts: dict[str, float] = field(default_factory=dict)
    reason: str = ""

    def to_dict(self) -> dict:
        """JSON-ready summary."""
        d = asdict(self)
        d["identities"] = [asdict(i) for i in self.identities]
        return d


def _eig_err(q: np.ndarray) -> float:
    return 2.0 * q.shape[0] * EPS * float(np.linalg.norm(q))


def _min_eig(q: np.ndarray) -> float:
    live = live_rows(q)
    return float(np.linalg.eigvalsh(q[np.ix_(live, live)])[0]) if live.size else 0.0


def _lifted_values(program: SOSProgram, x: np.ndarray) -> tuple[np.ndarray, dict[int, np.ndarray], dict[str, float], float | None]:
    """Decision values with multiplier blocks made provably PSD and non-negative scalars clipped."""
    x = x.copy()
    lifts: dict[str, float] = {}
    grams: dict[int, np.ndarray] = {}
    mult_min = None
    for var in program.variables:
        if var.kind == "nonneg":
            seg = x[var.start: var.start + var.length]
            if np.any(seg < 0):
                lifts[var.name] = float(-seg.min())
                x[var.start: var.start + var.length] = np.maximum(seg, 0.0)
    mults = [blk for blk in program.blocks if not blk.remainder]
    for side in sorted({blk.size for blk in mults}):  # the multipliers of one size in one batched eigvalsh
        group = [blk for blk in mults if blk.size == side]
        qs = np.stack([blk.gram(x) for blk in group])
        live = np.any(qs != 0, axis=2)
        lams = np.linalg.eigvalsh(qs)[:, 0]
        for i in np.flatnonzero(~live.all(axis=1)):  # zero rows add nothing: the live sub-matrix decides
            lams[i] = _min_eig(qs[i])
        deltas = 2.0 * side * EPS * np.linalg.norm(qs.reshape(len(group), -1), axis=1)
        mult_min = min([float(lams.min())] + ([] if mult_min is None else [mult_min]))
        rows, cols = svec_indices(side)
        diag = np.flatnonzero(rows == cols)  # svec keeps diagonal entries unscaled: x matches q exactly
        for i in np.flatnonzero(live.any(axis=1) & (lams < deltas)):
            # to twice the bound: the lifted matrix stays provably PSD when it is checked again (Algorithm 1
            # freezes it into problem B, nnsos check re-proves it)
            blk, t = group[i], 2.0 * deltas[i] - lams[i]
            qs[i][live[i], live[i]] += t
            lifts[blk.name] = lifts.get(blk.name, 0.0) + t
            x[blk.offset + diag[live[i]]] += t
        grams.update((blk.id, q) for blk, q in zip(group, qs))
    grams.update((blk.id, blk.gram(x)) for blk in program.blocks if blk.remainder)
    return x, grams, lifts, mult_min


def proven_point(program: SOSProgram, x: np.ndarray) -> np.ndarray:
    """The decision vector :func:`check_certificate` proves things about: non-negative scalars clipped at 0 and
    multiplier Gram blocks lifted by their reported shifts. Values handed on (e.g. Algorithm 1's fixed
    multipliers) must come from this point, not from the solver's, so that they are provably non-negative."""
    return _lifted_values(program, np.asarray(x, dtype=float))[0]


def _residual_matrix(basis: np.ndarray, exps: np.ndarray, mags: np.ndarray) -> np.ndarray:
    """Symmetric ``R`` with ``nu^T R nu`` having coefficient magnitudes ``mags`` on ``exps`` (diagonal first)."""
    s, n = basis.shape
    r = np.zeros((s, s))
    pair_exps = pair_exponents(basis)
    ii, jj = np.divmod(np.arange(s * s), s)
    upper = ii <= jj
    pair_exps, ii, jj = pair_exps[upper], ii[upper], jj[upper]
    order = np.argsort(ii != jj, kind="stable")  # prefer diagonal placements
    pair_exps, ii, jj = pair_exps[order], ii[order], jj[order]
    ids = unique_rows(np.vstack([pair_exps, np.asarray(exps, dtype=np.int64).reshape(-1, n)]))[1]
    known, first = np.unique(ids[: pair_exps.shape[0]], return_index=True)  # each monomial's first placement
    at = np.minimum(np.searchsorted(known, ids[pair_exps.shape[0]:]), known.size - 1)
    if np.any(known[at] != ids[pair_exps.shape[0]:]):
        raise ValueError("residual monomial outside the Gram support of the basis")
    i, j = ii[first[at]], jj[first[at]]
    mags = np.asarray(mags, dtype=float)
    diag = i == j
    np.add.at(r, (i[diag], i[diag]), mags[diag])
    np.add.at(r, (i[~diag], j[~diag]), mags[~diag] / 2)
    np.add.at(r, (j[~diag], i[~diag]), mags[~diag] / 2)
    return r


def check_certificate(program: SOSProgram, x: np.ndarray | None) -> CertificateReport:
    """Re-check all identities of ``program`` at decision vector ``x``; see the module docstring."""
    if x is None or not np.all(np.isfinite(x)):
        return CertificateReport(False, float("inf"), None, reason="no finite solution to check")
    xl, grams, lifts, mult_min = _lifted_values(program, np.asarray(x, dtype=float))
    provider = grams.__getitem__
    checks: list[IdentityCheck] = []
    for con in program.constraints:
        value, absval, count = evaluate_modes(con.expr.expr, xl, provider).columns()
        if con.block is not None:  # kind "sos"
            blk = con.block
            q = grams[blk.id]
            q_value, q_abs, q_count = gram_modes(blk.basis, q)
            resid, total, counts = value - q_value, absval + q_abs, count + q_count
            checks.append(_check_sos(con.name, blk.basis, q, resid, total, counts))
        elif con.kind == "nonneg":
            zero = np.zeros((1, program.nvars), dtype=np.int64)
            v = value.coefficient(zero[0])
            bound = float(_bound(absval, count, zero)[0])
            ok = v >= bound
            checks.append(IdentityCheck(con.name, "nonneg", ok, 0.0, bound,
                                        reason="" if ok else f"scalar inequality violated: value {v:.3g}"))
        else:  # every monomial against its own bound (a large bound elsewhere covers nothing here)
            bounds = _bound(absval, count, absval.exps)
            excess = np.abs(_coefs_on(value, absval.exps)) - bounds
            rmax, bound = value.max_abs_coef(), float(bounds.max(initial=0.0))
            ok = not np.any(excess > 0) and bool(np.all(contains_rows(absval.exps, value.exps)))
            why = "" if ok else f"identity residual {rmax:.3g} exceeds its rounding bound"
            checks.append(IdentityCheck(con.name, "zero", ok, rmax, bound, reason=why))
    for con, chk in zip(program.constraints, checks):
        unproven = [leaf.name for leaf in fixed_grams(con.expr.expr) if _min_eig(leaf.q) - _eig_err(leaf.q) < 0]
        if unproven:  # fixed multipliers are never lifted: they must be PSD as given
            why = f"fixed Gram matrices {unproven} are not proven PSD"
            chk.sound, chk.reason = False, f"{chk.reason}; {why}" if chk.reason else why
    sos_eigs = [c.gram_min_eig for c in checks if c.gram_min_eig is not None]
    bad = [c for c in checks if not c.sound]
    reason = "; ".join(f"{c.name}: {c.reason}" for c in bad[:3])
    return CertificateReport(not bad, max((c.residual_max for c in checks), default=0.0),
                             min(sos_eigs) if sos_eigs else None, checks, mult_min, lifts, reason)


def fixed_grams(expr: Expr) -> list[FixedGramLeaf]:
    """The fixed Gram leaves in a construction tree (multipliers frozen at an earlier proven point)."""
    out, stack = [], [expr]
    while stack:
        e = stack.pop()
        if isinstance(e, FixedGramLeaf):
            out.append(e)
        if isinstance(e, GramTimesExpr) and e.fixed is not None:
            out += [FixedGramLeaf(e.basis, q, nm) for q, nm in zip(e.fixed, e.names)]
        stack.extend(getattr(e, "terms", ()))
        stack.extend(getattr(e, name) for name in ("term", "factor") if hasattr(e, name))
    return out


def _check_sos(name: str, basis: np.ndarray, q: np.ndarray, resid: Polynomial, total: Polynomial,
               counts: Polynomial) -> IdentityCheck:
    """Confinement and PSD-margin test for one SOS identity (on the monomials whose Gram rows are live)."""
    live = live_rows(q)
    basis, q = basis[live], q[np.ix_(live, live)]
    bound_all = _bound(total, counts, total.exps)
    support = gram_support(basis)
    # every monomial that received any contribution may carry rounding error
    inside_total = contains_rows(support, total.exps)
    r_at_total = _coefs_on(resid, total.exps)
    extra = ~contains_rows(total.exps, resid.exps)  # residual terms without contributions (cannot happen)
    outside = np.abs(r_at_total[~inside_total]) - bound_all[~inside_total]
    out_max = float(np.abs(r_at_total[~inside_total]).max(initial=0.0))
    lam = float(np.linalg.eigvalsh(q)[0]) if q.size else 0.0
    rmax = resid.max_abs_coef()
    if np.any(outside > 0) or np.any(extra):
        return IdentityCheck(name, "sos", False, rmax, float(bound_all.max(initial=0.0)), out_max, lam, None,
                             f"residual {out_max:.3g} on monomials outside the Gram support of the remainder")
    mags = np.abs(r_at_total[inside_total]) + bound_all[inside_total]
    rmat = _residual_matrix(basis, total.exps[inside_total], mags)
    need = float(np.linalg.norm(rmat)) + _eig_err(q)
    ok = lam > need
    reason = "" if ok else f"remainder Gram min eigenvalue {lam:.3g} does not cover residual bound {need:.3g}"
    return IdentityCheck(name, "sos", ok, rmax, float(bound_all.max(initial=0.0)), out_max, lam, need, reason)


def _coefs_on(poly: Polynomial, exps: np.ndarray) -> np.ndarray:
    """Coefficients of ``poly`` on the rows ``exps`` (0 where absent), vectorised."""
    return values_on(poly.exps, poly.coefs, exps)
