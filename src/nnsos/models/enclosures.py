"""Semialgebraic mimics of the logistic function and arctan, and provable enclosures of true smooth activations.

Two kinds of activations live here (see section "Expanded Set of Semialgebraic Activation Functions" of the
paper):

* **Mimics** (exact semialgebraic graphs, like ``eq:tanhSAapprox``): ``sigmoid_approx`` is
  ``(1 + lambda_tanh(v / 2)) / 2`` and ``arctan_approx`` is ``(pi/2) lambda_tanh(v)``, where
  ``lambda_tanh(u) = c u / sqrt(1 + (c u)^2)``. Both are the family ``alpha + beta lambda_tanh(gamma v)``.
* **Constant-Delta enclosures of the true functions** ``tanh_delta``, ``softplus_delta``, ``sigmoid_delta`` and
  ``arctan_delta`` (the paper's remark after ``eq:tanhSAapprox``): ``y = approx(v) + delta`` with one lifting
  variable ``delta`` per neuron, ``delta^2 <= Delta``, and the approximation's exact graph written in
  ``y' = y - delta``. For tanh this is ``v (y - delta) >= 0, delta^2 <= Delta, (y - delta)^2 (1 + (c v)^2) =
  (c v)^2``. They **cannot prove asymptotic stability**: the enclosure does not vanish at the equilibrium (at
  ``v = v0`` it admits every output within ``sqrt(Delta)`` of ``f(v0)``). The default enclosures of the true
  functions, named ``tanh``, ``softplus``, ``sigmoid`` and ``arctan``, are exact at the equilibrium; they live in
  :mod:`nnsos.models.smooth`, which this module imports so that importing it registers both kinds.

``Delta`` is made provably valid by :func:`~nnsos.models.error_bounds.sup_error_bound` (see
:mod:`nnsos.models.error_bounds`, which also holds :func:`~nnsos.models.error_bounds.minimax_c`). It needs, for each pair ``f, approx`` below, that ``f'`` and ``approx'`` are monotone on
each side of 0 and a bound on ``|f - approx|`` beyond a point (the ``tail`` methods); the class docstrings
say why these hold.

With ``domain_bound = B`` the grid ends at ``B``, ``Delta`` is smaller, and the graph gets the extra inequality
``B^2 - v^2 >= 0``: the set then encloses the true graph *restricted to* ``|v| <= B``, which is only sound in
an analysis whose region keeps the pre-activation within ``B`` (``domain_bound`` tells the analysis layer).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.special import expit

from nnsos.errors import InputError
from nnsos.models.activations import Activation, ActivationGraph, SoftplusApprox, register_activation
from nnsos.models.error_bounds import cached_sup_error
from nnsos.models.smooth import sech2
from nnsos.poly.polynomial import Polynomial

C_TANH = 1.171  # minimax value for tanh (1.17086...); the paper's figure fig:ApproximateActivationFunctions
C_SP = float(np.log(2.0) ** 2)  # the paper's choice: exact at v = 0 (the minimax value is 0.38096...)
C_ARCTAN = 0.5051  # minimax value for arctan (0.50508...), reproduced by minimax_c(ArctanEnclosure)


class _SigmoidalApprox(Activation):
    """``alpha + beta lambda_tanh(gamma v)`` with ``lambda_tanh`` of eq:tanhSAapprox (``c`` set by subclasses).

    Graph in ``s = y - alpha``: ``v s >= 0, s^2 (1 + (c gamma v)^2) = beta^2 (c gamma v)^2``; redundant
    ``beta^2 - s^2 >= 0``.
    """

    alpha: ClassVar[float] = 0.0
    beta: ClassVar[float] = 1.0
    gamma: ClassVar[float] = 1.0

    @property
    def c(self) -> float:
        """Steepness ``c`` of ``lambda_tanh``."""
        raise NotImplementedError

    def __post_init__(self) -> None:
        if not (np.isfinite(self.c) and self.c > 0):
            raise InputError(f"{self.name}: expected a positive finite c, got {self.c}")

    def approx(self, v: np.ndarray) -> np.ndarray:
        """The semialgebraic function ``alpha + beta lambda_tanh(gamma v)``."""
        cu = self.c * self.gamma * np.asarray(v, dtype=float)
        r = np.sqrt(1 + cu * cu)
        if self.alpha == self.beta:  # logistic type: 1 + lambda = 1 / (r (r - cu)) is cancellation-free for cu < 0
            return self.beta * np.where(cu < 0, 1 / (r * (r - cu)), 1 + cu / r)
        return self.alpha + self.beta * cu / r

    def approx_derivative(self, v: np.ndarray) -> np.ndarray:
        """Derivative of :meth:`approx`."""
        k = self.c * self.gamma
        cu = k * np.asarray(v, dtype=float)
        return self.beta * k / (1 + cu * cu) ** 1.5

    def forward(self, v):
        return self.approx(v)

    def derivative(self, v):
        return self.approx_derivative(v)

    @property
    def slope_range(self) -> tuple[float, float]:
        """Bounds on the slope (used by the well-posedness test of implicit networks)."""
        return 0.0, self.beta * self.c * self.gamma

    def graph(self, v: Polynomial, y: Polynomial, aux: list[Polynomial]) -> ActivationGraph:
        s = y - self.alpha
        cu2 = (v * (self.c * self.gamma)) ** 2
        return ActivationGraph([v * s], [s * s * (cu2 + 1.0) - cu2 * self.beta ** 2], [self.beta ** 2 - s * s])


@register_activation
@dataclass
class SigmoidApprox(_SigmoidalApprox):
    """Logistic mimic ``(1 + lambda_tanh(v / 2)) / 2``, since ``logistic(v) = (1 + tanh(v / 2)) / 2``."""

    c_tanh: float = C_TANH
    name: ClassVar[str] = "sigmoid_approx"
    alpha: ClassVar[float] = 0.5
    beta: ClassVar[float] = 0.5
    gamma: ClassVar[float] = 0.5

    @property
    def c(self) -> float:
        return self.c_tanh

    def params(self):
        return {"c_tanh": self.c_tanh}


@register_activation
@dataclass
class ArctanApprox(_SigmoidalApprox):
    """Arctan mimic ``(pi / 2) lambda_tanh(v)`` with ``c = c_arctan`` (minimax-fitted default)."""

    c_arctan: float = C_ARCTAN
    name: ClassVar[str] = "arctan_approx"
    beta: ClassVar[float] = float(np.pi / 2)

    @property
    def c(self) -> float:
        return self.c_arctan

    def params(self):
        return {"c_arctan": self.c_arctan}


class Enclosure(Activation):
    """Enclosure ``y = approx(v) + delta``, ``delta^2 <= Delta`` of a true activation (module docstring).

    It cannot prove asymptotic stability: the enclosure does not vanish at the equilibrium.
    """

    n_aux: ClassVar[int] = 1
    domain_bound: float | None

    def _check_domain(self) -> None:
        b = self.domain_bound
        if b is not None and not (np.isfinite(b) and b > 0):
            raise InputError(f"{self.name}.domain_bound: expected a positive finite number or None, got {b}")

    def error(self, v: np.ndarray) -> np.ndarray:
        """``f(v) - approx(v)``, evaluated stably: the value of the lifting variable ``delta``."""
        raise NotImplementedError

    def tail(self, x: float) -> float:
        """Bound on ``|f - approx|`` for ``|v| >= x``."""
        raise NotImplementedError

    def slopes(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(f'(v), approx'(v))``, each monotone on both half-lines (what :func:`sup_error_bound` needs)."""
        raise NotImplementedError

    def _approx_graph(self, v: Polynomial, y: Polynomial) -> ActivationGraph:
        raise NotImplementedError

    @property
    def scale(self) -> float:
        """Length scale of the pre-activation over which the functions vary."""
        return 1.0

    @property
    def sup_error(self) -> float:
        """Rigorous bound on ``sup |f - approx|`` over the domain, i.e. ``sqrt(Delta)``."""
        return cached_sup_error(self)

    @property
    def Delta(self) -> float:
        """The paper's ``Delta``: ``delta^2 <= Delta`` on the whole domain."""
        return self.sup_error ** 2

    def aux_values(self, v):
        return self.error(np.ravel(v)).reshape(-1, 1)

    def graph(self, v, y, aux):
        d = aux[0]
        base = self._approx_graph(v, y - d)
        ineq = base.ineq + [self.Delta - d * d]
        if self.domain_bound is not None:
            ineq.append(self.domain_bound ** 2 - v * v)
        return ActivationGraph(ineq, base.eq, base.redundant)


class _SigmoidalEnclosure(Enclosure, _SigmoidalApprox):
    """Enclosure of ``alpha + beta g(gamma v)`` for ``g`` odd, increasing, with limits ``+-1``.

    Monotone derivatives on each half-line: ``g'`` and ``lambda_tanh'`` both decrease in ``|u|``. Tail: for
    ``u >= U`` both ``g`` and ``lambda_tanh`` increase to 1, so ``|e| <= beta max(1 - g(U), 1 - lambda(U))``
    (and symmetrically for ``u <= -U``).
    """

    def __post_init__(self) -> None:
        _SigmoidalApprox.__post_init__(self)
        self._check_domain()

    def _g(self, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _g_prime(self, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _g_gap(self, u: np.ndarray) -> np.ndarray:
        """``1 - g(u)`` for ``u >= 0``, evaluated stably."""
        raise NotImplementedError

    def forward(self, v):
        return self.alpha + self.beta * self._g(self.gamma * np.asarray(v, dtype=float))

    def derivative(self, v):
        return self.beta * self.gamma * self._g_prime(self.gamma * np.asarray(v, dtype=float))

    def _lambda_gap(self, u: np.ndarray) -> np.ndarray:
        """``1 - lambda_tanh(u)`` for ``u >= 0``: ``1 / (r (r + c u))`` with ``r = sqrt(1 + (c u)^2)``."""
        r = np.sqrt(1 + (self.c * u) ** 2)
        return 1.0 / (r * (r + self.c * u))

    def error(self, v):
        # for |u| >= 1 use g(u) - lambda(u) = sign(u) (gap_lambda(|u|) - gap_g(|u|)), accurate in the tiny tails
        u = self.gamma * np.asarray(v, dtype=float)
        a, cu = np.abs(u), self.c * u
        near = self._g(u) - cu / np.sqrt(1 + cu * cu)
        return self.beta * np.where(a < 1, near, np.sign(u) * (self._lambda_gap(a) - self._g_gap(a)))

    @property
    def slope_range(self) -> tuple[float, float]:
        return 0.0, self.beta * self.gamma * float(self._g_prime(np.zeros(1))[0])

    @property
    def scale(self) -> float:
        return 1.0 / (self.gamma * max(1.0, self.c))

    def tail(self, x):
        u = np.asarray(self.gamma * x, dtype=float)
        return float(self.beta * np.maximum(self._g_gap(u), self._lambda_gap(u)))

    def slopes(self, v):
        return self.derivative(v), self.approx_derivative(v)

    def _approx_graph(self, v, y):
        return _SigmoidalApprox.graph(self, v, y, [])


class _TanhCore:
    def _g(self, u):
        return np.tanh(u)

    def _g_prime(self, u):
        return sech2(u)

    def _g_gap(self, u):
        t = np.exp(-2 * u)
        return 2 * t / (1 + t)


@register_activation
@dataclass
class TanhEnclosure(_TanhCore, _SigmoidalEnclosure):
    """True ``tanh`` enclosed around eq:tanhSAapprox: ``y = lambda_tanh(v) + delta``, ``delta^2 <= Delta``.

    It cannot prove asymptotic stability (the enclosure does not vanish at the equilibrium); the default ``tanh``
    is :class:`nnsos.models.smooth.Tanh`.
    """

    c_tanh: float = C_TANH
    domain_bound: float | None = None
    name: ClassVar[str] = "tanh_delta"

    @property
    def c(self) -> float:
        return self.c_tanh

    def params(self):
        return {"c_tanh": self.c_tanh, "domain_bound": self.domain_bound}


@register_activation
@dataclass
class SigmoidEnclosure(_TanhCore, _SigmoidalEnclosure):
    """True logistic ``1 / (1 + e^-v) = (1 + tanh(v / 2)) / 2`` enclosed around :class:`SigmoidApprox`.

    It cannot prove asymptotic stability (the enclosure does not vanish at the equilibrium); the default
    ``sigmoid`` is :class:`nnsos.models.smooth.Sigmoid`.
    """

    c_tanh: float = C_TANH
    domain_bound: float | None = None
    name: ClassVar[str] = "sigmoid_delta"
    alpha: ClassVar[float] = 0.5
    beta: ClassVar[float] = 0.5
    gamma: ClassVar[float] = 0.5

    @property
    def c(self) -> float:
        return self.c_tanh

    def forward(self, v):
        return expit(np.asarray(v, dtype=float))

    def params(self):
        return {"c_tanh": self.c_tanh, "domain_bound": self.domain_bound}


@register_activation
@dataclass
class ArctanEnclosure(_SigmoidalEnclosure):
    """True ``arctan`` enclosed around :class:`ArctanApprox`: ``g = (2 / pi) arctan``.

    It cannot prove asymptotic stability (the enclosure does not vanish at the equilibrium); the default
    ``arctan`` is :class:`nnsos.models.smooth.Arctan`.
    """

    c_arctan: float = C_ARCTAN
    domain_bound: float | None = None
    name: ClassVar[str] = "arctan_delta"
    beta: ClassVar[float] = float(np.pi / 2)

    @property
    def c(self) -> float:
        return self.c_arctan

    def _g(self, u):
        return np.arctan(u) / self.beta

    def _g_prime(self, u):
        return 1.0 / (self.beta * (1 + np.asarray(u, dtype=float) ** 2))

    def _g_gap(self, u):
        return np.arctan2(1.0, u) / self.beta

    def params(self):
        return {"c_arctan": self.c_arctan, "domain_bound": self.domain_bound}


@register_activation
@dataclass
class SoftplusEnclosure(Enclosure):
    """True ``softplus(v) = ln(1 + e^v)`` enclosed around eq:softplusSAapprox.

    Graph in ``y' = y - delta``: ``y' >= 0, y' - v >= 0, y' (y' - v) = c_sp``, plus ``delta^2 <= Delta``.
    Monotone derivatives: ``softplus' = logistic`` and ``lambda_sp'(v) = 1/2 + v / (4 sqrt(c_sp + v^2/4))``
    both increase on all of R. Tail: for ``v >= X`` both ``softplus - v = ln(1 + e^-v)`` and
    ``lambda_sp - v = c_sp / (sqrt(c_sp + v^2/4) + v/2)`` decrease to 0; for ``v <= -X`` both functions lie in
    ``(0, value at -X]``, and the two values at ``-X`` equal those at ``X``.

    It cannot prove asymptotic stability (the enclosure does not vanish at the equilibrium); the default
    ``softplus`` is :class:`nnsos.models.smooth.Softplus`.
    """

    c_sp: float = C_SP
    domain_bound: float | None = None
    name: ClassVar[str] = "softplus_delta"

    def __post_init__(self) -> None:
        self._approx = SoftplusApprox(self.c_sp)
        self._check_domain()

    def forward(self, v):
        return np.logaddexp(0.0, np.asarray(v, dtype=float))

    def derivative(self, v):
        return expit(np.asarray(v, dtype=float))

    def _gap(self, v: np.ndarray) -> np.ndarray:
        """``|lambda_sp(v) - max(v, 0)| = c_sp / (sqrt(c_sp + v^2/4) + |v|/2)``, cancellation-free."""
        return self.c_sp / (np.sqrt(self.c_sp + v * v / 4) + np.abs(v) / 2)

    def approx(self, v):
        v = np.asarray(v, dtype=float)
        return np.maximum(v, 0.0) + self._gap(v)

    def error(self, v):
        v = np.asarray(v, dtype=float)
        return np.log1p(np.exp(-np.abs(v))) - self._gap(v)

    def tail(self, x):
        return float(np.maximum(np.log1p(np.exp(-x)), self._gap(np.asarray(x, dtype=float))))

    @property
    def slope_range(self) -> tuple[float, float]:
        return 0.0, 1.0

    @property
    def scale(self) -> float:
        return float(np.sqrt(self.c_sp))

    def slopes(self, v):
        return self.derivative(v), self._approx.derivative(v)

    def _approx_graph(self, v, y):
        return self._approx.graph(v, y, [])

    def params(self):
        return {"c_sp": self.c_sp, "domain_bound": self.domain_bound}

