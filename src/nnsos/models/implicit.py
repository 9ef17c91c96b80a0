"""Implicit networks / RENs, and the per-neuron activation helpers shared with feedforward networks.

:class:`ImplicitNetwork` is the REN of eq:RENdescription (with internal state ``x_phi``); without a state it
is the implicit network eq:ImplicitNN. Its forward pass solves ``w = phi(C1 x_phi + D11 w + D12 x + b_v)``,
which is guaranteed to have a unique solution when ``D11`` is acyclic (strictly lower triangular up to a
permutation: solved exactly, level by level) or when ``2I - D11 B - B D11^T`` is positive definite for
``B = diag(beta)``, ``beta_i`` an upper bound on the slope of the monotone activation ``phi_i`` (Revay et al.,
"Lipschitz bounded equilibrium networks"; ``B = I`` gives the paper's condition ``2I - D11 - D11^T > 0``).
The latter case is solved by Peaceman-Rachford splitting, which converges for every such network; a solve
that misses its tolerance raises :class:`SolveError`.

The helpers :func:`as_array`, :func:`slope_range`, :func:`neuron_activations` and :class:`ActivationBank` are
used by both network kinds. They live here, and :mod:`nnsos.models.networks` (which holds
:class:`~nnsos.models.networks.FeedForward` and re-exports everything public of this module) imports them,
so that the import graph stays acyclic: this module never imports :mod:`nnsos.models.networks`.
"""
from __future__ import annotations

import json
from typing import Any, Sequence

import numpy as np
import scipy.linalg as sla

from nnsos.errors import DimensionError, InputError, NNSOSError, WellPosednessError, expect_shape
from nnsos.models import enclosures  # noqa: F401  (registers "tanh", "softplus", "sigmoid", "arctan", ...)
from nnsos.models.activations import (Activation, Identity, LeakyReLU, ReLU, Saturation, SoftplusApprox,
                                      TanhApprox, make_activation)

ActivationSpec = str | dict | Activation
ActivationSpecs = ActivationSpec | Sequence[ActivationSpec]  # one for all neurons, or one each


class SolveError(NNSOSError, RuntimeError):
    """The forward solve of an implicit network did not reach its tolerance."""


def as_array(name: str, value: object, ndim: int) -> np.ndarray:
    """``value`` copied into a finite float array with ``ndim`` dimensions; errors name the entry."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected an array of numbers, got {type(value).__name__}") from None
    if a.ndim != ndim:
        raise DimensionError(f"{name}: expected a {ndim}-D array, got shape {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        raise InputError(f"{name}[{', '.join(map(str, bad[0]))}]: expected a finite number, got {a[tuple(bad[0])]}")
    return a


def slope_range(act: Activation) -> tuple[float, float] | None:
    """Bounds ``(lo, hi)`` on the slope of ``act``, or ``None`` when unknown."""
    own = getattr(act, "slope_range", None)
    if own is not None:
        return own
    table = {Identity: (1.0, 1.0), ReLU: (0.0, 1.0), Saturation: (0.0, 1.0), SoftplusApprox: (0.0, 1.0)}
    if isinstance(act, LeakyReLU):
        return act.slope, 1.0
    if isinstance(act, TanhApprox):
        return 0.0, act.c_tanh
    return table.get(type(act))


def neuron_activations(name: str, activation: ActivationSpecs, n: int) -> tuple[Activation, ...]:
    """One activation per neuron of ``n``: ``activation`` is one specification for all or a list with one each.

    Errors name the entry as ``{name}.activation`` (wrong count) or ``{name}.<make_activation's message>``.
    """
    # anything but a list or tuple is one specification, which make_activation accepts or rejects
    specs: list[Any] = list(activation) if isinstance(activation, (list, tuple)) else [activation] * n
    if len(specs) != n:
        raise DimensionError(f"{name}.activation: expected {n} activations (one per neuron), got {len(specs)}")
    try:
        return tuple(make_activation(a) for a in specs)
    except InputError as exc:
        raise InputError(f"{name}.{exc}") from None


class ActivationBank:
    """Per-neuron activations applied column-wise to batches ``(N, n)``; equal activations share one call."""

    def __init__(self, activations: Sequence[Activation]) -> None:
        self.activations = tuple(activations)
        groups: dict[tuple, list[int]] = {}
        for i, act in enumerate(self.activations):
            groups.setdefault((type(act), json.dumps(act.params(), sort_keys=True, default=str)), []).append(i)
        self._groups = [(self.activations[idx[0]], np.asarray(idx)) for idx in groups.values()]
        self.aux_offsets = np.cumsum([0] + [a.n_aux for a in self.activations])

    def _map(self, method: str, v: np.ndarray) -> np.ndarray:
        out = np.empty_like(v)
        for act, idx in self._groups:
            out[:, idx] = getattr(act, method)(v[:, idx])
        return out

    def forward(self, v: np.ndarray) -> np.ndarray:
        """Outputs ``phi_i(v[:, i])``."""
        return self._map("forward", v)

    def derivative(self, v: np.ndarray) -> np.ndarray:
        """Slopes ``phi_i'(v[:, i])``."""
        return self._map("derivative", v)

    def aux_values(self, v: np.ndarray) -> np.ndarray:
        """Lifting-variable values, shape ``(N, total n_aux)``, neuron by neuron."""
        out = np.empty((v.shape[0], int(self.aux_offsets[-1])))
        for act, idx in self._groups:
            if act.n_aux:
                vals = act.aux_values(v[:, idx]).reshape(v.shape[0], idx.size, act.n_aux)
                for j, i in enumerate(idx):
                    out[:, self.aux_offsets[i]:self.aux_offsets[i + 1]] = vals[:, j]
        return out


def _levels(D11: np.ndarray) -> list[np.ndarray] | None:
    """Topological levels of the dependency graph ``i <- j`` (``D11[i, j] != 0``); ``None`` if cyclic."""
    dep = D11 != 0
    done = np.zeros(D11.shape[0], dtype=bool)
    levels = []
    while not done.all():
        ready = ~done & ~(dep & ~done[None, :]).any(axis=1)
        if not ready.any():
            return None
        levels.append(np.flatnonzero(ready))
        done |= ready
    return levels


class ImplicitNetwork:
    """REN of eq:RENdescription: ``x_phi+ = A x_phi + B1 w + B2 x + b_x``, ``v = C1 x_phi + D11 w + D12 x + b_v``,
    ``u = C2 x_phi + D21 w + D22 x + b_u``, ``w_i = phi_i(v_i)`` (eq:RENActivationFunction).

    Parameters
    ----------
    activations
        One specification for all ``n_phi`` neurons, or a list with one per neuron.
    D11, D12, D21
        Required, shapes ``(n_phi, n_phi)``, ``(n_phi, n)``, ``(p, n_phi)``.
    D22, A, B1, B2, C1, C2, b_x, b_v, b_u
        Optional (zeros). The state dimension is ``A.shape[0]`` (0 without ``A``: the implicit network
        eq:ImplicitNN).
    tol, max_iter
        Relative residual tolerance and iteration limit of the Peaceman-Rachford solve.

    Raises
    ------
    WellPosednessError
        When neither sufficient condition of the module docstring holds (see :meth:`well_posed`).
    """

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    D11: np.ndarray
    D12: np.ndarray
    D21: np.ndarray
    D22: np.ndarray
    b_x: np.ndarray
    b_v: np.ndarray
    b_u: np.ndarray

    def __init__(self, activations: ActivationSpecs, *, D11: object, D12: object,
                 D21: object, D22: object = None, A: object = None, B1: object = None, B2: object = None,
                 C1: object = None, C2: object = None, b_x: object = None, b_v: object = None, b_u: object = None,
                 tol: float = 1e-12, max_iter: int = 10_000) -> None:
        D11 = as_array("ImplicitNetwork.D11", D11, 2)
        D12 = as_array("ImplicitNetwork.D12", D12, 2)
        D21 = as_array("ImplicitNetwork.D21", D21, 2)
        nphi, n, p = D11.shape[0], D12.shape[1], D21.shape[0]
        nx = 0 if A is None else as_array("ImplicitNetwork.A", A, 2).shape[0]
        shapes = {"A": (nx, nx), "B1": (nx, nphi), "B2": (nx, n), "C1": (nphi, nx), "D11": (nphi, nphi),
                  "D12": (nphi, n), "C2": (p, nx), "D21": (p, nphi), "D22": (p, n)}
        given = {"A": A, "B1": B1, "B2": B2, "C1": C1, "D11": D11, "D12": D12, "C2": C2, "D21": D21, "D22": D22}
        for key, shape in shapes.items():
            value = np.zeros(shape) if given[key] is None else as_array(f"ImplicitNetwork.{key}", given[key], 2)
            expect_shape(f"ImplicitNetwork.{key}", value.shape, shape)
            value.setflags(write=False)
            setattr(self, key, value)
        for key, size, raw in (("b_x", nx, b_x), ("b_v", nphi, b_v), ("b_u", p, b_u)):
            vec = np.zeros(size) if raw is None else as_array(f"ImplicitNetwork.{key}", raw, 1)
            expect_shape(f"ImplicitNetwork.{key}", vec.shape, (size,))
            vec.setflags(write=False)
            setattr(self, key, vec)
        self.bank = ActivationBank(neuron_activations("ImplicitNetwork", activations, nphi))
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.n_states, self.n_neurons, self.n_inputs, self.n_outputs = nx, nphi, n, p
        self._levels = _levels(self.D11)
        if self._levels is not None:
            self._level_banks = [ActivationBank([self.activations[i] for i in idx]) for idx in self._levels]
        self.structure = self.well_posed()

    @property
    def activations(self) -> tuple[Activation, ...]:
        """Per-neuron activations."""
        return self.bank.activations

    @property
    def augmented_state_dim(self) -> int:
        """Dimension of the augmented state ``x~ = [x; x_phi]`` of the closed loop (fig:RENTransformation)."""
        return self.n_inputs + self.n_states

    @property
    def augmented_input_matrix(self) -> np.ndarray:
        """``[D12, C1]``, the map from ``x~ = [x; x_phi]`` into the pre-activations (eq:ImplicitNN)."""
        return np.hstack([self.D12, self.C1])

    def well_posed(self) -> str:
        """Which sufficient condition for a unique solution ``w`` holds.

        Returns
        -------
        str
            ``"explicit"`` (``D11`` acyclic) or ``"monotone"`` (``2I - D11 B - B D11^T > 0`` with ``B`` the
            diagonal of activation slope bounds, or ``B = I`` when all slopes are at most 1).

        Raises
        ------
        WellPosednessError
            With the smallest eigenvalue found, when neither holds.
        """
        if self._levels is not None:
            return "explicit"
        slopes = [slope_range(a) for a in self.activations]
        unknown = [i for i, s in enumerate(slopes) if s is None or s[0] < 0 or s[1] <= 0]
        if unknown:
            raise WellPosednessError(f"implicit network: D11 is cyclic and neurons {unknown} have no known "
                                     "monotone slope bound, so well-posedness cannot be shown")
        beta = np.array([s[1] for s in slopes if s is not None])
        lam_min = -np.inf
        for scale in [beta] + ([np.ones_like(beta)] if np.all(beta <= 1) else []):
            Wt = self.D11 * scale[None, :]
            lam = float(np.linalg.eigvalsh(2 * np.eye(self.n_neurons) - Wt - Wt.T)[0])
            if lam > 1e-9:
                self._scale, self._lam = scale, lam
                self._lu = sla.lu_factor(2 * np.eye(self.n_neurons) - Wt)
                return "monotone"
            lam_min = max(lam_min, lam)
        raise WellPosednessError("implicit network is not shown to be well posed: D11 is cyclic (not strictly "
                                 "lower triangular up to a permutation) and 2I - D11 B - B D11^T (B = diag of "
                                 f"slope bounds {np.round(beta, 6).tolist()}) has min eigenvalue {lam_min:.6g} <= 0")

    def _batches(self, x_phi: object, x: object) -> tuple[np.ndarray, np.ndarray, bool]:
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        x2 = np.atleast_2d(x)
        if x2.ndim != 2 or x2.shape[1] != self.n_inputs:
            raise DimensionError(f"x: expected shape (N, {self.n_inputs}) or ({self.n_inputs},), got {x.shape}")
        xp = np.zeros((x2.shape[0], self.n_states)) if x_phi is None else np.atleast_2d(np.asarray(x_phi, float))
        expect_shape("x_phi", xp.shape, (x2.shape[0], self.n_states))
        return xp, x2, single

    def _solve(self, xp: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(w, v)`` for batches; ``v = C1 x_phi + D11 w + D12 x + b_v``."""
        c = xp @ self.C1.T + x @ self.D12.T + self.b_v
        w = np.zeros_like(c)
        if self._levels is not None:
            for idx, bank in zip(self._levels, self._level_banks):
                w[:, idx] = bank.forward(c[:, idx] + w @ self.D11[idx].T)
            return w, c + w @ self.D11.T
        # Peaceman-Rachford for w~ = w / beta (step 1): 0 in (I - W~) w~ - c + df(w~) with W~ = D11 B,
        # prox_f = phi / beta (slope in [0, 1]) and resolvent (2I - W~)^-1 (x + c) of the affine part
        scale, u, res = self._scale, c.copy(), np.inf
        for _ in range(self.max_iter):
            z = self.bank.forward(u) / scale
            r = 2 * z - u
            u = 2 * sla.lu_solve(self._lu, (r + c).T).T - r
            w = z * scale
            gap = np.abs(w - self.bank.forward(c + w @ self.D11.T)) / (1 + np.abs(w))
            res = float(np.max(gap, initial=0.0))
            if res <= self.tol:
                return w, c + w @ self.D11.T
        raise SolveError(f"implicit network: Peaceman-Rachford solve did not converge in {self.max_iter} "
                         f"iterations (relative residual {res:.3g} > tol {self.tol:.3g}; monotonicity margin "
                         f"{self._lam:.3g}); raise max_iter or check the scaling of D11")

    def solve(self, x_phi: object, x: object) -> np.ndarray:
        """Neuron outputs ``w`` of eq:RENActivationFunction for state ``x_phi`` (``None``: zeros), input ``x``."""
        xp, x2, single = self._batches(x_phi, x)
        w = self._solve(xp, x2)[0]
        return w[0] if single else w

    def pre_activations(self, x_phi: object, x: object) -> np.ndarray:
        """Pre-activations ``v`` at the solution."""
        xp, x2, single = self._batches(x_phi, x)
        v = self._solve(xp, x2)[1]
        return v[0] if single else v

    def step(self, x_phi: object, x: object) -> tuple[np.ndarray, np.ndarray]:
        """``(x_phi+, u)`` of eq:RENSSdescription."""
        xp, x2, single = self._batches(x_phi, x)
        w = self._solve(xp, x2)[0]
        xp_next = xp @ self.A.T + w @ self.B1.T + x2 @ self.B2.T + self.b_x
        u = xp @ self.C2.T + w @ self.D21.T + x2 @ self.D22.T + self.b_u
        return (xp_next[0], u[0]) if single else (xp_next, u)

    def forward(self, x: object) -> np.ndarray:
        """Output ``u`` of a stateless network (eq:ImplicitNN with ``x~ = x``)."""
        if self.n_states:
            raise InputError(f"ImplicitNetwork.forward: the network has {self.n_states} states; use step(x_phi, x)")
        return self.step(None, x)[1]
