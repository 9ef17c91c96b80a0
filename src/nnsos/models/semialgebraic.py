"""Semialgebraic description of a closed loop: the sets ``K_phi`` and ``K_L`` (eq:SemialgebraicNetworkSet,
eq:SemialgebraicComposedLoopSet), in shifted coordinates, with the preprocessing that keeps the SOS programs
strictly feasible.

From a :class:`~nnsos.models.loop.NeuralLoop` this module builds :class:`LoopSets`:

* variables ``dz = [x, dlambda]``: the state and the lifting variables (non-identity neuron outputs and
  activation auxiliaries) **shifted by their equilibrium values**;
* identity neurons are eliminated: their outputs are affine in the other variables and are substituted;
* ``g(dz) >= 0`` (graph inequalities plus the activations' valid redundant bounds), ``h(dz) = 0`` (graph
  equalities, then the loop's ``relations``, tags ``relation<k>``);
* ``xplus(dz)``: the successor state as polynomials (``x+ - f(x, u) = 0`` is eliminated by substitution);
* ``I0``: the inequalities that vanish at the equilibrium (used by the reduced parameterisation).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nnsos.errors import EquilibriumError, InputError
from nnsos.models.bounds import interval_bounds
from nnsos.models.loop import NeuralLoop
from nnsos.poly.polynomial import Polynomial

ZERO_TOL = 1e-9
SNAP_TOL = 1e-10


def _exact_zero_constant(p: Polynomial, what: str, must_vanish: bool) -> Polynomial:
    """Remove the rounding-level constant term of a polynomial that vanishes at the equilibrium.

    The equilibrium is computed in floating point, so ``h(0)``, ``x+(0)`` and the active ``g_i(0)`` come out
    as ``1e-17`` instead of ``0``; left in, they create monomials no SOS remainder can match.
    """
    c = p.coefficient([0] * p.nvars)
    if must_vanish:
        _vanishing(c, what)
    return p - c if c and abs(c) <= SNAP_TOL else p


def _vanishing(c: float, what: str) -> None:
    """A value that must be 0 at the equilibrium: rounding-level (``SNAP_TOL``) is snapped by the caller, more
    is an ``EquilibriumError``."""
    if abs(c) > SNAP_TOL:
        raise EquilibriumError(f"{what} is {c:.3g} at the equilibrium instead of 0")


def _combination(x_coef: np.ndarray, const: float, weights: np.ndarray, neurons: np.ndarray, w_lin: np.ndarray,
                 w_c: np.ndarray) -> tuple[np.ndarray, float]:
    """``x_coef @ x + const + sum_j weights[j] w_{neurons[j]}`` as a coefficient row over ``dz`` and a constant,
    the neuron outputs ``w = w_lin dz + w_c`` added one by one in order (the rounding of term-by-term
    polynomial sums)."""
    coef = np.zeros(w_lin.shape[1])
    coef[: x_coef.shape[0]] = x_coef
    for wt, j in zip(np.asarray(weights, dtype=float), neurons):
        if wt:
            coef = coef + w_lin[j] * wt
            const = const + w_c[j] * wt
    return coef, const


@dataclass
class LoopSets:
    """Polynomial data of a loop in shifted lifted coordinates ``dz = [x, dlambda]`` (see module docstring)."""

    loop: NeuralLoop
    names: list[str]
    n: int
    xplus: list[Polynomial]
    g: list[Polynomial]
    g_tags: list[str]
    h: list[Polynomial]
    h_tags: list[str]
    lambda0: np.ndarray
    kept_neurons: np.ndarray
    aux_slices: list[slice] = field(default_factory=list)
    valid_box: tuple[np.ndarray, np.ndarray] | None = None
    """Set when ``g`` holds cuts valid only for states in this box: a certificate must prove its region lies
    inside it."""

    @property
    def nz(self) -> int:
        """Number of SOS variables."""
        return len(self.names)

    def I0(self, tol: float = ZERO_TOL) -> list[int]:
        """Indices of inequalities with ``g_i = 0`` at the equilibrium (the paper's ``I_0``)."""
        return [i for i, gi in enumerate(self.g) if abs(gi(np.zeros(self.nz))) <= tol]

    def lift(self, x: np.ndarray) -> np.ndarray:
        """Shifted lifted coordinates ``dz(x)`` for a batch of states (the forward pass)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        w = self.loop.neurons(x)
        v = x @ self.loop.C.T + w @ self.loop.D.T + self.loop.b
        cols = [x, w[:, self.kept_neurons]]
        for i, sl in zip(self.kept_neurons, self.aux_slices):
            if sl.stop > sl.start:
                cols.append(self.loop.activations[i].aux_values(v[:, i]).reshape(x.shape[0], -1))
        z = np.hstack(cols)
        return z - np.concatenate([np.zeros(self.n), self.lambda0])

    def evaluator(self, p: Polynomial, names: list[str]):
        """``x -> p(x, lambda(x))`` for a polynomial in original coordinates (as :meth:`unshift` returns)."""
        if len(names) == self.n:
            return p
        shift = np.concatenate([np.zeros(self.n), self.lambda0])
        return lambda x: p(self.lift(x) + shift)

    def unshift(self, p: Polynomial) -> tuple[Polynomial, list[str]]:
        """A polynomial in ``dz`` in the problem's original coordinates, with its variable names.

        Polynomials of the state alone come back in the state variables; otherwise the lifting variables
        are un-shifted (``lambda = dlambda + lambda0``) and named as in :meth:`lifting_table`.
        """
        states = list(self.loop.state_names)
        if p.nterms == 0 or not np.any(p.exps[:, self.n:]):
            return Polynomial(p.exps[:, : self.n].copy(), p.coefs.copy(), check=False), states
        zv = Polynomial.variables(self.nz)
        shifted = [zv[i] for i in range(self.n)] + [zv[self.n + k] - float(c) for k, c in enumerate(self.lambda0)]
        return p.compose(shifted), states + self.lifting_names()

    def lifting_names(self) -> list[str]:
        """Names of the (un-shifted) lifting variables."""
        return [nm[1:] for nm in self.names[self.n:]]

    def lifting_table(self) -> dict:
        """Names and meaning of the lifting variables, for result.json (``lifting``)."""
        out = {}
        for k, name in enumerate(self.lifting_names()):
            out[name] = {"equilibrium_value": float(self.lambda0[k]),
                         "meaning": "output of neuron " + name.split("_aux")[0] + (" (auxiliary variable)" if "_aux" in name else "")
                         + ", a function of the state through the network's forward pass"}
        return out


def require_unbounded(sets: LoopSets) -> None:
    """Refuse sets whose cuts hold only on a box (``valid_box``): only Algorithm 1 proves its region lies inside."""
    if sets.valid_box is not None:
        raise InputError("these loop sets carry cuts valid only on a box of states (bounds_box); only the sequential "
                         "method proves that its region lies inside that box")


def build_loop_sets(loop: NeuralLoop, redundant: bool = True, normalize: bool = False, eliminate: bool = True,
                    bounds_box: tuple[np.ndarray, np.ndarray] | None = None) -> LoopSets:
    """Build :class:`LoopSets`: eliminate identity neurons, shift to the equilibrium, collect ``g`` and ``h``.

    Parameters
    ----------
    loop
        The closed loop; its origin must be an equilibrium (checked, raises ``EquilibriumError``).
    redundant
        Add the activations' valid redundant inequalities (recommended: keeps SDPs strictly feasible).
    normalize
        Scale every ``g_i`` and ``h_j`` to a largest coefficient of 1 (a positive factor: the same set), so
        that the multipliers of one identity have comparable magnitudes. Off by default: on the MPC example it
        changed neither the certified area nor the solver statuses and cost 15 % more time
        (``bench/mpc_variants.py``).
    eliminate
        Substitute identity neurons out (default); ``False`` keeps them as lifting variables with their
        equality ``w = v`` (the reduction ``eliminate`` of :mod:`nnsos.analysis.reductions` switched off).
    bounds_box
        A box ``(lo, hi)`` of states: bound every pre-activation over it (:func:`~nnsos.models.bounds.interval_bounds`)
        and add each activation's :meth:`~nnsos.models.activations.Activation.cuts` (tags ``...:cut<j>``) to
        ``g``. They hold only inside the box, which is recorded as ``valid_box``.
    """
    w0 = loop.check_equilibrium()
    w0 = np.where(np.abs(w0) <= SNAP_TOL, 0.0, w0)
    n, n_w = loop.n, loop.n_w
    ident = np.array([a.is_identity and eliminate for a in loop.activations], dtype=bool)
    kept = np.flatnonzero(~ident)
    elim = np.flatnonzero(ident)
    v0 = loop.C @ np.zeros(n) + loop.D @ w0 + loop.b
    aux_sizes = [loop.activations[i].n_aux for i in kept]
    aux0 = [loop.activations[i].aux_values(np.array([v0[i]])).reshape(-1) for i in kept]
    n_lam = kept.size + sum(aux_sizes)
    nz = n + n_lam
    zv = Polynomial.variables(nz)
    lambda0 = np.concatenate([w0[kept]] + aux0) if n_lam else np.zeros(0)
    # kept neuron outputs and auxiliaries in terms of dz; every neuron output is affine in dz: w = W dz + w_c
    w_lin, w_c = np.zeros((n_w, nz)), np.zeros(n_w)
    for k, i in enumerate(kept.tolist()):
        w_lin[i, n + k], w_c[i] = 1.0, float(w0[i])
    aux_polys, aux_slices, pos = [], [], int(n + kept.size)
    for k, size in enumerate(aux_sizes):
        aux_polys.append([zv[pos + j] + float(aux0[k][j]) for j in range(size)])
        aux_slices.append(slice(pos - n - kept.size, pos - n - kept.size + size))
        pos += size
    # identity neurons: (I - D_EE) w_E = C_E x + D_EK w_K + b_E
    if elim.size:
        m = np.linalg.inv(np.eye(elim.size) - loop.D[np.ix_(elim, elim)])
        rhs_x = m @ loop.C[elim]
        rhs_k = m @ loop.D[np.ix_(elim, kept)]
        rhs_b = m @ loop.b[elim]
        for r, i in enumerate(elim.tolist()):
            coef, const = _combination(rhs_x[r], float(rhs_b[r]), rhs_k[r], kept, w_lin, w_c)
            _vanishing(const - float(w0[i]), f"identity neuron {loop.neuron_names[i]}")
            w_lin[i], w_c[i] = coef, float(w0[i])
    w_poly = {i: Polynomial.linear(w_lin[i], w_c[i]) for i in range(n_w)}
    x_polys = zv[:n]
    pre = []
    for i in range(n_w):
        feeds = np.flatnonzero(loop.D[i])
        coef, const = _combination(loop.C[i], float(loop.b[i]), loop.D[i, feeds], feeds, w_lin, w_c)
        v0i = 0.0 if abs(v0[i]) <= SNAP_TOL else float(v0[i])
        _vanishing(const - v0i, f"pre-activation of {loop.neuron_names[i]}")
        pre.append(Polynomial.linear(coef, v0i))
    g, g_tags, h, h_tags = [], [], [], []
    bounds = None if bounds_box is None else interval_bounds(loop, *bounds_box)
    for k, i in enumerate(kept.tolist()):
        act = loop.activations[i]
        graph = act.graph(pre[i], w_poly[i], aux_polys[k])
        label = loop.neuron_names[i]
        g += graph.ineq
        g_tags += [f"{label}:{act.name}:g{j}" for j in range(len(graph.ineq))]
        if redundant:
            g += graph.redundant
            g_tags += [f"{label}:{act.name}:bound{j}" for j in range(len(graph.redundant))]
        h += graph.eq
        h_tags += [f"{label}:{act.name}:h{j}" for j in range(len(graph.eq))]
        if bounds is not None:
            cuts = act.cuts(pre[i], w_poly[i], float(bounds[0][i]), float(bounds[1][i]))
            g += cuts
            g_tags += [f"{label}:{act.name}:cut{j}" for j in range(len(cuts))]
    subs = list(x_polys) + [w_poly[i] for i in range(n_w)]
    xplus = [_exact_zero_constant(f.compose(subs), f"x+[{j}]", True) for j, f in enumerate(loop.F)]
    h += [r.compose(subs) for r in loop.relations]
    h_tags += [f"relation{k}" for k in range(len(loop.relations))]
    h = [_exact_zero_constant(p, f"equality {t}", True) for p, t in zip(h, h_tags)]
    g = [_exact_zero_constant(p, f"inequality {t}", False) for p, t in zip(g, g_tags)]
    if normalize:
        g = [p / p.max_abs_coef() if p.nterms else p for p in g]
        h = [p / p.max_abs_coef() if p.nterms else p for p in h]
    names = list(loop.state_names) + [f"d{loop.neuron_names[i]}" for i in kept]
    for k, i in enumerate(kept.tolist()):
        names += [f"d{loop.neuron_names[i]}_aux{j}" for j in range(aux_sizes[k])]
    box = None if bounds_box is None else (np.asarray(bounds_box[0], dtype=float).reshape(-1),
                                           np.asarray(bounds_box[1], dtype=float).reshape(-1))
    return LoopSets(loop, names, n, xplus, g, g_tags, h, h_tags, lambda0, kept, aux_slices, box)


@dataclass
class SuccessorSets:
    """``K_L`` with successor lifting variables: ``xi = [x, dlambda, dlambda+]`` (``eq:SemialgebraicComposedLoopSet``).

    ``g_plus``/``h_plus`` are ``g(zeta+)``/``h(zeta+)`` with ``x+`` substituted; ``to_xi`` embeds polynomials in
    ``dz`` into the ``xi`` space and ``next_subs`` maps ``zeta -> zeta+`` for composing ``V(zeta+)``.
    """

    base: LoopSets
    names: list[str]
    g: list[Polynomial]
    h: list[Polynomial]
    g_plus: list[Polynomial]
    h_plus: list[Polynomial]
    next_subs: list[Polynomial]

    @property
    def nxi(self) -> int:
        """Number of variables of ``xi``."""
        return len(self.names)

    def to_xi(self, p: Polynomial) -> Polynomial:
        """Embed a polynomial in ``dz`` into the ``xi`` space."""
        return p.embed(self.nxi, list(range(p.nvars)))

    def lift(self, x: np.ndarray) -> np.ndarray:
        """``xi(x)`` for a batch of states (forward passes at ``x`` and at ``x+``)."""
        z = self.base.lift(x)
        zp = self.base.lift(self.base.loop.step(x))
        return np.hstack([z, zp[:, self.base.n:]])


def with_successor(sets: LoopSets) -> SuccessorSets:
    """Add successor lifting variables ``dlambda+`` and the constraints ``g(zeta+) >= 0``, ``h(zeta+) = 0``."""
    n, nz = sets.n, sets.nz
    nlam = nz - n
    nxi = nz + nlam
    emb = lambda p: p.embed(nxi, list(range(nz)))  # noqa: E731
    xv = Polynomial.variables(nxi)
    subs = [emb(p) for p in sets.xplus] + xv[nz:]
    g = [emb(p) for p in sets.g]
    h = [emb(p) for p in sets.h]
    g_plus = [p.compose(subs) for p in sets.g]
    h_plus = [p.compose(subs) for p in sets.h]
    names = list(sets.names) + [f"{nm}+" for nm in sets.names[n:]]
    return SuccessorSets(sets, names, g, h, g_plus, h_plus, subs)
