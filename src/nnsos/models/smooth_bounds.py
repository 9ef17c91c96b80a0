"""Rigorous constants of the smooth activations of :mod:`nnsos.models.smooth`, by python-flint arb ball arithmetic.

A :class:`SmoothFunction` gives a real function ``f`` twice in arb: ``point`` maps an arb ball to an enclosure of
its image (arb's own correctly bounded elementary functions), ``series`` maps an ``arb_series`` ``X + t`` to the
Taylor series of ``f`` over the ball ``X``, whose coefficients enclose ``f^(k)(X) / k!``.

:func:`at_point` gives ``f(v0)`` and ``f'(v0)``, rounded to the nearest binary64 numbers.

:func:`domain_constants` encloses, over a domain ``[lo, hi]`` that contains ``v0``,

* the chord slopes ``q(v) = (f(v) - f(v0)) / (v - v0)`` (``q(v0) = f'(v0)``),
* the Taylor remainder ``r(v) = (f(v) - f(v0) - f'(v0) (v - v0)) / (v - v0)^2`` (``r(v0) = f''(v0) / 2``),
* the outputs ``f(v)``.

How they are proven. ``q`` and ``r`` are evaluated in arb (128 bits) at the nodes of a grid of ``[lo, hi]`` that
has ``v0`` as a node, so each value is a tight ball. Between two nodes at distance at most ``h`` a ``C^2``
function ``g`` differs from its chord by at most ``h^2 / 8 sup |g''|``, so ``g`` lies within that margin of the
range of its node values. The margins come from the integral forms ``q(v0 + d) = int_0^1 f'(v0 + t d) dt`` and
``r(v0 + d) = int_0^1 (1 - t) f''(v0 + t d) dt``: ``|q''| <= sup |f'''| / 3`` and ``|r''| <= sup |f''''| / 12``,
the suprema over ``[lo, hi]`` (which holds ``v0 + t d``), bounded by ``series`` on sub-balls of ``[lo, hi]``.
This avoids the 0/0 of the ratios at ``v0`` and the overestimation of ball arithmetic on wide balls. The output
range of a monotone function is its value at the endpoints; otherwise the node values with the margin
``h^2 / 8 sup |f''|``. Every end is rounded outward to binary64. Results are cached per function and domain.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from flint import arb, arb_series, ctx

PREC = 128  # working precision (bits) of the arb evaluations
TOL = 1e-7  # target for the interpolation margins: the grid is refined until they are about this small
MIN_NODES, MAX_NODES = 64, 8192  # grid intervals over [lo, hi]
MIN_BALLS, MAX_BALLS, BALL_WIDTH = 64, 4096, 1 / 16  # sub-balls of [lo, hi] bounding the derivative suprema


@dataclass(frozen=True, eq=False)
class SmoothFunction:
    """A smooth real function in arb (see the module docstring).

    Attributes
    ----------
    name
        Name, for messages.
    point
        ``arb -> arb``: an enclosure of ``f`` over a ball.
    series
        ``arb_series -> arb_series``: the Taylor series of ``f`` at a ball.
    monotone
        ``1`` if ``f`` is non-decreasing on its domain, ``-1`` if non-increasing, ``0`` otherwise.
    """

    name: str
    point: Callable[[Any], Any]
    series: Callable[[Any], Any]
    monotone: int = 1


@dataclass(frozen=True)
class DomainConstants:
    """Enclosures over a domain ``[lo, hi]`` around ``v0``: each pair is ``(lower, upper)``, binary64."""

    chord: tuple[float, float]
    """Bounds on the chord slopes ``(f(v) - f(v0)) / (v - v0)``."""
    remainder: tuple[float, float]
    """Bounds on ``(f(v) - f(v0) - f'(v0) (v - v0)) / (v - v0)^2``."""
    output: tuple[float, float]
    """Bounds on ``f(v)``."""


def down(x: arb) -> float:
    """A binary64 number ``<=`` every point of the ball ``x``."""
    return float(np.nextafter(float(x.lower()), -np.inf))


def up(x: arb) -> float:
    """A binary64 number ``>=`` every point of the ball ``x``."""
    return float(np.nextafter(float(x.upper()), np.inf))


def _ball(lo: float, hi: float) -> arb:
    """An arb ball containing ``[lo, hi]``."""
    return arb(lo).union(arb(hi))


def taylor(fn: SmoothFunction, x: arb, n: int) -> list[arb]:
    """Enclosures of ``f^(k)(x) / k!`` for ``k < n`` over the ball ``x`` (unbounded balls where ``f`` is not analytic
    on ``x``, e.g. ``sqrt`` at 0)."""
    try:
        c = fn.series(arb_series([x, 1], prec=n)).coeffs()
    except (ValueError, ZeroDivisionError):  # arb refuses a series that does not exist (1 / X at a ball holding 0)
        return [arb("inf")] * n  # unbounded, not zero: no bound is known there
    return [arb(0) if k >= len(c) else c[k] if c[k].is_finite() else arb("inf") for k in range(n)]


@functools.lru_cache(maxsize=None)
def at_point(fn: SmoothFunction, v0: float) -> tuple[float, float]:
    """``(f(v0), f'(v0))`` rounded to the nearest binary64 numbers (exact where they are binary64 numbers)."""
    with ctx.workprec(PREC):
        c = taylor(fn, arb(v0), 2)
        return float(c[0].mid()), float(c[1].mid())


def derivative_bounds(fn: SmoothFunction, lo: float, hi: float, orders: tuple[int, ...]) -> dict[int, float]:
    """Upper bounds on ``sup |f^(k)|`` over ``[lo, hi]`` for each ``k`` in ``orders`` (``inf`` where unbounded)."""
    n = int(min(MAX_BALLS, max(MIN_BALLS, math.ceil((hi - lo) / BALL_WIDTH))))
    edges = np.linspace(lo, hi, n + 1) if hi > lo else np.array([lo, hi])
    out = dict.fromkeys(orders, 0.0)
    with ctx.workprec(PREC):
        for a, b in zip(edges[:-1], edges[1:]):
            c = taylor(fn, _ball(float(a), float(b)), max(orders) + 1)
            for k in orders:
                out[k] = max(out[k], float(np.nextafter(float(c[k].abs_upper()), np.inf)) * math.factorial(k))
    return out


def _grid(lo: float, hi: float, v0: float, n: int) -> np.ndarray:
    """Nodes ``lo = t_0 < ... < t_m = hi`` with ``v0`` a node, about ``n`` intervals in all."""
    width = hi - lo
    left = max(1, round(n * (v0 - lo) / width)) if v0 > lo else 0
    right = max(1, n - left) if hi > v0 else 0
    parts = [np.linspace(lo, v0, left + 1)[:-1]] if left else []
    parts.append(np.linspace(v0, hi, right + 1) if right else np.array([v0]))
    return np.concatenate(parts)


def _spacing(nodes: np.ndarray) -> float:
    """An upper bound on the largest distance between neighbouring nodes (the float differences widened)."""
    return float(np.max(np.diff(nodes))) * (1 + 2.0 ** -50) if nodes.size > 1 else 0.0


def _nodes_for(width: float, curvature: float) -> int:
    """Grid intervals that make ``width^2 / (8 n^2) curvature`` about :data:`TOL`."""
    if not np.isfinite(curvature):
        return MAX_NODES
    return int(min(MAX_NODES, max(MIN_NODES, math.ceil(width * math.sqrt(curvature / (8 * TOL))))))


def output_bounds(fn: SmoothFunction, lo: float, hi: float) -> tuple[float, float]:
    """Binary64 bounds on ``f`` over ``[lo, hi]`` (in ``fn``'s domain)."""
    return _output_bounds(fn, float(lo), float(hi))


@functools.lru_cache(maxsize=4096)
def _output_bounds(fn: SmoothFunction, lo: float, hi: float) -> tuple[float, float]:
    with ctx.workprec(PREC):
        if fn.monotone:
            a, b = fn.point(arb(lo)), fn.point(arb(hi))
            a, b = (a, b) if fn.monotone > 0 else (b, a)
            return down(a), up(b)
        k2 = derivative_bounds(fn, lo, hi, (2,))[2]
        nodes = _grid(lo, hi, lo, _nodes_for(hi - lo, k2))
        margin = _spacing(nodes) ** 2 / 8 * k2
        vals = [fn.point(arb(float(t))) for t in nodes]
        low = min(float(v.lower()) for v in vals) - margin * (1 + 1e-12)
        high = max(float(v.upper()) for v in vals) + margin * (1 + 1e-12)
        return float(np.nextafter(low, -np.inf)), float(np.nextafter(high, np.inf))


def domain_constants(fn: SmoothFunction, lo: float, hi: float, v0: float) -> DomainConstants:
    """:class:`DomainConstants` of ``fn`` over ``[lo, hi]`` (widened to contain ``v0``), proven as the module says."""
    lo, hi, v0 = float(min(lo, v0)), float(max(hi, v0)), float(v0)
    return _domain_constants(fn, lo, hi, v0)


@functools.lru_cache(maxsize=4096)
def _domain_constants(fn: SmoothFunction, lo: float, hi: float, v0: float) -> DomainConstants:
    k = derivative_bounds(fn, lo, hi, (3, 4))
    nodes = _grid(lo, hi, v0, _nodes_for(hi - lo, max(k[3] / 3, k[4] / 12)))
    h2 = _spacing(nodes) ** 2 / 8
    q_margin, r_margin = h2 * k[3] / 3 * (1 + 1e-12), h2 * k[4] / 12 * (1 + 1e-12)
    with ctx.workprec(PREC):
        x0 = arb(v0)
        f0, f1, f2 = taylor(fn, x0, 3)
        q_lo = q_hi = r_lo = r_hi = None
        for t in nodes:
            if t == v0:
                q, r = f1, f2
            else:
                d = arb(float(t)) - x0
                q = (fn.point(arb(float(t))) - f0) / d
                r = (q - f1) / d
            ql, qh, rl, rh = float(q.lower()), float(q.upper()), float(r.lower()), float(r.upper())
            q_lo = ql if q_lo is None else min(q_lo, ql)
            q_hi = qh if q_hi is None else max(q_hi, qh)
            r_lo = rl if r_lo is None else min(r_lo, rl)
            r_hi = rh if r_hi is None else max(r_hi, rh)
    assert q_lo is not None and q_hi is not None and r_lo is not None and r_hi is not None
    return DomainConstants(_widen(q_lo, q_hi, q_margin), _widen(r_lo, r_hi, r_margin), output_bounds(fn, lo, hi))


def _widen(low: float, high: float, margin: float) -> tuple[float, float]:
    """``[low - margin, high + margin]`` rounded outward (``low``/``high`` are nearest roundings of ball ends)."""
    return (float(np.nextafter(np.nextafter(low, -np.inf) - margin, -np.inf)),
            float(np.nextafter(np.nextafter(high, np.inf) + margin, np.inf)))
