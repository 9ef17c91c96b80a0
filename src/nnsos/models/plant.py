"""Plants with smooth nonlinearities in lifted polynomial form (``x+ = f(x, u, s)``).

A plant such as ``w + 0.02*(20*sin(theta) - 2.667*w + 26.67*u)`` is polynomial once each non-polynomial
sub-expression is a *lifting variable*: ``s1 = sin(theta)``. Each lift ``s_k = function(arg_k)`` has an argument
affine in the states, the inputs and the earlier lifts; the closed-loop builders (:mod:`nnsos.models.builders`)
turn it into a neuron with that activation and that pre-activation.

Two functions are defined only where their argument is bounded away from a singular point: ``reciprocal``
(``1 / arg``, parameters ``sign`` and ``min_abs``: ``sign * arg >= min_abs > 0``) and ``sqrt`` (parameter
``min_arg``: ``arg >= min_arg > 0``). :class:`PlantExpressions` proves these claims itself, by ball arithmetic
(python-flint ``arb``) with the states and inputs unbounded and each earlier lift in its proven range
(:func:`lift_ranges`), so hand-built expressions are as safe as parsed ones.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import NamedTuple

from nnsos.errors import DimensionError, InputError
from nnsos.poly.polynomial import Polynomial

PLANT_FUNCTIONS = ("sin", "cos", "tanh", "exp", "sigmoid", "sqrt", "reciprocal", "univariate")
_PARAMS = {"reciprocal": {"sign", "min_abs"}, "sqrt": {"min_arg"}, "univariate": {"expr"}}


class Interval(NamedTuple):
    """A closed interval ``[lo, hi]`` of floats, possibly with infinite ends."""

    lo: float
    hi: float


WHOLE_LINE = Interval(-math.inf, math.inf)


def _down(x) -> float:
    """A float below every point of the ``arb`` ball ``x``: ``float(x.lower())``, stepped down until it is
    (``-inf`` for a ball without a finite lower end)."""
    from flint import arb

    lo = x.lower()
    f = float(lo)
    if math.isnan(f) or math.isinf(f):
        return sys.float_info.max if f == math.inf else -math.inf
    while not arb(f) <= lo:
        f = math.nextafter(f, -math.inf)
    return f


def _up(x) -> float:
    """A float above every point of the ``arb`` ball ``x`` (``inf`` for one without a finite upper end)."""
    return -_down(-x)


def _monotone(fn, iv: Interval, at_minus_inf: float, at_plus_inf: float) -> Interval:
    """``[fn(lo), fn(hi)]`` for a non-decreasing ``fn`` on ``arb`` balls, with its limits at infinite ends."""
    from flint import arb

    lo = at_minus_inf if iv.lo == -math.inf else _down(fn(arb(iv.lo)))
    hi = at_plus_inf if iv.hi == math.inf else _up(fn(arb(iv.hi)))
    return Interval(lo, hi)


def affine_range(arg: Polynomial, n_free: int, ranges: list[Interval]) -> Interval:
    """Enclosure of an affine polynomial whose first ``n_free`` variables are unbounded and whose next ones
    lie in ``ranges`` (exact float coefficients, ball arithmetic, rounded outward)."""
    from flint import arb

    lo = hi = arb(arg.coefficient([0] * arg.nvars))
    low_inf = high_inf = False
    for e, c in zip(arg.exps, arg.coefs):
        if e.sum() == 0:
            continue
        j = int(e.argmax())
        if j < n_free:
            return WHOLE_LINE
        r = ranges[j - n_free]
        a, b = (r.lo, r.hi) if c > 0 else (r.hi, r.lo)
        if math.isinf(a):
            low_inf = True
        else:
            lo = lo + arb(float(c)) * arb(a)
        if math.isinf(b):
            high_inf = True
        else:
            hi = hi + arb(float(c)) * arb(b)
    return Interval(-math.inf if low_inf else _down(lo), math.inf if high_inf else _up(hi))


def lift_range(function: str, arg_range: Interval) -> Interval:
    """Enclosure of ``function(arg)`` for ``arg`` in ``arg_range`` (which, for ``reciprocal`` and ``sqrt``,
    must exclude the singular point: see :func:`proven_params`)."""
    if function in ("sin", "cos"):
        return Interval(-1.0, 1.0)
    if function == "univariate":  # a one-variable function with nothing known about it on all of R
        return WHOLE_LINE
    if function == "tanh":
        return _monotone(lambda a: a.tanh(), arg_range, -1.0, 1.0)
    if function == "sigmoid":
        return _monotone(lambda a: 1 / (1 + (-a).exp()), arg_range, 0.0, 1.0)
    if function == "exp":
        return _monotone(lambda a: a.exp(), arg_range, 0.0, math.inf)
    if function == "sqrt":
        return _monotone(lambda a: a.sqrt(), arg_range, 0.0, math.inf)
    if function == "reciprocal":  # -1/v increases on either side of 0, so 1/v lies in [1/hi, 1/lo]
        neg = _monotone(lambda a: -1 / a, arg_range, 0.0, 0.0)
        return Interval(-neg.hi, -neg.lo)
    raise InputError(f"plant lift: unknown function {function!r}; expected one of {', '.join(PLANT_FUNCTIONS)}")


def proven_params(function: str, arg_range: Interval) -> dict | None:
    """The parameters ``reciprocal`` and ``sqrt`` need, proven from ``arg_range`` (``None``: not provable);
    ``{}`` for the other functions."""
    if function == "reciprocal":
        if arg_range.lo > 0:
            return {"sign": 1, "min_abs": arg_range.lo}
        if arg_range.hi < 0:
            return {"sign": -1, "min_abs": -arg_range.hi}
        return None
    if function == "sqrt":
        return {"min_arg": arg_range.lo} if arg_range.lo > 0 else None
    return {}


@dataclass(frozen=True)
class PlantLift:
    """A lifting variable ``s = function(arg)``.

    Parameters
    ----------
    function
        One of :data:`PLANT_FUNCTIONS` (an activation name of :mod:`nnsos.models.activations`).
    params
        The activation's parameters (``reciprocal``: ``sign``, ``min_abs``; ``sqrt``: ``min_arg``).
    arg
        Affine polynomial in ``[states, inputs, lifts]`` that reads only earlier lifts.
    text
        The sub-expression it stands for, for messages and reports.
    """

    function: str
    params: dict
    arg: Polynomial
    text: str

    def activation_spec(self) -> dict:
        """``{"name": function, **params}``, for :func:`~nnsos.models.activations.make_activation`."""
        return {"name": self.function, **self.params}


@dataclass
class PlantExpressions:
    """``x+ = f(x, u, s)``: one polynomial per state in ``[states, inputs, lifts]``, the lifts, and polynomial
    equalities between the variables that hold exactly (``relations``, e.g. ``sin^2 + cos^2 - 1``).

    Construction checks the variable counts, that every lift's argument is affine and reads only earlier
    lifts, and proves each ``reciprocal``'s and ``sqrt``'s parameters (:func:`lift_ranges`).
    """

    polys: list[Polynomial]
    lifts: list[PlantLift] = field(default_factory=list)
    relations: list[Polynomial] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.polys:
            raise DimensionError("plant: expected one polynomial per state, got none")
        nv = self.polys[0].nvars
        if self.n_inputs < 0:
            raise DimensionError(f"plant: {nv} variables cannot hold {self.n} states and {len(self.lifts)} lifts")
        for what, polys in (("plant.dynamics", self.polys), ("plant.relations", self.relations),
                            ("plant.lifts", [lift.arg for lift in self.lifts])):
            for i, p in enumerate(polys):
                if p.nvars != nv:
                    raise DimensionError(f"{what}[{i}]: expected a polynomial in {nv} variables [states, inputs, "
                                         f"lifts], got {p.nvars}")
        for name, names, size in (("states", self.states, self.n), ("inputs", self.inputs, self.n_inputs)):
            if names and len(names) != size:
                raise DimensionError(f"plant.{name}: expected {size} names, got {len(names)}")
        lift_ranges(self.lifts, self.n + self.n_inputs)

    @property
    def n(self) -> int:
        """Number of states."""
        return len(self.polys)

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return self.polys[0].nvars - self.n - len(self.lifts)


def lift_ranges(lifts: list[PlantLift], n_free: int) -> list[Interval]:
    """Proven enclosures of the lifts over all states and inputs (the first ``n_free`` variables).

    Raises :class:`~nnsos.errors.InputError` for an argument that is not affine or reads a later lift, an
    unknown function or parameter, or a ``reciprocal``/``sqrt`` whose parameters do not follow from the ranges.
    """
    ranges: list[Interval] = []
    for k, lift in enumerate(lifts):
        where = f"plant lift {k + 1} ({lift.text})"
        if lift.function not in PLANT_FUNCTIONS:
            raise InputError(f"{where}: unknown function {lift.function!r}; expected one of "
                             f"{', '.join(PLANT_FUNCTIONS)}")
        used = lift.arg.variables_used()
        if lift.arg.degree > 1 or (used.size and int(used.max()) >= n_free + k):
            raise InputError(f"{where}: the argument must be affine in the states, inputs and earlier lifts")
        unknown = sorted(set(lift.params) - _PARAMS.get(lift.function, set()))
        if unknown:
            raise InputError(f"{where}: unknown parameter(s) {', '.join(unknown)} for {lift.function}")
        arg_range = affine_range(lift.arg, n_free, ranges)
        proven = proven_params(lift.function, arg_range)
        if proven is None or not _implied(lift.function, lift.params, proven):
            raise InputError(f"{where}: parameters {lift.params} do not follow from the argument's proven range "
                             f"[{arg_range.lo:g}, {arg_range.hi:g}]")
        ranges.append(lift_range(lift.function, arg_range))
    return ranges


def _implied(function: str, claimed: dict, proven: dict) -> bool:
    """Whether the claimed parameters are no stronger than the proven ones."""
    if function == "reciprocal":
        return (set(claimed) == {"sign", "min_abs"} and claimed["sign"] == proven["sign"]
                and 0 < claimed["min_abs"] <= proven["min_abs"])
    if function == "sqrt":
        return set(claimed) == {"min_arg"} and 0 < claimed["min_arg"] <= proven["min_arg"]
    if function == "univariate":  # its expression; its cuts refuse a domain where it is not finite
        return set(claimed) == {"expr"} and isinstance(claimed["expr"], str)
    return not claimed
