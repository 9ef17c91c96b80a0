"""Activation functions: numeric forward pass and exact semialgebraic graph.

Each :class:`Activation` describes the graph ``{(v, y) : y = phi(v)}`` of a scalar activation by polynomial
inequalities ``g >= 0`` and equalities ``h = 0`` in the pre-activation ``v``, the output ``y`` and, where
needed, auxiliary lifting variables (``n_aux`` per neuron). ``redundant`` lists inequalities that the
graph already implies (e.g. ``1 - y^2 >= 0`` for the tanh approximation); adding them keeps the SOS
programs strictly feasible (see ../shared/PROTOTYPE-FINDINGS.md) without changing the set.

Graphs from the paper: ReLU (``eq:SingleReLUSemialgebraicSet``), the softplus approximation
``eq:softplusSAapprox`` and the tanh approximation ``eq:tanhSAapprox``. Register new activations with
:func:`register_activation`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import ClassVar

import numpy as np

from nnsos.errors import InputError
from nnsos.poly.polynomial import Polynomial


def real_parameter(value: object, what: str) -> float:
    """A finite real parameter, or an :class:`InputError` naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not np.isfinite(value):
        raise InputError(f"{what}: expected a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ActivationGraph:
    """Polynomial description of one neuron's graph."""

    ineq: list[Polynomial]
    eq: list[Polynomial]
    redundant: list[Polynomial] = field(default_factory=list)


class Activation:
    """Base class; subclasses set ``name`` and implement ``forward`` and ``graph``."""

    name: ClassVar[str] = ""
    n_aux: ClassVar[int] = 0
    monotone: ClassVar[bool] = False
    """``forward`` is non-decreasing, so ``[forward(lo), forward(hi)]`` encloses the outputs over ``[lo, hi]``
    (the default :meth:`output_range`)."""

    def forward(self, v: np.ndarray) -> np.ndarray:
        """Numeric activation, elementwise."""
        raise NotImplementedError

    def derivative(self, v: np.ndarray) -> np.ndarray:
        """Elementwise derivative, for linearisation (at a kink: the average of the one-sided derivatives)."""
        h = 1e-7
        return (self.forward(v + h) - self.forward(v - h)) / (2 * h)

    def aux_values(self, v: np.ndarray) -> np.ndarray:
        """Values of the auxiliary lifting variables for pre-activations ``v``, shape ``(len(v), n_aux)``."""
        return np.zeros((np.size(v), 0))

    def graph(self, v: Polynomial, y: Polynomial, aux: list[Polynomial]) -> ActivationGraph:
        """Constraints in terms of the pre-activation polynomial ``v`` and output variable ``y``."""
        raise NotImplementedError

    def cuts(self, v: Polynomial, y: Polynomial, lo: float, hi: float) -> list[Polynomial]:
        """Inequalities valid on the graph only where ``lo <= v <= hi`` (none by default)."""
        return []

    def output_range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Elementwise enclosures ``[out_lo, out_hi]`` of the outputs over ``[lo, hi]`` (used by
        :func:`nnsos.models.bounds.interval_bounds`); by default ``forward`` at the ends, for monotone activations.

        Raises :class:`~nnsos.errors.InputError` for a non-monotone activation that does not override it.
        """
        if not self.monotone:
            raise InputError(f"{self.name}: no output range over an interval: the activation is not monotone and "
                             "defines no output_range")
        return self.forward(lo), self.forward(hi)

    @property
    def is_identity(self) -> bool:
        """Identity neurons are eliminated by the closed-loop model."""
        return False

    def params(self) -> dict:
        """Parameters, for serialisation."""
        return {}


class Identity(Activation):
    """``y = v``."""

    name = "identity"
    monotone = True

    def forward(self, v):
        return np.asarray(v, dtype=float)

    def derivative(self, v):
        return np.ones_like(np.asarray(v, dtype=float))

    def graph(self, v, y, aux):
        return ActivationGraph([], [y - v])

    @property
    def is_identity(self) -> bool:
        return True


class ReLU(Activation):
    """``y = max(v, 0)``: ``y >= 0, y - v >= 0, y (y - v) = 0`` (eq:SingleReLUSemialgebraicSet)."""

    name = "relu"
    monotone = True

    def forward(self, v):
        return np.maximum(np.asarray(v, dtype=float), 0.0)

    def derivative(self, v):
        # at the kink the average of the one-sided derivatives (relu(kx) - relu(-kx) = kx linearises to k)
        v = np.asarray(v)
        return np.where(v > 0, 1.0, np.where(v < 0, 0.0, 0.5))

    def graph(self, v, y, aux):
        return ActivationGraph([y, y - v], [y * (y - v)])

    def cuts(self, v, y, lo, hi):
        """The chord ``y <= hi (v - lo) / (hi - lo)`` of the graph over ``[lo, hi]`` (the triangle relaxation's
        upper side); only for a neuron that may switch (``lo < 0 < hi``), where it cuts off the relaxation's
        unbounded part."""
        if not lo < 0.0 < hi:
            return []
        return [(v - lo) * (hi / (hi - lo)) - y]


@dataclass
class LeakyReLU(Activation):
    """``y = max(v, a v)`` for ``0 <= a < 1``: ``y - v >= 0, y - a v >= 0, (y - v)(y - a v) = 0``."""

    slope: float = 0.01
    name: ClassVar[str] = "leaky_relu"
    monotone: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if not 0.0 <= real_parameter(self.slope, "leaky_relu.slope") < 1.0:
            raise InputError(f"leaky_relu.slope: expected a value in [0, 1), got {self.slope}")

    def forward(self, v):
        v = np.asarray(v, dtype=float)
        return np.maximum(v, self.slope * v)

    def derivative(self, v):
        v = np.asarray(v)
        return np.where(v > 0, 1.0, np.where(v < 0, self.slope, 0.5 * (1.0 + self.slope)))

    def graph(self, v, y, aux):
        return ActivationGraph([y - v, y - self.slope * v], [(y - v) * (y - self.slope * v)])

    def params(self):
        return {"slope": self.slope}


SATURATION_SLOPE_CAP = 0.99
"""Largest lower slope of the saturation's sector cut: ``k = 1`` would make the cut the equality ``y = v``, with
no interior, which the interior-point solvers fail on (a smaller ``k`` is a weaker, still valid cut)."""


@dataclass
class Saturation(Activation):
    """``y = min(max(v, lo), hi)`` (hardtanh for ``lo = -1, hi = 1``).

    Exact graph without lifting: ``y - lo >= 0, hi - y >= 0, (v - y)(y - lo) >= 0, (y - v)(hi - y) >= 0``.
    """

    lo: float = -1.0
    hi: float = 1.0
    name: ClassVar[str] = "saturation"
    monotone: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if not real_parameter(self.lo, "saturation.lo") < real_parameter(self.hi, "saturation.hi"):
            raise InputError(f"saturation: expected lo < hi, got lo={self.lo}, hi={self.hi}")

    def forward(self, v):
        return np.clip(np.asarray(v, dtype=float), self.lo, self.hi)

    def derivative(self, v):
        v = np.asarray(v)
        inside = ((v > self.lo) & (v < self.hi)).astype(float)
        return np.where((v == self.lo) | (v == self.hi), 0.5, inside)

    def graph(self, v, y, aux):
        return ActivationGraph([y - self.lo, self.hi - y, (v - y) * (y - self.lo), (y - v) * (self.hi - y)], [])

    def cuts(self, v, y, lo, hi):
        """The pinched sector ``(s - k d)(d - s) >= 0`` about the equilibrium ``(v0, y0 = v0)`` over ``[lo, hi]``
        (``d = v - v0``, ``s = y - y0``): the chord slope of the saturation from ``v0`` to any ``v`` of the
        interval lies in ``[k, 1]``, ``k = min(cap, (hi_s - v0) / (hi - v0), (v0 - lo_s) / (v0 - lo))`` (the terms
        where the interval passes the saturation's bounds ``lo_s, hi_s``; :data:`SATURATION_SLOPE_CAP` keeps the
        sector's interior non-empty where the interval stays in the linear part), computed exactly in rationals
        and rounded down. Only for an equilibrium strictly inside the linear part, where the sector is exact there."""
        v0, y0 = v.coefficient([0] * v.nvars), y.coefficient([0] * y.nvars)
        if not (self.lo < v0 < self.hi and y0 == v0 and lo <= v0 <= hi):
            return []
        fr = Fraction
        slopes = [fr(SATURATION_SLOPE_CAP)]
        if hi > self.hi:
            slopes.append((fr(self.hi) - fr(v0)) / (fr(hi) - fr(v0)))
        if lo < self.lo:
            slopes.append((fr(v0) - fr(self.lo)) / (fr(v0) - fr(lo)))
        k = float(np.nextafter(float(min(slopes)), -np.inf))
        d, s = v - v0, y - y0
        return [(s - d * k) * (d - s)]

    def params(self):
        return {"lo": self.lo, "hi": self.hi}


@dataclass
class SoftplusApprox(Activation):
    """``lambda_sp(v) = v/2 + sqrt(c_sp + v^2/4)`` (eq:softplusSAapprox).

    Graph: ``y >= 0, y - v >= 0, y (y - v) = c_sp``; both inequalities are strict on the graph.
    """

    c_sp: float = float(np.log(2.0) ** 2)
    name: ClassVar[str] = "softplus_approx"

    def __post_init__(self) -> None:
        if not real_parameter(self.c_sp, "softplus_approx.c_sp") > 0:
            raise InputError(f"softplus_approx.c_sp: expected a positive value, got {self.c_sp}")

    def forward(self, v):
        v = np.asarray(v, dtype=float)
        root = np.sqrt(self.c_sp + v * v / 4)
        # for v << 0 use c / (root - v/2), which avoids the cancellation in v/2 + root
        return np.where(v >= 0, v / 2 + root, self.c_sp / (root - v / 2))

    def derivative(self, v):
        v = np.asarray(v, dtype=float)
        return 0.5 + v / (4 * np.sqrt(self.c_sp + v * v / 4))

    def graph(self, v, y, aux):
        return ActivationGraph([y, y - v], [y * (y - v) - self.c_sp])

    def params(self):
        return {"c_sp": self.c_sp}


@dataclass
class TanhApprox(Activation):
    """``lambda_tanh(v) = c v / sqrt(1 + (c v)^2)`` (eq:tanhSAapprox).

    Graph: ``v y >= 0, y^2 (1 + (c v)^2) = (c v)^2``; redundant bound ``1 - y^2 >= 0``.
    """

    c_tanh: float = 1.0
    name: ClassVar[str] = "tanh_approx"

    def __post_init__(self) -> None:
        if not real_parameter(self.c_tanh, "tanh_approx.c_tanh") > 0:
            raise InputError(f"tanh_approx.c_tanh: expected a positive value, got {self.c_tanh}")

    def forward(self, v):
        cv = self.c_tanh * np.asarray(v, dtype=float)
        return cv / np.sqrt(1 + cv * cv)

    def derivative(self, v):
        cv = self.c_tanh * np.asarray(v, dtype=float)
        return self.c_tanh / (1 + cv * cv) ** 1.5

    def graph(self, v, y, aux):
        cv2 = (v * self.c_tanh) ** 2
        return ActivationGraph([v * y], [y * y * (cv2 + 1.0) - cv2], [1.0 - y * y])

    def params(self):
        return {"c_tanh": self.c_tanh}


ACTIVATIONS: dict[str, type[Activation]] = {}


def register_activation(cls: type[Activation]) -> type[Activation]:
    """Add an activation class to the registry (usable as a decorator)."""
    if not cls.name:
        raise InputError(f"activation class {cls.__name__} has no name")
    ACTIVATIONS[cls.name] = cls
    return cls


for _cls in (Identity, ReLU, LeakyReLU, Saturation, SoftplusApprox, TanhApprox):
    register_activation(_cls)
ACTIVATIONS["hardtanh"] = Saturation
ACTIVATIONS["linear"] = Identity


def make_activation(spec: str | dict | Activation) -> Activation:
    """Build an activation from a name, ``{"name": ..., **params}``, or pass an instance through."""
    if isinstance(spec, Activation):
        return spec
    if isinstance(spec, str):
        spec = {"name": spec}
    if not isinstance(spec, dict) or "name" not in spec:
        raise InputError(f"activation: expected a name or a mapping with 'name', got {spec!r}")
    params = {k: v for k, v in spec.items() if k != "name"}
    name = spec["name"]
    if name not in ACTIVATIONS:
        raise InputError(f"activation: unknown name {name!r}; known: {', '.join(sorted(ACTIVATIONS))}")
    try:
        return ACTIVATIONS[name](**params)
    except TypeError as exc:
        raise InputError(f"activation {name!r}: invalid parameters {params}: {exc}") from None
