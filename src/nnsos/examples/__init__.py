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


EXAMPLES: dict[str, Callable[[], Problem]] = {"msd": _msd, "counterexample": _counterexample}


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
