"""Rigorous bounds on the error of a semialgebraic approximation: :func:`sup_error_bound` and :func:`minimax_c`.

These are the machinery behind the ``Delta`` of the constant-Delta enclosures ``tanh_delta``, ... in
:mod:`nnsos.models.enclosures` (which cannot prove asymptotic stability, as they do not vanish at the
equilibrium): an enclosure ``y = approx(v) + delta`` of a true activation ``f`` is sound when
``delta^2 <= Delta`` holds for ``delta = f - approx`` on the whole domain, and :func:`sup_error_bound` gives
``sqrt(Delta)``. :func:`minimax_c` tunes an enclosure's constant ``c`` to make that bound as small as possible
(it reproduces ``C_ARCTAN`` and the minimax value of ``C_TANH``).

How ``Delta`` is made provably valid. Let ``e = f - approx``. On a grid ``t_0 < ... < t_m`` (``sinh``-spaced,
so dense near 0 and geometric far out, with a node at 0) each interval ``[a, b]`` lies on one side of 0, where
``f'`` and ``approx'`` are both monotone (checked analytically for each pair in :mod:`nnsos.models.enclosures`).
Hence ``L_ab = max |f'(s) - approx'(t)|`` over the corners ``s, t in {a, b}`` bounds ``|e'|`` on ``[a, b]``,
and ``|e(x)| <= min(|e(a)| + L_ab (x - a), |e(b)| + L_ab (b - x)) <= (|e(a)| + |e(b)| + L_ab (b - a)) / 2``.
Beyond the last node ``X`` (when the domain is all of R) both functions approach the same asymptote
monotonically from the same side, so ``|e| <= max(gap_f(X), gap_approx(X))`` (the enclosures' ``tail``
methods). The bound is multiplied by ``1 + SAFETY_REL`` (``1e-6``) and increased by ``SAFETY_ABS``
(``1e-12``), which dominates the rounding of the (stably evaluated) float64 computation, and squared to give
``Delta``. With a ``domain_bound`` the grid ends there and no tail is needed.

:func:`cached_sup_error` applies :func:`sup_error_bound` to an enclosure and memoises the result per class and
parameters in ``_SUP_CACHE`` (it backs the enclosures' ``sup_error`` property).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np
from scipy.optimize import minimize_scalar

if TYPE_CHECKING:
    from nnsos.models.enclosures import Enclosure

SAFETY_REL, SAFETY_ABS = 1e-6, 1e-12
_GRID_STEP, _GRID_REACH = 1e-4, 1e6  # sinh-grid step and reach, in units of the function's length scale
_SUP_CACHE: dict[tuple, float] = {}


def sup_error_bound(error: Callable[[np.ndarray], np.ndarray],
                    derivatives: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                    tail: Callable[[float], float], scale: float, domain_bound: float | None = None) -> float:
    """Rigorous upper bound on ``sup |f - approx|`` over ``|v| <= domain_bound`` (all of R for ``None``).

    Parameters
    ----------
    error
        ``v -> f(v) - approx(v)``, evaluated stably.
    derivatives
        ``v -> (f'(v), approx'(v))``; both must be monotone on ``(-inf, 0]`` and on ``[0, inf)``.
    tail
        ``X -> bound on |f - approx|`` over ``|v| >= X`` (used only without ``domain_bound``).
    scale
        Length scale of the functions (grid spacing near 0 is ``scale * 1e-4``).
    domain_bound
        Half-width of the domain, or ``None`` for all of R.

    Returns
    -------
    float
        The bound including the safety factor described in the module docstring.
    """
    reach = scale * _GRID_REACH if domain_bound is None else float(domain_bound)
    n = int(np.ceil(np.arcsinh(reach / scale) / _GRID_STEP))
    half = scale * np.sinh(np.linspace(0.0, np.arcsinh(reach / scale), n + 1))
    half[-1] = reach
    best = 0.0
    for side in (half, -half):
        a, b = side[:-1], side[1:]
        e = np.abs(error(side))
        fa, ga = derivatives(a)
        fb, gb = derivatives(b)
        lip = np.max(np.abs(np.stack([fa - ga, fa - gb, fb - ga, fb - gb])), axis=0)
        best = max(best, float(np.max((e[:-1] + e[1:] + lip * np.abs(b - a)) / 2)))
    if domain_bound is None:
        best = max(best, float(tail(reach)))
    return best * (1 + SAFETY_REL) + SAFETY_ABS


def cached_sup_error(act: Enclosure) -> float:
    """:func:`sup_error_bound` of the enclosure ``act``, computed once per ``(class name, parameters)``.

    Parameters
    ----------
    act
        An enclosure of :mod:`nnsos.models.enclosures`; its ``error``, ``slopes``, ``tail``, ``scale``
        and ``domain_bound`` are the arguments of :func:`sup_error_bound`, ``params()`` is the cache key.

    Returns
    -------
    float
        ``sqrt(Delta)`` of ``act``.
    """
    key = (type(act).__name__, tuple(sorted(act.params().items())))
    if key not in _SUP_CACHE:
        _SUP_CACHE[key] = sup_error_bound(act.error, act.slopes, act.tail, act.scale, act.domain_bound)
    return _SUP_CACHE[key]


def minimax_c(cls: type[Enclosure], bracket: tuple[float, float] = (0.05, 5.0), **params) -> float:
    """The ``c`` minimising the rigorous error bound of enclosure class ``cls`` (e.g. ``C_ARCTAN``).

    Parameters
    ----------
    cls
        :class:`TanhEnclosure`, :class:`SigmoidEnclosure`, :class:`ArctanEnclosure` or :class:`SoftplusEnclosure`.
    bracket
        Search interval for ``c``.
    params
        Other constructor arguments (e.g. ``domain_bound``).
    """
    field_name = {"tanh_delta": "c_tanh", "sigmoid_delta": "c_tanh", "arctan_delta": "c_arctan",
                  "softplus_delta": "c_sp"}[cls.name]
    res = minimize_scalar(lambda c: cls(**{field_name: c}, **params).sup_error, bounds=bracket,
                          method="bounded", options={"xatol": 1e-5})
    return float(res.x)
