"""The identity half of ``nnsos check``: each serialized identity rebuilt and proven, independently of the run.

Nothing here uses :class:`~nnsos.sos.program.SOSProgram`, :class:`~nnsos.poly.affine.AffinePoly` or
:mod:`nnsos.sos.certificate`. From a certificate (:mod:`nnsos.check.serialize`) each identity is rebuilt with
plain :class:`~nnsos.poly.polynomial.Polynomial` arithmetic by a small evaluator over the dictionaries, which
also sums, per monomial, the magnitudes of all contributions and counts them (``K``), for the rounding-error
bound ``gamma_{K + 64} * |contributions|``. The soundness rule is the one of :mod:`nnsos.sos.certificate`,
re-implemented:

1. every Gram matrix inside an identity (``V``'s, the multipliers', one by one or in ``gram_times`` families, and
   fixed multipliers' ``fixed:<name>``) must be symmetric and *proven* PSD, ``lambda_min(Q) - eig_err(Q) >= 0``
   with ``eig_err(Q) = 2 s eps ||Q||_F`` (here and for remainders, ``lambda_min`` of the rows that are not
   identically zero: zero rows add nothing to ``nu^T Q nu``). Unlike the run's check, no lifting ``Q + t I`` is
   attempted: a multiplier that is not proven PSD makes its identity unsound. Decision values marked non-negative
   must be ``>= 0`` (no clipping either);
2. SOS identity ``p = nu^T Q nu``: the residual on monomials outside the remainder's Gram support must be
   within the rounding bound; inside, ``r = nu^T R nu`` (each coefficient plus its bound placed on one pair,
   diagonal preferred) and the identity is sound iff ``lambda_min(Q) - eig_err(Q) > ||R||_F``;
3. ``zero`` identities vanish up to the bound; ``nonneg`` scalars are at least the bound.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

from nnsos.errors import InputError
from nnsos.poly.batch import PolyBatch
from nnsos.poly.channels import gram_modes
from nnsos.poly.polynomial import Polynomial

EPS = float(np.finfo(float).eps)
DEPTH = 64  # rounding allowance per product chain, added to the number of contributions (as in the run's check)


class Unsound(Exception):
    """A number that makes an identity unsound (non-finite, asymmetric Gram, ...); not an input error."""


# ------------------------------------------------------------------------------------------- parsing
def read_floats(value, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"result.json: {where}: expected numbers") from None
    if not np.all(np.isfinite(arr)):
        raise Unsound(f"{where}: non-finite number")
    return arr


def _exps(value, nvars: int, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.int64).reshape(-1, nvars)
    except (TypeError, ValueError):
        raise InputError(f"result.json: {where}: expected rows of {nvars} non-negative integer exponents") from None
    if np.any(arr < 0):
        raise InputError(f"result.json: {where}: negative exponent")
    return arr


def read_poly(d: dict, where: str) -> Polynomial:
    n = int(d["nvars"])
    return Polynomial.from_terms(_exps(d["exponents"], n, where), read_floats(d["coefficients"], where), nvars=n)


def read_batch(d: dict, where: str) -> PolyBatch:
    """A polynomial batch ``{"nvars", "offsets", "monomials", "index", "coefficients"}`` (polynomial ``k`` is the
    terms ``offsets[k]:offsets[k+1]``, term ``t`` is ``coefficients[t]`` times monomial ``monomials[index[t]]``),
    each polynomial's terms normalised as :func:`read_poly` does."""
    n = int(d["nvars"])
    table, coefs = _exps(d["monomials"], n, f"{where}.monomials"), read_floats(d["coefficients"], where)
    index, offsets = np.asarray(d["index"], dtype=np.int64), np.asarray(d["offsets"], dtype=np.int64)
    if offsets.ndim != 1 or offsets.size < 1 or offsets[0] != 0 or np.any(np.diff(offsets) < 0) or (
            offsets[-1] != coefs.size or index.shape != coefs.shape or np.any(index < 0) or np.any(index >= len(table))):
        raise InputError(f"result.json: {where}: offsets, index, monomials and coefficients do not match")
    return PolyBatch.from_terms(n, index, coefs, np.repeat(np.arange(offsets.size - 1), np.diff(offsets)),
                                offsets.size - 1, table=table)


def read_gram(d: dict, nvars: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    basis = _exps(d["basis"], nvars, f"{where}.basis")
    q = read_floats(d["Q"], f"{where}.Q")
    if q.shape != (basis.shape[0], basis.shape[0]):
        raise InputError(f"result.json: {where}.Q: expected shape {(basis.shape[0],) * 2}, got {q.shape}")
    asym = float(np.abs(q - q.T).max(initial=0.0))
    if asym > 0:
        raise Unsound(f"{where}: Gram matrix is not symmetric (asymmetry {asym:.3g})")
    return basis, q


def _eig_err(q: np.ndarray) -> float:
    return 2.0 * q.shape[0] * EPS * float(np.linalg.norm(q))


def _live_min_eig(q: np.ndarray) -> tuple[np.ndarray, float]:
    """Rows of ``q`` that are not identically zero, and the smallest eigenvalue of that principal sub-matrix
    (zero rows and columns add nothing to ``nu^T Q nu``; ``Q`` is PSD iff the rest is)."""
    live = np.flatnonzero(np.any(q != 0, axis=1))
    return live, float(np.linalg.eigvalsh(q[np.ix_(live, live)])[0]) if live.size else 0.0


def _proven_psd(qs: Sequence[np.ndarray] | np.ndarray) -> tuple[list[float], list[bool]]:
    """Per Gram matrix, the smallest eigenvalue of its live rows and whether ``lambda_min - eig_err >= 0``
    (matrices without zero rows in one batched ``eigvalsh`` per size, the others one by one)."""
    lams, proven = [0.0] * len(qs), [True] * len(qs)
    by_size: dict[int, list[int]] = {}
    for i, q in enumerate(qs):
        if np.all(np.any(q != 0, axis=1)):
            by_size.setdefault(q.shape[0], []).append(i)
        else:
            live, lam = _live_min_eig(q)
            lams[i], proven[i] = lam, not (live.size and lam - _eig_err(q) < 0)
    for s, idx in by_size.items():
        stack = np.stack([qs[i] for i in idx])
        mins = np.linalg.eigvalsh(stack)[:, 0]
        errs = 2.0 * s * EPS * np.linalg.norm(stack.reshape(len(idx), -1), axis=1)
        for i, lam, err in zip(idx, mins, errs):
            lams[i], proven[i] = float(lam), bool(lam - err >= 0)
    return lams, proven


def _ones(p: Polynomial) -> Polynomial:
    """Every coefficient replaced by 1 (for counting contributions)."""
    return Polynomial(p.exps, np.ones(p.nterms), check=False)


def _gamma(k: float) -> float:
    k = k + DEPTH
    return k * EPS / (1 - k * EPS)


# ------------------------------------------------------------------------------------------- evaluator
def _triple(polys: Iterable[Polynomial]) -> tuple[Polynomial, Polynomial, Polynomial]:
    """The (value, magnitudes, counts) triple from an iterable of exactly three polynomials."""
    v, m, k = polys
    return v, m, k


def tree_value(node: dict, nvars: int, where: str = "certificate") -> Polynomial:
    """The polynomial a serialized expression tree stands for, rebuilt with plain arithmetic.

    Raises
    ------
    Unsound
        A number in it makes it unusable (non-finite values, an asymmetric Gram matrix).
    """
    return _Evaluator(nvars, where).run(node)[0]


class _Evaluator:
    """Rebuilds one identity as (value, magnitudes, counts) polynomials; records Gram leaves and signs."""

    def __init__(self, nvars: int, where: str) -> None:
        self.nvars, self.where = nvars, where
        self.grams: list[tuple[str, np.ndarray, np.ndarray]] = []
        self.batches: list[tuple[list[str], np.ndarray]] = []
        self.negative_values: list[str] = []

    def run(self, node: dict) -> tuple[Polynomial, Polynomial, Polynomial]:
        op = node["op"]
        if op == "const":
            p = read_poly(node["poly"], f"{self.where}.const")
            return p, p.abs_coefs(), _ones(p)
        if op == "linear":
            basis = _exps(node["exponents"], self.nvars, f"{self.where}.linear")
            scale, vals = read_floats(node["scale"], self.where), read_floats(node["values"], self.where)
            nonneg = np.asarray(node["nonneg"], dtype=bool)
            if np.any(vals[nonneg] < 0):
                self.negative_values.append(f"{','.join(node.get('vars', []))} = {vals[nonneg].min():.3g}")
            c = scale * vals
            return _triple(Polynomial.from_terms(basis, v, nvars=self.nvars) for v in (c, np.abs(c), (c != 0) * 1.0))
        if op == "gram":
            g = node["gram"]
            basis, q = read_gram(g, self.nvars, f"{self.where}.gram[{g.get('block')}]")
            self.grams.append((str(g.get("block")), basis, q))
            return gram_modes(basis, q)
        if op == "gram_times":  # sum_k (nu^T Q_k nu) P_k, vectorised over k
            where = f"{self.where}.gram_times"
            basis = _exps(node["basis"], self.nvars, f"{where}.basis")
            q = read_floats(node["Q"], f"{where}.Q")
            polys = read_batch(node["polys"], f"{where}.polys")
            blocks = [str(b) for b in node["blocks"]]
            s, count = basis.shape[0], len(polys)
            if q.shape != (count, s, s) or len(blocks) != count or polys.nvars != self.nvars:
                raise InputError(f"result.json: {where}: expected {count} Gram matrices {s}x{s}, {count} block names and "
                                 f"polynomials in {self.nvars} variables")
            asym = float(np.abs(q - q.transpose(0, 2, 1)).max(initial=0.0))
            if asym > 0:
                raise Unsound(f"{where}: Gram matrix is not symmetric (asymmetry {asym:.3g})")
            self.batches.append((blocks, q))
            return (polys.gram_times(basis, q), polys.with_coefs(np.abs(polys.coefs)).gram_times(basis, np.abs(q)),
                    polys.with_coefs(np.ones(polys.coefs.size)).gram_times(basis, (q != 0) * 1.0))
        if op == "sum":
            parts = [self.run(t) for t in node["terms"]]
            return _triple(Polynomial.sum_all([p[i] for p in parts], self.nvars) for i in range(3))
        if op == "scale":
            f = float(read_floats(node["factor"], self.where))
            v, m, k = self.run(node["term"])
            return v * f, m * abs(f), k * float(f != 0)
        if op == "mul":
            p = read_poly(node["poly"], f"{self.where}.mul")
            v, m, k = self.run(node["term"])
            return v * p, m * p.abs_coefs(), k * _ones(p)
        if op == "product":  # a fixed factor times a term: both trees are rebuilt, their grams checked
            (v1, m1, k1), (v2, m2, k2) = self.run(node["factor"]), self.run(node["term"])
            return v1 * v2, m1 * m2, k1 * k2
        if op == "compose":
            subs = [read_poly(s, f"{self.where}.compose") for s in node["subs"]]
            v, m, k = self.run(node["term"])
            return v.compose(subs), m.compose([s.abs_coefs() for s in subs]), k.compose([_ones(s) for s in subs])
        if op == "functional":  # sum_k w_k * (coefficient of z^{e_k} in term), a constant
            v, m, k = self.run(node["term"])
            exps = _exps(node["exponents"], v.nvars, f"{self.where}.functional")
            w = read_floats(node["weights"], f"{self.where}.functional")
            sums = [float(np.dot(ww, [p.coefficient(e) for e in exps])) for p, ww in ((v, w), (m, np.abs(w)), (k, w != 0))]
            return _triple(Polynomial.constant(self.nvars, c) for c in sums)
        raise InputError(f"result.json: {self.where}: unknown expression node {op!r}")


def _coef_map(p: Polynomial) -> dict[tuple, float]:
    return {tuple(int(k) for k in e): float(c) for e, c in zip(p.exps, p.coefs)}


def _residual_norm(basis: np.ndarray, mags: dict[tuple, float]) -> float:
    """``||R||_F`` for ``R`` placing each magnitude on one basis pair (diagonal first, else split in two)."""
    s = basis.shape[0]
    place: dict[tuple, tuple[int, int]] = {}
    for i in range(s):
        place.setdefault(tuple(int(k) for k in 2 * basis[i]), (i, i))
    for i in range(s):
        for j in range(i + 1, s):
            place.setdefault(tuple(int(k) for k in basis[i] + basis[j]), (i, j))
    r = np.zeros((s, s))
    for mono, m in mags.items():
        i, j = place[mono]
        if i == j:
            r[i, i] += m
        else:
            r[i, j] += m / 2
            r[j, i] += m / 2
    return float(np.linalg.norm(r))


def check_identity(con: dict, nvars: int, label: str) -> dict:
    """Re-check one serialized constraint; returns residual_max, gram_min_eig, margin_needed, sound, reason."""
    name = str(con.get("name"))
    out = {"certificate": label, "name": name, "kind": con.get("kind"), "sound": False, "residual_max": None,
           "rounding_bound": None, "gram_min_eig": None, "margin_needed": None, "multiplier_min_eig": None,
           "reason": ""}
    where = f"certificate.{label}.{name}"
    try:
        ev = _Evaluator(nvars, where)
        value, mag, count = ev.run(con["expr"])
        problems = list(f"decision value {v} must be non-negative" for v in ev.negative_values)
        for names, qs in [([b for b, _, _ in ev.grams], [q for _, _, q in ev.grams])] + ev.batches:
            for block, lam, proven in zip(names, *_proven_psd(qs)):
                out["multiplier_min_eig"] = lam if out["multiplier_min_eig"] is None else min(out["multiplier_min_eig"], lam)
                if not proven:
                    problems.append(f"Gram matrix {block} is not proven PSD (min eigenvalue {lam:.3g}; no lifting is tried)")
        if con["kind"] == "sos":
            basis, q = read_gram(con["remainder"], nvars, f"{where}.remainder")
            q_value, q_mag, q_count = gram_modes(basis, q)
            value, mag, count = value - q_value, mag + q_mag, count + q_count
        counts = _coef_map(count)
        eta = 2.0 ** -1074  # products below the normal range have an absolute, not a relative, error
        resid = _coef_map(value)
        bound = {e: _gamma(counts.get(e, 0.0)) * c + (counts.get(e, 0.0) + 1) * DEPTH * eta
                 for e, c in _coef_map(mag).items()}
        out["residual_max"] = max((abs(c) for c in resid.values()), default=0.0)
        out["rounding_bound"] = max(bound.values(), default=0.0)
        if any(e not in bound for e in resid):
            problems.append("residual on a monomial without contributions")
        elif con["kind"] == "sos":
            live, lam = _live_min_eig(q)  # the margin lives on the rows of the remainder that are not zero
            support = {tuple(int(k) for k in bi + bj) for bi in basis[live] for bj in basis[live]}
            outside = max((abs(resid.get(e, 0.0)) - b for e, b in bound.items() if e not in support), default=-1.0)
            need = _residual_norm(basis[live], {e: abs(resid.get(e, 0.0)) + b for e, b in bound.items() if e in support})
            out.update(gram_min_eig=lam, margin_needed=need + _eig_err(q))
            if outside > 0:
                problems.append("residual outside the Gram support of the remainder exceeds the rounding bound")
            elif not lam - _eig_err(q) > need:
                problems.append(f"remainder min eigenvalue {lam:.3g} does not cover the residual bound "
                                f"{need + _eig_err(q):.3g}")
        elif con["kind"] == "zero":
            if any(abs(c) > bound[e] for e, c in resid.items()):
                problems.append("identity residual exceeds the rounding bound")
        elif con["kind"] == "nonneg":
            zero = (0,) * nvars
            off = any(e != zero and abs(c) > bound[e] for e, c in resid.items())
            if off or resid.get(zero, 0.0) < bound.get(zero, 0.0):
                problems.append(f"scalar inequality not proven (value {resid.get(zero, 0.0):.3g})")
        else:
            raise InputError(f"result.json: {where}: unknown constraint kind {con['kind']!r}")
        out["sound"], out["reason"] = not problems, "; ".join(problems)
    except Unsound as exc:
        out["reason"] = str(exc)
    except InputError:
        raise
    except (KeyError, TypeError, IndexError, ValueError, AttributeError) as exc:
        raise InputError(f"result.json: {where}: malformed entry ({type(exc).__name__}: {exc})") from None
    return out
