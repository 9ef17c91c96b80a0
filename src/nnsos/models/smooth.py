"""True smooth activations and scalar plant functions, enclosed so that the enclosure is exact at the equilibrium.

``sin``, ``cos``, ``tanh``, ``sigmoid``, ``softplus``, ``arctan``, ``exp``, ``sqrt`` and ``reciprocal``. Write
``v0`` for the equilibrium pre-activation (the constant term of the pre-activation polynomial ``v`` that
:func:`~nnsos.models.semialgebraic.build_loop_sets` passes, which is in the shifted variables), ``f0 = f(v0)``,
``f1 = f'(v0)``, ``d = v - v0`` and ``s = y - f0``.

:meth:`~SmoothActivation.graph` holds for every real ``v``:

* the pinched global sector ``(s - m d)(L d - s) >= 0`` with proven slope bounds ``m <= f' <= L`` (mean value
  theorem): tanh, arctan and softplus ``[0, 1]``, sigmoid ``[0, 1/4]``, sin and cos ``[-1, 1]``. At ``v = v0``
  it admits only ``y = f0``, so a loop through these functions can be proven asymptotically stable;
* the global ranges: ``1 - y^2 >= 0`` (sin, cos, tanh), ``y >= 0, 1 - y >= 0`` (sigmoid),
  ``(pi/2)^2 - y^2 >= 0`` (arctan, the constant rounded up), ``y >= 0, y - v >= 0`` (softplus);
* monotone functions with ``m = 0`` also list the implied ``s d >= 0`` as redundant.

``exp`` has no global slope bound: its graph is only ``s d >= 0, y >= 0``, which is **not** exact at ``v0``; its
cuts are. ``sqrt`` and ``reciprocal`` have exact algebraic graphs (their class docstrings).

:meth:`~SmoothActivation.cuts` hold for ``lo <= v <= hi``, are quadratic in ``(d, s)`` and exact at ``v0``, in
this order (``SECTOR_CUT`` is the position of the sector, which the ``iqc`` method selects):

0. the pinched domain sector ``(s - m_D d)(L_D d - s) >= 0``, ``[m_D, L_D]`` the chord slopes over the domain;
1. ``s - f1 d - c_lo d^2 >= 0`` and 2. ``c_hi d^2 - (s - f1 d) >= 0``, ``[c_lo, c_hi]`` the Taylor remainder
   ``(f(v) - f0 - f1 d) / d^2``: the Taylor form ``y = T_1(v) + delta``, ``delta^2 <= c^2 (v - v0)^4``, tighter;
3. the domain output range ``(y - y_lo)(y_hi - y) >= 0``.

The constants are proven in :mod:`nnsos.models.smooth_bounds`. ``f0`` and ``f1`` are rounded to the nearest
binary64 numbers (``f0`` is the loop's own equilibrium output where that is within a few ulps, see
:meth:`SmoothActivation.shifts`). They are exact in the common cases (``v0 = 0`` for sin, cos, tanh, arctan,
sigmoid, exp); otherwise exactness and validity at ``v0`` hold up to that rounding (a few ulps of ``f0`` and
of ``f1 d``), the same rounding as that of the equilibrium computed in floating point.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from flint import arb
from scipy.special import expit

from nnsos.errors import InputError
from nnsos.models.activations import Activation, ActivationGraph, real_parameter, register_activation
from nnsos.models.smooth_bounds import DomainConstants, SmoothFunction, at_point, domain_constants, output_bounds, up
from nnsos.poly.polynomial import Polynomial

SECTOR_CUT = 0
"""Position of the pinched domain sector among the cuts of a :class:`SmoothActivation` with a sector."""
WIDEN_REL, WIDEN_ABS = 1e-14, 1e-300
"""Widening of numpy's (not correctly rounded) function values in :meth:`SmoothActivation.output_range`."""
EQUILIBRIUM_ULPS = 16
"""How far (in ulps of ``f(v0)``) the loop's equilibrium output may be from ``f(v0)`` to be used as ``f0``."""
HALF_PI_SQ = up((arb.pi() / 2) ** 2)


def sech2(u: np.ndarray) -> np.ndarray:
    """``tanh'(u) = sech(u)^2 = 4 t / (1 + t)^2`` with ``t = e^(-2 |u|)``, without overflow."""
    t = np.exp(-2 * np.abs(u))
    return 4 * t / (1 + t) ** 2


def _constant(p: Polynomial) -> float:
    return p.coefficient([0] * p.nvars)


def _sector(d: Polynomial, s: Polynomial, m: float, big_l: float) -> Polynomial:
    """The pinched sector ``(s - m d)(L d - s)``: non-negative iff the chord slope ``s / d`` lies in ``[m, L]``."""
    return (s - d * m) * (d * big_l - s)


def _widened(low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[low, high]`` widened by :data:`WIDEN_REL` relative plus :data:`WIDEN_ABS`."""
    return low - (WIDEN_REL * np.abs(low) + WIDEN_ABS), high + (WIDEN_REL * np.abs(high) + WIDEN_ABS)


class SmoothActivation(Activation):
    """A true smooth function with the graph and cuts of the module docstring.

    Subclasses set ``function`` (arb forms), ``slopes`` (proven global ``(m, L)``, ``None`` where unbounded),
    ``forward``, ``derivative`` and ``_ranges`` (the global range inequalities).
    """

    function: ClassVar[SmoothFunction]
    slopes: ClassVar[tuple[float, float] | None] = None
    sector_cut: ClassVar[int | None] = SECTOR_CUT
    """Position of the domain sector in :meth:`cuts` (``None``: no sector cut)."""

    @property
    def smooth(self) -> SmoothFunction:
        """The function's arb forms (the class's ``function``; an instance's own for ``univariate``)."""
        return self.function

    def _ranges(self, v: Polynomial, y: Polynomial) -> list[Polynomial]:
        return []

    def equilibrium_values(self, v0: float) -> tuple[float, float]:
        """``(f(v0), f'(v0))``, rounded to nearest."""
        return at_point(self.smooth, float(v0))

    def shifts(self, v: Polynomial, y: Polynomial) -> tuple[Polynomial, Polynomial, float]:
        """``(d, s, f1)``: ``d = v - v0``, ``s = y - f0``, ``f1 = f'(v0)`` for the constant term ``v0`` of ``v``.

        ``f0`` is ``f(v0)`` rounded to nearest, or the constant term of ``y`` where that is within
        :data:`EQUILIBRIUM_ULPS` ulps of it: the loop's floating-point equilibrium output, with which ``s`` is
        homogeneous in the shifted variables.
        """
        v0 = _constant(v)
        f0, f1 = self.equilibrium_values(v0)
        y0 = _constant(y)
        if abs(y0 - f0) <= EQUILIBRIUM_ULPS * np.spacing(abs(f0)):
            f0 = y0
        return v - v0, y - f0, f1

    def graph(self, v, y, aux):
        d, s, _ = self.shifts(v, y)
        if self.slopes is None:
            return ActivationGraph([s * d] + self._ranges(v, y), [])
        m, big_l = self.slopes
        redundant = [s * d] if m == 0.0 else []
        return ActivationGraph([_sector(d, s, m, big_l)] + self._ranges(v, y), [], redundant)

    def domain_constants(self, lo: float, hi: float, v0: float) -> DomainConstants:
        """Proven constants of the cuts over ``[lo, hi]`` (widened to hold ``v0``); chords within ``slopes``."""
        k = domain_constants(self.smooth, lo, hi, v0)
        if self.slopes is None:
            return k
        chord = (max(k.chord[0], self.slopes[0]), min(k.chord[1], self.slopes[1]))
        return DomainConstants(chord, k.remainder, k.output)

    def cuts(self, v, y, lo, hi):
        d, s, f1 = self.shifts(v, y)
        k = self.domain_constants(lo, hi, _constant(v))
        (m, big_l), (c_lo, c_hi), (y_lo, y_hi) = k.chord, k.remainder, k.output
        t = s - d * f1
        return [_sector(d, s, m, big_l), t - d * d * c_lo, d * d * c_hi - t, (y - y_lo) * (y_hi - y)]

    def output_range(self, lo, hi):
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        return _widened(self.forward(lo), self.forward(hi))

    @property
    def slope_range(self) -> tuple[float, float] | None:
        """The proven global slope bounds (``None`` where the slope is unbounded)."""
        return self.slopes


class _Periodic(SmoothActivation):
    """sin or cos: ``peaks`` are the positions of the maximum and of the minimum in ``[0, 2 pi)``."""

    peaks: ClassVar[tuple[float, float]]
    slopes = (-1.0, 1.0)

    def _ranges(self, v, y):
        return [1.0 - y * y]

    def output_range(self, lo, hi):
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        a, b = self.forward(lo), self.forward(hi)
        low, high = _widened(np.minimum(a, b), np.maximum(a, b))
        # a peak at + 2 pi j inside [lo, hi], decided with margins that only ever add peaks
        far = (np.maximum(np.abs(lo), np.abs(hi)) > 1e6) | (hi - lo >= 2 * np.pi)
        contains = []
        for at in self.peaks:
            j = np.ceil((lo - at) / (2 * np.pi) - 1e-9)
            contains.append(far | (at + 2 * np.pi * j <= hi + 1e-9 * (1 + np.abs(hi))))
        return np.where(contains[1], -1.0, np.maximum(low, -1.0)), np.where(contains[0], 1.0, np.minimum(high, 1.0))


@register_activation
class Sin(_Periodic):
    """``y = sin(v)``, slopes in ``[-1, 1]``."""

    name = "sin"
    function = SmoothFunction("sin", lambda x: x.sin(), lambda x: x.sin(), monotone=0)
    peaks = (np.pi / 2, 3 * np.pi / 2)

    def forward(self, v):
        return np.sin(np.asarray(v, dtype=float))

    def derivative(self, v):
        return np.cos(np.asarray(v, dtype=float))


@register_activation
class Cos(_Periodic):
    """``y = cos(v)``, slopes in ``[-1, 1]``."""

    name = "cos"
    function = SmoothFunction("cos", lambda x: x.cos(), lambda x: x.cos(), monotone=0)
    peaks = (0.0, np.pi)

    def forward(self, v):
        return np.cos(np.asarray(v, dtype=float))

    def derivative(self, v):
        return -np.sin(np.asarray(v, dtype=float))


@register_activation
class Tanh(SmoothActivation):
    """``y = tanh(v)``, slopes in ``[0, 1]``, range ``1 - y^2 >= 0``."""

    name = "tanh"
    monotone = True
    slopes = (0.0, 1.0)
    function = SmoothFunction("tanh", lambda x: x.tanh(), lambda x: 1 - 2 / ((2 * x).exp() + 1))

    def forward(self, v):
        return np.tanh(np.asarray(v, dtype=float))

    def derivative(self, v):
        return sech2(np.asarray(v, dtype=float))

    def _ranges(self, v, y):
        return [1.0 - y * y]


def _logistic(x):
    return 1 / (1 + (-x).exp())


@register_activation
class Sigmoid(SmoothActivation):
    """``y = 1 / (1 + e^-v)``, slopes in ``[0, 1/4]``, range ``y >= 0, 1 - y >= 0``."""

    name = "sigmoid"
    monotone = True
    slopes = (0.0, 0.25)
    function = SmoothFunction("sigmoid", _logistic, _logistic)

    def forward(self, v):
        return expit(np.asarray(v, dtype=float))

    def derivative(self, v):
        v = np.asarray(v, dtype=float)
        return expit(v) * expit(-v)

    def _ranges(self, v, y):
        return [y, 1.0 - y]


@register_activation
class Softplus(SmoothActivation):
    """``y = ln(1 + e^v)``, slopes in ``[0, 1]``, ranges ``y >= 0, y - v >= 0``."""

    name = "softplus"
    monotone = True
    slopes = (0.0, 1.0)
    function = SmoothFunction("softplus", lambda x: x.exp().log1p(), lambda x: (1 + x.exp()).log())

    def forward(self, v):
        return np.logaddexp(0.0, np.asarray(v, dtype=float))

    def derivative(self, v):
        return expit(np.asarray(v, dtype=float))

    def _ranges(self, v, y):
        return [y, y - v]


@register_activation
class Arctan(SmoothActivation):
    """``y = arctan(v)``, slopes in ``[0, 1]``, range ``(pi/2)^2 - y^2 >= 0`` (the constant rounded up)."""

    name = "arctan"
    monotone = True
    slopes = (0.0, 1.0)
    function = SmoothFunction("arctan", lambda x: x.atan(), lambda x: x.atan())

    def forward(self, v):
        return np.arctan(np.asarray(v, dtype=float))

    def derivative(self, v):
        return 1.0 / (1.0 + np.asarray(v, dtype=float) ** 2)

    def _ranges(self, v, y):
        return [HALF_PI_SQ - y * y]


@register_activation
class Exp(SmoothActivation):
    """``y = e^v``. Its slope is unbounded, so the global graph is only ``s d >= 0, y >= 0``, which is **not**
    exact at ``v0`` (it admits every ``y >= 0`` there); the cuts over a domain are exact at ``v0``."""

    name = "exp"
    monotone = True
    function = SmoothFunction("exp", lambda x: x.exp(), lambda x: x.exp())

    def forward(self, v):
        return np.exp(np.asarray(v, dtype=float))

    def derivative(self, v):
        return np.exp(np.asarray(v, dtype=float))

    def _ranges(self, v, y):
        return [y]


class _ExactGraph(SmoothActivation):
    """An algebraic function with an exact graph: the cuts are only the output range over the domain."""

    sector_cut = None

    def _domain(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``[lo, hi]`` (elementwise) cut to the domain the graph imposes."""
        raise NotImplementedError

    def cuts(self, v, y, lo, hi):
        v0 = _constant(v)
        a, b = self._domain(np.array(min(lo, v0)), np.array(max(hi, v0)))
        y_lo, y_hi = output_bounds(self.smooth, float(a), float(b))
        return [(y - y_lo) * (y_hi - y)]

    def output_range(self, lo, hi):
        a, b = self._domain(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
        fa, fb = self.forward(a), self.forward(b)
        return _widened(fa, fb) if self.smooth.monotone > 0 else _widened(fb, fa)


@register_activation
@dataclass
class Sqrt(_ExactGraph):
    """``y = sqrt(v)``: ``y^2 - v = 0, y >= 0``, and ``v - min_arg >= 0`` when the caller has proven
    ``v >= min_arg > 0`` (then ``y >= sqrt(min_arg)`` is redundant, else ``v >= 0``)."""

    min_arg: float | None = None
    name: ClassVar[str] = "sqrt"
    monotone: ClassVar[bool] = True
    function: ClassVar[SmoothFunction] = SmoothFunction("sqrt", lambda x: x.sqrt(), lambda x: x.sqrt())

    def __post_init__(self) -> None:
        if self.min_arg is not None and not real_parameter(self.min_arg, "sqrt.min_arg") > 0:
            raise InputError(f"sqrt.min_arg: expected a positive number or None, got {self.min_arg}")

    @property
    def slope_range(self) -> tuple[float, float] | None:
        """``(0, 1 / (2 sqrt(min_arg)))`` rounded up; ``None`` (unbounded) without ``min_arg``."""
        return None if self.min_arg is None else (0.0, up(1 / (2 * arb(self.min_arg).sqrt())))

    def forward(self, v):
        with np.errstate(invalid="ignore"):
            return np.sqrt(np.asarray(v, dtype=float))

    def derivative(self, v):
        with np.errstate(divide="ignore", invalid="ignore"):
            return 0.5 / np.sqrt(np.asarray(v, dtype=float))

    def graph(self, v, y, aux):
        if self.min_arg is None:
            return ActivationGraph([y], [y * y - v], [v])
        low = float(np.nextafter(float(arb(self.min_arg).sqrt().lower()), -np.inf))
        return ActivationGraph([y, v - self.min_arg], [y * y - v], [y - low])

    def _domain(self, lo, hi):
        floor = self.min_arg or 0.0
        return np.maximum(lo, floor), np.maximum(hi, floor)

    def params(self):
        return {"min_arg": self.min_arg}


@register_activation
@dataclass
class Reciprocal(_ExactGraph):
    """``y = 1 / v`` on the branch ``sign * v >= min_abs > 0``, which the caller has proven: ``y v - 1 = 0``,
    ``sign * v - min_abs >= 0``, ``sign * y >= 0``; redundant ``1 / min_abs - sign * y >= 0`` (rounded up)."""

    sign: float = 1.0
    min_abs: float = 1.0
    name: ClassVar[str] = "reciprocal"
    function: ClassVar[SmoothFunction] = SmoothFunction("reciprocal", lambda x: 1 / x, lambda x: 1 / x, monotone=-1)

    def __post_init__(self) -> None:
        if real_parameter(self.sign, "reciprocal.sign") not in (1.0, -1.0):
            raise InputError(f"reciprocal.sign: expected 1 or -1, got {self.sign}")
        if not real_parameter(self.min_abs, "reciprocal.min_abs") > 0:
            raise InputError(f"reciprocal.min_abs: expected a positive number, got {self.min_abs}")

    @property
    def slope_range(self) -> tuple[float, float] | None:
        """``(-1 / min_abs^2, 0)``, the lower end rounded down."""
        return -up(1 / arb(self.min_abs) ** 2), 0.0

    def forward(self, v):
        with np.errstate(divide="ignore"):
            return 1.0 / np.asarray(v, dtype=float)

    def derivative(self, v):
        with np.errstate(divide="ignore"):
            return -1.0 / np.asarray(v, dtype=float) ** 2

    def graph(self, v, y, aux):
        return ActivationGraph([v * self.sign - self.min_abs, y * self.sign], [y * v - 1.0],
                               [up(1 / arb(self.min_abs)) - y * self.sign])

    def _domain(self, lo, hi):
        if self.sign > 0:
            return np.maximum(lo, self.min_abs), np.maximum(hi, self.min_abs)
        return np.minimum(lo, -self.min_abs), np.minimum(hi, -self.min_abs)

    def params(self):
        return {"sign": self.sign, "min_abs": self.min_abs}
