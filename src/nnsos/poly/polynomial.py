"""Immutable sparse multivariate polynomials with float coefficients.

A :class:`Polynomial` in ``n`` variables is an exponent matrix ``exps`` of shape ``(m, n)`` and a coefficient
vector ``coefs`` of shape ``(m,)``.

Invariants (checked by the constructor, like DynamicPolynomials.jl's):

* ``exps`` is a non-negative ``int64`` matrix whose rows are pairwise distinct and sorted in graded
  lexicographic (grlex) order: by total degree, then lexicographically with variable 0 most significant;
* every coefficient is finite and non-zero (the zero polynomial has ``m = 0``).

Use :meth:`Polynomial.from_terms` to build a polynomial from arbitrary (unsorted, repeated, zero) terms.
Variable names are not stored here: a polynomial only knows the number of variables; the model layer keeps
the names.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Iterable, Protocol, Sequence, TypeVar, cast

import numpy as np

from nnsos.errors import PolynomialInvariantError

Number = int | float
SORT_CHUNK = 1 << 15
"""Rows packed at once by :func:`_sort_keys`."""


def _sort_keys(exps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(words, degree)``: the rows packed into few ``int64`` words whose lexicographic order is the rows'.

    Exponents are non-negative, so fixed-width bit fields (wide enough for the largest exponent, 62 bits per
    word) preserve the order column by column; equal rows have equal words.
    """
    m, n = exps.shape
    degree = exps.sum(axis=1)
    top = int(exps.max()) if exps.size else 0
    bits = max(1, top.bit_length())
    if n == 0 or exps.min() < 0 or bits > 62:
        return exps.reshape(m, n), degree
    per = 62 // bits
    nwords = -(-n // per)
    shifts = (bits * (per - 1 - np.arange(per))).astype(np.int64)
    words = np.empty((m, nwords), dtype=np.int64)
    for lo in range(0, m, SORT_CHUNK):  # rows in chunks: the temporaries stay a few times one chunk of exps
        rows = exps[lo: lo + SORT_CHUNK]
        padded = np.zeros((rows.shape[0], nwords * per), dtype=np.int64)
        padded[:, :n] = rows
        # the fields of a word do not overlap, so their sum is their bitwise or (vectorised, no column loop)
        words[lo: lo + SORT_CHUNK] = (padded.reshape(rows.shape[0], nwords, per) << shifts).sum(axis=2)
    return words, degree


def _lexsort(words: np.ndarray, degree: np.ndarray) -> np.ndarray:
    return np.lexsort([words[:, j] for j in range(words.shape[1] - 1, -1, -1)] + [degree])


def grlex_order(exps: np.ndarray) -> np.ndarray:
    """Permutation that sorts the rows of ``exps`` in grlex order (degree first, variable 0 most significant)."""
    if exps.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    return _lexsort(*_sort_keys(np.asarray(exps, dtype=np.int64)))


def _grlex_key(exps: np.ndarray) -> np.ndarray | None:
    """One ``int64`` per row whose order is the grlex order of the rows: the degree above the exponents' bit
    fields (variable 0 most significant), or ``None`` when that does not fit in 62 bits (or an exponent is
    negative)."""
    n = exps.shape[1]
    if n == 0 or exps.size == 0:
        return None
    bits = max(1, int(exps.max()).bit_length())
    if bits * n > 56 or int(exps.min()) < 0:  # wide rows (the general path) cost one extra pass here
        return None
    degree = exps.sum(axis=1)
    if bits * n + max(1, int(degree.max()).bit_length()) > 62:
        return None
    return exps @ _field_weights(bits, n) + (degree << (bits * n))


@lru_cache(maxsize=256)
def _field_weights(bits: int, n: int) -> np.ndarray:
    """``2^(bits (n - 1 - j))`` for ``j < n``: the weights of ``n`` fields of ``bits`` bits, variable 0 highest
    (read-only: the array is shared by every call)."""
    weights = np.left_shift(np.int64(1), (bits * (n - 1 - np.arange(n))).astype(np.int64))
    weights.setflags(write=False)
    return weights


def unique_rows(exps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows in grlex order and the inverse map (``exps == uniq[inverse]``); faster than
    ``np.unique(axis=0)``, which compares rows as opaque byte strings."""
    exps = np.asarray(exps, dtype=np.int64)
    m = exps.shape[0]
    if m == 0:
        return exps, np.zeros(0, dtype=np.int64)
    key = _grlex_key(exps)
    first = np.empty(m, dtype=bool)
    first[0] = True
    if key is not None:  # few variables and small exponents: one key per row, one sort
        order = np.argsort(key, kind="stable")
        sk = key[order]
        np.not_equal(sk[1:], sk[:-1], out=first[1:])
    else:
        words, degree = _sort_keys(exps)
        order = _lexsort(words, degree)
        sw = words[order]
        first[1:] = np.any(sw[1:] != sw[:-1], axis=1)
    inverse = np.empty(m, dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    return exps[order[first]], inverse


def combine_terms(exps: np.ndarray, coefs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum coefficients of equal exponent rows, drop zeros, and sort in grlex order."""
    exps = np.asarray(exps, dtype=np.int64)
    coefs = np.asarray(coefs, dtype=np.float64)
    if exps.shape[0] == 0:
        return exps.reshape(0, exps.shape[1] if exps.ndim == 2 else 0), coefs.reshape(0)
    uniq, inverse = unique_rows(exps)
    summed = np.bincount(inverse, weights=coefs, minlength=uniq.shape[0])
    keep = summed != 0.0
    return uniq[keep], summed[keep]


class Polynomial:
    """An immutable sparse polynomial; see the module docstring for the invariants.

    Parameters
    ----------
    exps
        Exponent matrix, shape ``(m, n)``, rows distinct and grlex-sorted.
    coefs
        Coefficients, shape ``(m,)``, finite and non-zero.
    check
        Verify the invariants (default). Internal callers that produce normalised data may skip it.
    """

    __slots__ = ("exps", "coefs")

    def __init__(self, exps: np.ndarray, coefs: np.ndarray, *, check: bool = True) -> None:
        exps = np.asarray(exps, dtype=np.int64)
        coefs = np.asarray(coefs, dtype=np.float64)
        if check:
            _check_invariants(exps, coefs)
        exps.setflags(write=False)
        coefs.setflags(write=False)
        self.exps = exps
        self.coefs = coefs

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_terms(cls, exps: np.ndarray | Sequence[Sequence[int]], coefs: Iterable[Number], nvars: int | None = None) -> "Polynomial":
        """Build a polynomial from arbitrary terms (repeats are summed, zeros dropped, rows sorted)."""
        coefs = np.asarray(list(coefs) if not isinstance(coefs, np.ndarray) else coefs, dtype=np.float64)
        exps = np.asarray(exps, dtype=np.int64)
        if exps.size == 0:
            n = nvars if nvars is not None else (exps.shape[1] if exps.ndim == 2 else 0)
            exps = exps.reshape(0, n)
        if exps.ndim != 2 or exps.shape[0] != coefs.shape[0]:
            raise PolynomialInvariantError(
                f"exponent matrix of shape {exps.shape} does not match {coefs.shape[0]} coefficients")
        if nvars is not None and exps.shape[1] != nvars:
            raise PolynomialInvariantError(f"expected {nvars} variables, got exponent rows of length {exps.shape[1]}")
        if np.any(exps < 0):
            raise PolynomialInvariantError("exponents must be non-negative")
        if not np.all(np.isfinite(coefs)):
            raise PolynomialInvariantError("coefficients must be finite")
        e, c = combine_terms(exps, coefs)
        return cls(e, c, check=False)

    @classmethod
    def from_gram(cls, basis: np.ndarray, q: np.ndarray) -> "Polynomial":
        """``nu^T Q nu`` for the monomials ``nu`` (rows of ``basis``) and a square ``Q`` (any numbers: the checks
        also expand ``|Q|`` and ``Q != 0``)."""
        return cls.from_terms(pair_exponents(basis), np.asarray(q, dtype=np.float64).ravel(), nvars=basis.shape[1])

    @classmethod
    def zero(cls, nvars: int) -> "Polynomial":
        """The zero polynomial in ``nvars`` variables."""
        return cls(np.zeros((0, nvars), dtype=np.int64), np.zeros(0), check=False)

    @classmethod
    def constant(cls, nvars: int, value: Number) -> "Polynomial":
        """The constant polynomial ``value``."""
        if value == 0:
            return cls.zero(nvars)
        return cls(np.zeros((1, nvars), dtype=np.int64), np.array([float(value)]))

    @classmethod
    def variable(cls, nvars: int, index: int) -> "Polynomial":
        """The polynomial ``z_index`` in ``nvars`` variables."""
        if not 0 <= index < nvars:
            raise PolynomialInvariantError(f"variable index {index} out of range for {nvars} variables")
        e = np.zeros((1, nvars), dtype=np.int64)
        e[0, index] = 1
        return cls(e, np.array([1.0]), check=False)

    @classmethod
    def variables(cls, nvars: int) -> list["Polynomial"]:
        """All ``nvars`` coordinate polynomials."""
        return [cls.variable(nvars, i) for i in range(nvars)]

    @classmethod
    def linear(cls, coefs: np.ndarray, const: float = 0.0) -> "Polynomial":
        """The affine polynomial ``coefs @ z + const``."""
        coefs = np.asarray(coefs, dtype=np.float64)
        n = coefs.shape[0]
        exps = np.vstack([np.zeros((1, n), dtype=np.int64), np.eye(n, dtype=np.int64)])
        return cls.from_terms(exps, np.concatenate([[const], coefs]))

    # ------------------------------------------------------------------ properties
    @property
    def nvars(self) -> int:
        """Number of variables."""
        return self.exps.shape[1]

    @property
    def nterms(self) -> int:
        """Number of (non-zero) terms."""
        return self.exps.shape[0]

    @property
    def degree(self) -> int:
        """Total degree; ``-1`` for the zero polynomial."""
        return int(self.exps.sum(axis=1).max()) if self.nterms else -1

    @property
    def min_degree(self) -> int:
        """Smallest total degree of a term; ``-1`` for the zero polynomial."""
        return int(self.exps.sum(axis=1).min()) if self.nterms else -1

    def is_zero(self) -> bool:
        """True for the zero polynomial."""
        return self.nterms == 0

    def coefficient(self, exponent: Sequence[int]) -> float:
        """Coefficient of the monomial with the given exponent (0 when absent)."""
        hit = np.all(self.exps == np.asarray(exponent, dtype=np.int64), axis=1)
        return float(self.coefs[hit][0]) if hit.any() else 0.0

    def max_abs_coef(self) -> float:
        """Largest absolute coefficient (0 for the zero polynomial)."""
        return float(np.abs(self.coefs).max()) if self.nterms else 0.0

    def variables_used(self) -> np.ndarray:
        """Indices of the variables that occur with a positive exponent."""
        return np.flatnonzero(self.exps.sum(axis=0) > 0)

    # ------------------------------------------------------------------ arithmetic
    def _coerce(self, other: "Polynomial | Number") -> "Polynomial":
        if isinstance(other, Polynomial):
            if other.nvars != self.nvars:
                raise PolynomialInvariantError(f"cannot combine polynomials in {self.nvars} and {other.nvars} variables")
            return other
        if isinstance(other, (int, float, np.floating, np.integer)):
            return Polynomial.constant(self.nvars, float(other))
        return NotImplemented

    def __add__(self, other: "Polynomial | Number") -> "Polynomial":
        other = self._coerce(other)
        if other is NotImplemented:
            return NotImplemented
        e, c = combine_terms(np.vstack([self.exps, other.exps]), np.concatenate([self.coefs, other.coefs]))
        return Polynomial(e, c, check=False)

    __radd__ = __add__

    @staticmethod
    def sum_all(polys: Sequence["Polynomial"], nvars: int) -> "Polynomial":
        """The sum of ``polys`` (in ``nvars`` variables) in one merge, not one merge per term."""
        if any(p.nvars != nvars for p in polys):
            raise PolynomialInvariantError(f"cannot add polynomials in {sorted({p.nvars for p in polys})} variables")
        if not polys:
            return Polynomial.zero(nvars)
        e, c = combine_terms(np.vstack([p.exps for p in polys]), np.concatenate([p.coefs for p in polys]))
        return Polynomial(e, c, check=False)

    def __neg__(self) -> "Polynomial":
        return Polynomial(self.exps, -self.coefs, check=False)

    def __sub__(self, other: "Polynomial | Number") -> "Polynomial":
        other = self._coerce(other)
        if other is NotImplemented:
            return NotImplemented
        return self + (-other)

    def __rsub__(self, other: Number) -> "Polynomial":
        return (-self) + other

    def __mul__(self, other: "Polynomial | Number") -> "Polynomial":
        if isinstance(other, (int, float, np.floating, np.integer)):
            if other == 0:
                return Polynomial.zero(self.nvars)
            return Polynomial(self.exps, self.coefs * float(other), check=False)
        other = self._coerce(other)
        if other is NotImplemented:
            return NotImplemented
        if self.nterms == 0 or other.nterms == 0:
            return Polynomial.zero(self.nvars)
        exps = (self.exps[:, None, :] + other.exps[None, :, :]).reshape(-1, self.nvars)
        coefs = (self.coefs[:, None] * other.coefs[None, :]).ravel()
        e, c = combine_terms(exps, coefs)
        return Polynomial(e, c, check=False)

    __rmul__ = __mul__

    def __truediv__(self, other: Number) -> "Polynomial":
        return self * (1.0 / float(other))

    def __pow__(self, k: int) -> "Polynomial":
        if not isinstance(k, (int, np.integer)) or k < 0:
            raise PolynomialInvariantError(f"only non-negative integer powers are supported, got {k!r}")
        result = Polynomial.constant(self.nvars, 1.0)
        base = self
        while k:
            if k & 1:
                result = result * base
            base = base * base
            k >>= 1
        return result

    def abs_coefs(self) -> "Polynomial":
        """The polynomial with every coefficient replaced by its absolute value (for error bounds)."""
        return Polynomial(self.exps, np.abs(self.coefs), check=False)

    # ------------------------------------------------------------------ evaluation
    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Evaluate at a batch of points of shape ``(N, n)`` (or one point of shape ``(n,)``)."""
        pts = np.asarray(points, dtype=np.float64)
        single = pts.ndim == 1
        pts = np.atleast_2d(pts)
        if pts.shape[1] != self.nvars:
            raise PolynomialInvariantError(f"points have {pts.shape[1]} coordinates, polynomial has {self.nvars} variables")
        out = monomial_values(self.exps, pts) @ self.coefs if self.nterms else np.zeros(pts.shape[0])
        return out[0] if single else out

    # ------------------------------------------------------------------ structure changes
    def embed(self, nvars: int, index_map: Sequence[int]) -> "Polynomial":
        """Re-express in ``nvars`` variables, variable ``i`` becoming variable ``index_map[i]``."""
        targets = np.asarray(index_map, dtype=np.int64)
        if targets.shape != (self.nvars,):
            raise PolynomialInvariantError(f"index map needs {self.nvars} entries, got {targets.shape[0]}")
        exps = np.zeros((self.nterms, nvars), dtype=np.int64)
        np.add.at(exps.T, targets, self.exps.T)
        e, c = combine_terms(exps, self.coefs)
        return Polynomial(e, c, check=False)

    def compose(self, subs: Sequence["Polynomial"]) -> "Polynomial":
        """Substitute ``z_i -> subs[i]``; all ``subs`` share one variable space, which the result uses."""
        if len(subs) != self.nvars:
            raise PolynomialInvariantError(f"compose needs {self.nvars} substitutions, got {len(subs)}")
        if not subs:
            raise PolynomialInvariantError("compose of a polynomial in 0 variables needs the target variable count")
        m = subs[0].nvars
        pieces = [img * float(c) for img, c in zip(monomial_images(self.exps, subs, m), self.coefs)]
        if not pieces:
            return Polynomial.zero(m)
        e, c = combine_terms(np.vstack([p.exps for p in pieces]), np.concatenate([p.coefs for p in pieces]))
        return Polynomial(e, c, check=False)

    def diff(self, index: int) -> "Polynomial":
        """Partial derivative with respect to variable ``index``."""
        k = self.exps[:, index]
        keep = k > 0
        exps = self.exps[keep].copy()
        exps[:, index] -= 1
        e, c = combine_terms(exps, self.coefs[keep] * k[keep])
        return Polynomial(e, c, check=False)

    def gradient(self) -> list["Polynomial"]:
        """All first partial derivatives."""
        return [self.diff(i) for i in range(self.nvars)]

    def truncate(self, tol: float) -> "Polynomial":
        """Drop terms with ``|coef| <= tol`` (used for display only, never in a certificate check)."""
        keep = np.abs(self.coefs) > tol
        return Polynomial(self.exps[keep], self.coefs[keep], check=False)

    # ------------------------------------------------------------------ comparisons and display
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Polynomial):
            return NotImplemented
        return (self.exps.shape == other.exps.shape and bool(np.array_equal(self.exps, other.exps))
                and bool(np.array_equal(self.coefs, other.coefs)))

    def __hash__(self) -> int:
        return hash((self.exps.tobytes(), self.coefs.tobytes(), self.nvars))

    def to_string(self, names: Sequence[str] | None = None, precision: int = 6) -> str:
        """Human-readable form, e.g. ``2*x1^2 - 0.5*x1*x2 + 1``."""
        names = list(names) if names is not None else [f"z{i}" for i in range(self.nvars)]
        if self.nterms == 0:
            return "0"
        parts = []
        for row, c in zip(self.exps[::-1], self.coefs[::-1]):
            mono = "*".join(f"{names[j]}^{k}" if k > 1 else names[j] for j, k in enumerate(row) if k)
            coef = f"{c:.{precision}g}"
            parts.append(coef if not mono else (mono if coef == "1" else f"{coef}*{mono}"))
        return " + ".join(parts).replace("+ -", "- ")

    def __repr__(self) -> str:
        return f"Polynomial({self.to_string()})"

    # ------------------------------------------------------------------ serialisation
    def to_dict(self, names: Sequence[str]) -> dict:
        """JSON-ready form ``{"vars", "exponents", "coefficients"}`` (the result.json convention)."""
        return {"vars": list(names), "exponents": self.exps.tolist(), "coefficients": self.coefs.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> "Polynomial":
        """Inverse of :meth:`to_dict`."""
        n = len(data["vars"])
        return cls.from_terms(np.asarray(data["exponents"], dtype=np.int64).reshape(-1, n), data["coefficients"], nvars=n)


def _check_invariants(exps: np.ndarray, coefs: np.ndarray) -> None:
    if exps.ndim != 2:
        raise PolynomialInvariantError(f"exponent matrix must be 2-D, got shape {exps.shape}")
    if coefs.shape != (exps.shape[0],):
        raise PolynomialInvariantError(f"{exps.shape[0]} exponent rows but coefficient vector of shape {coefs.shape}")
    if np.any(exps < 0):
        raise PolynomialInvariantError("exponents must be non-negative")
    if not np.all(np.isfinite(coefs)):
        raise PolynomialInvariantError("coefficients must be finite")
    if np.any(coefs == 0):
        raise PolynomialInvariantError("zero coefficients are not stored; use Polynomial.from_terms")
    if exps.shape[0] > 1:
        order = grlex_order(exps)
        if not np.array_equal(order, np.arange(exps.shape[0])):
            raise PolynomialInvariantError("terms must be sorted in grlex order; use Polynomial.from_terms")
        if np.any(np.all(exps[1:] == exps[:-1], axis=1)):
            raise PolynomialInvariantError("repeated monomials; use Polynomial.from_terms")


def monomial_values(exps: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Matrix ``M[k, i] = prod_j points[k, j] ** exps[i, j]`` of shape ``(N, m)``, by cached integer powers.

    Monomials of many variables usually use few of them: the product then runs over each monomial's ``r``-th
    variable in use (``r`` up to the most any monomial uses), not over every variable."""
    n_pts, n = points.shape
    m = exps.shape[0]
    out = np.ones((m, n_pts))
    if m == 0 or n == 0:
        return out.T
    top = int(exps.max())
    powers = np.ones((top + 1, n, n_pts))
    for k in range(1, top + 1):
        powers[k] = powers[k - 1] * points.T
    rows, cols = np.nonzero(exps)
    rank = np.arange(rows.size) - np.searchsorted(rows, rows)  # position of each entry among its row's
    slots = int(rank.max()) + 1 if rank.size else 0
    var = np.zeros((slots, m), dtype=np.int64)
    power = np.zeros((slots, m), dtype=np.int64)
    var[rank, rows], power[rank, rows] = cols, exps[rows, cols]
    for r in range(slots):
        out *= powers[power[r], var[r]]
    return out.T


class Multiplicative(Protocol):
    """What :func:`monomial_images` multiplies: polynomials, or several on one support
    (:class:`~nnsos.poly.channels.Channels`)."""

    def __mul__(self: M, other: M) -> M: ...


M = TypeVar("M", bound=Multiplicative)


def pair_exponents(basis: np.ndarray) -> np.ndarray:
    """Exponents of the products ``nu_a nu_b`` of the rows of ``basis``, row ``a s + b`` (the entry ``Q[a, b]`` of a
    flattened Gram matrix of side ``s``)."""
    basis = np.asarray(basis, dtype=np.int64)
    s, n = basis.shape
    return (basis[:, None, :] + basis[None, :, :]).reshape(s * s, n)


def monomial_images(exps: np.ndarray, subs: Sequence[M], nvars: int, one: M | None = None) -> list[M]:
    """The products ``prod_j subs[j] ** exps[i, j]`` for every row ``i`` (powers cached per variable); ``one`` is
    the empty product (default: the constant polynomial 1 in ``nvars`` variables)."""
    unit = cast(M, Polynomial.constant(nvars, 1.0)) if one is None else one
    cache: dict[tuple[int, int], M] = {}

    def power(j: int, k: int) -> M:
        if (j, k) not in cache:
            cache[(j, k)] = unit if k == 0 else power(j, k - 1) * subs[j]
        return cache[(j, k)]

    images = []
    for row in exps:
        img = unit
        for j in np.flatnonzero(row):
            img = img * power(int(j), int(row[j]))
        images.append(img)
    return images
