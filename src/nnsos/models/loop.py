"""Closed loops in neuron form: ``w = phi(C x + D w + b)``, ``x+ = F(x, w)``.

Every loop nnsos analyses is brought into this one form, which the paper reaches by state augmentation and
the implicit-network construction (``eq:ImplicitNN``, Theorem ``thm:RENSemialgebraicSet``):

* ``x`` (``n``) is the (augmented) state;
* ``w`` (``n_w``) are neuron outputs, each ``w_i = phi_i(v_i)`` with pre-activation ``v = C x + D w + b``;
  ``D`` strictly lower triangular gives an explicit (feedforward) evaluation order, any other ``D`` an
  implicit network whose forward pass is solved numerically;
* ``x+ = F(x, w)`` is polynomial in ``[x, w]`` (plants, output layers and REN state updates folded in).

Feedforward controllers on polynomial plants, input saturation, backward-Euler plants and RENs are built
into this form by :mod:`nnsos.models.builders`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nnsos.errors import DimensionError, EquilibriumError, InputError, WellPosednessError, expect_shape
from nnsos.models.activations import Activation
from nnsos.poly.polynomial import Polynomial


@dataclass
class NeuralLoop:
    """A closed loop ``w = phi(C x + D w + b)``, ``x+ = F(x, w)`` (see the module docstring).

    Parameters
    ----------
    C, D, b
        Pre-activation data, shapes ``(n_w, n)``, ``(n_w, n_w)``, ``(n_w,)``.
    activations
        One activation per neuron.
    F
        ``n`` polynomials in ``n + n_w`` variables ``[x, w]``.
    state_names, neuron_names
        Names for reports and certificates.
    relations
        Polynomials in ``[x, w]`` that vanish on the true loop (e.g. ``sin^2 + cos^2 - 1`` of two plant
        neurons); :func:`~nnsos.models.semialgebraic.build_loop_sets` adds them to the equalities ``h``.
    """

    C: np.ndarray
    D: np.ndarray
    b: np.ndarray
    activations: list[Activation]
    F: list[Polynomial]
    state_names: list[str] = field(default_factory=list)
    neuron_names: list[str] = field(default_factory=list)
    name: str = "loop"
    relations: list[Polynomial] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.C = np.atleast_2d(np.asarray(self.C, dtype=float))
        n_w = len(self.activations)
        n = len(self.F)
        if n_w == 0:
            self.C = np.zeros((0, n))
        self.D = np.asarray(self.D, dtype=float).reshape(n_w, n_w)
        self.b = np.asarray(self.b, dtype=float).reshape(-1)
        expect_shape("loop.C", self.C.shape, (n_w, n))
        expect_shape("loop.b", self.b.shape, (n_w,))
        for i, f in enumerate(self.F):
            if f.nvars != n + n_w:
                raise DimensionError(f"loop.F[{i}]: expected a polynomial in {n + n_w} variables [x, w], got {f.nvars}")
        for i, r in enumerate(self.relations):
            if r.nvars != n + n_w:
                raise DimensionError(f"loop.relations[{i}]: expected a polynomial in {n + n_w} variables [x, w], "
                                     f"got {r.nvars}")
        for arr, what in ((self.C, "C"), (self.D, "D"), (self.b, "b")):
            if not np.all(np.isfinite(arr)):
                raise InputError(f"loop.{what}: contains NaN or infinite entries")
        if not self.state_names:
            self.state_names = [f"x{i + 1}" for i in range(n)]
        if not self.neuron_names:
            self.neuron_names = [f"w{i + 1}" for i in range(n_w)]
        expect_shape("loop.state_names", (len(self.state_names),), (n,))
        self.explicit = bool(np.all(np.triu(self.D) == 0))
        if not self.explicit:
            sym = 2 * np.eye(n_w) - self.D - self.D.T
            lam = float(np.linalg.eigvalsh(sym)[0])
            if lam <= 0:
                raise WellPosednessError(
                    f"implicit network is not known to be well posed: 2I - D - D^T has smallest eigenvalue {lam:.3g} "
                    "(must be positive, or D strictly lower triangular)")

    @property
    def n(self) -> int:
        """State dimension."""
        return len(self.F)

    @property
    def n_w(self) -> int:
        """Number of neurons."""
        return len(self.activations)

    # ------------------------------------------------------------------ numerics
    def _phi(self, v: np.ndarray) -> np.ndarray:
        return np.column_stack([a.forward(v[:, i]) for i, a in enumerate(self.activations)]) if self.n_w else v

    def _dphi(self, v: np.ndarray) -> np.ndarray:
        return np.column_stack([a.derivative(v[:, i]) for i, a in enumerate(self.activations)]) if self.n_w else v

    def neurons(self, x: np.ndarray, tol: float = 1e-12, max_iter: int = 100) -> np.ndarray:
        """Neuron outputs ``w`` for a batch of states ``x`` of shape ``(N, n)``.

        Explicit loops are evaluated in order; implicit ones by Newton's method on ``w - phi(C x + D w + b) = 0``
        batched over states (fast for the smooth activations), falling back to the provably convergent
        operator splitting of :class:`~nnsos.models.networks.ImplicitNetwork` when Newton does not converge.
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        n_pts = x.shape[0]
        w = np.zeros((n_pts, self.n_w))
        base = x @ self.C.T + self.b
        if self.explicit:
            for i, act in enumerate(self.activations):
                w[:, i] = act.forward(base[:, i] + w @ self.D[i])
            return w
        eye = np.eye(self.n_w)
        for _ in range(max_iter):
            v = base + w @ self.D.T
            r = w - self._phi(v)
            if np.max(np.abs(r), initial=0.0) <= tol * (1 + np.max(np.abs(w), initial=0.0)):
                return w
            jac = eye[None] - self._dphi(v)[:, :, None] * self.D[None]
            step = np.linalg.solve(jac, r[:, :, None])[:, :, 0]
            w = w - step
        from nnsos.models.networks import ImplicitNetwork

        net = ImplicitNetwork(self.activations, D11=self.D, D12=self.C, D21=np.zeros((1, self.n_w)), b_v=self.b)
        return net.solve(np.zeros((n_pts, 0)), x)

    def F_values(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``F(x, w)`` for batches."""
        xw = np.hstack([x, w])
        return np.column_stack([f(xw) for f in self.F])

    def step(self, x: np.ndarray) -> np.ndarray:
        """One closed-loop step for a batch of states."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        return self.F_values(x, self.neurons(x))

    def simulate(self, x0: np.ndarray, steps: int) -> np.ndarray:
        """Trajectories, shape ``(steps + 1, N, n)``."""
        traj = [np.atleast_2d(np.asarray(x0, dtype=float))]
        for _ in range(steps):
            traj.append(self.step(traj[-1]))
        return np.stack(traj)

    def check_equilibrium(self, tol: float = 1e-9) -> np.ndarray:
        """Neuron values at the origin; raise :class:`EquilibriumError` when ``x+ != 0`` at ``x = 0``."""
        w0 = self.neurons(np.zeros((1, self.n)))[0]
        res = self.F_values(np.zeros((1, self.n)), w0[None])[0]
        if np.max(np.abs(res), initial=0.0) > tol:
            raise EquilibriumError(
                f"the origin is not an equilibrium of the closed loop: x+ at x = 0 is {np.array2string(res, precision=4)} "
                f"(max residual {np.abs(res).max():.3g} > {tol:g}); shift the coordinates or adjust the output bias")
        return w0

    def linearization(self) -> np.ndarray:
        """``A_lin = dF/dx + dF/dw dw/dx`` at the origin (implicit function theorem for implicit nets)."""
        w0 = self.neurons(np.zeros((1, self.n)))[0]
        v0 = self.C @ np.zeros(self.n) + self.D @ w0 + self.b
        s = np.diag(self._dphi(v0[None])[0]) if self.n_w else np.zeros((0, 0))
        dw_dx = np.linalg.solve(np.eye(self.n_w) - s @ self.D, s @ self.C) if self.n_w else np.zeros((0, self.n))
        pt = np.concatenate([np.zeros(self.n), w0])
        jac = np.array([[f.diff(j)(pt) for j in range(self.n + self.n_w)] for f in self.F]).reshape(self.n, -1)
        return jac[:, : self.n] + jac[:, self.n:] @ dw_dx
