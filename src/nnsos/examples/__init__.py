"""Built-in examples: the paper's problems as code, each a function returning a :class:`~nnsos.problem.Problem`."""
from __future__ import annotations

from typing import Callable

import numpy as np

from nnsos.errors import InputError
from nnsos.problem import Problem


def _msd() -> Problem:
    from nnsos.examples import msd

    return Problem("msd", msd.build(), "global", box=(np.array([-6.0, -6.0]), np.array([6.0, 6.0])),
                   description="paper: implicit mass-spring-damper, global stability with a quartic V")


def _counterexample() -> Problem:
    from nnsos.examples import counterexample

    return Problem("counterexample", counterexample.build(), "local", region=counterexample.region(),
                   box=(np.array([-1.0]), np.array([1.0])), settings={"local": {"multiplier_degree": 6}},
                   description="paper Example 1: x+ = 2x over Q = {x^2 <= 1/4}; must never be certified")


def _sat1d() -> Problem:
    from nnsos.examples import saturated
    from nnsos.poly.polynomial import Polynomial

    (x,) = Polynomial.variables(1)
    return Problem("sat1d", saturated.sat1d(), "sequential", region=[2.25 - x * x],
                   box=(np.array([-3.0]), np.array([3.0])), settings={"local": {"lyapunov_degree": 4}},
                   description="x+ = 1.5x - sat(x): locally, not globally stable; region of attraction (-2, 2)")


def _sat_lqr() -> Problem:
    from nnsos.examples import saturated
    from nnsos.poly.polynomial import Polynomial

    x1, x2 = Polynomial.variables(2)
    return Problem("sat_lqr", saturated.sat_lqr(), "sequential", region=[1.0 - x1 * x1 / 4.0 - x2 * x2],
                   box=(np.array([-4.0, -2.0]), np.array([4.0, 2.0])), settings={"local": {"lyapunov_degree": 2, "multiplier_degree": 4}},
                   description="paper's saturated unstable plant with its LQR gain: local stability only")


EXAMPLES: dict[str, Callable[[], Problem]] = {"msd": _msd, "counterexample": _counterexample, "sat1d": _sat1d,
                                              "sat_lqr": _sat_lqr}


def get_example(name: str) -> Problem:
    """Build a built-in example by name."""
    if name not in EXAMPLES:
        raise InputError(f"unknown example {name!r}; available: {', '.join(sorted(EXAMPLES))}")
    problem = EXAMPLES[name]()
    problem.source = {"example": name}
    return problem


def describe() -> dict[str, str]:
    """Name -> one-line description of every example."""
    return {name: build().description for name, build in EXAMPLES.items()}
