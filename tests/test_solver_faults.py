"""Solver faults never lead to a stability verdict (analysis level, through the mock backend)."""
from __future__ import annotations

import numpy as np
import pytest

from nnsos.examples import get_example
from nnsos.problem import run_method
from nnsos.solvers.base import SolverResult, Status
from nnsos.solvers.mock_backend import MockBackend


def _answer(status: Status, make_x):
    def respond(data, options):
        return SolverResult(status, make_x(data), "mock", status.value, 0.0)
    return respond


FAULTS = [(s, lambda d: None) for s in Status if s not in (Status.OPTIMAL, Status.INACCURATE)]
FAULTS += [(Status.OPTIMAL, lambda d: np.full(d.n, np.nan)),             # NaNs
           (Status.OPTIMAL, lambda d: np.zeros(d.n)),                    # violates the identities
           (Status.OPTIMAL, lambda d: -np.ones(d.n)),                    # wrong sign: negative Gram diagonals
           (Status.INACCURATE, lambda d: np.random.default_rng(0).normal(size=d.n))]


@pytest.mark.parametrize("status,make_x", FAULTS, ids=[f"{s.value}-{i}" for i, (s, _) in enumerate(FAULTS)])
@pytest.mark.parametrize("example,method", [("msd", "global"), ("sat1d", "local"), ("sat1d", "sequential")])
def test_faulty_solver_never_certifies(example, method, status, make_x):
    with MockBackend.preset(_answer(status, make_x)):
        result = run_method(get_example(example), method, solver="mock")
    assert result.verdict == "not_certified", result.reason
