"""Determinism: the same inputs and seed give the same verdict and the same numbers (to 1e-9).

Timings are excluded. Covers the global analysis of the paper's mass-spring-damper (solve, certificate check,
simulation), the serialized certificate, and the independent re-check of ``nnsos check``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from nnsos.check.recheck import recheck
from nnsos.sources import rebuild
from nnsos.examples import get_example
from nnsos.problem import run_method

TOL = 1e-9
SKIP = {"timing", "build_seconds"}


def assert_same(a, b, where: str = "") -> None:
    """Recursive equality: numbers to ``TOL`` (relative, absolute below 1), everything else exactly."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            if k not in SKIP:
                assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple, np.ndarray)):
        assert len(a) == len(b), f"{where}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, (bool, np.bool_)) or a is None or isinstance(a, str):
        assert a == b, f"{where}: {a!r} != {b!r}"
    elif isinstance(a, (int, float, np.integer, np.floating)):
        x, y = float(a), float(b)
        if math.isnan(x) or math.isinf(x):
            assert (math.isnan(x) and math.isnan(y)) or x == y, f"{where}: {x} != {y}"
        else:
            assert abs(x - y) <= TOL * max(1.0, abs(x), abs(y)), f"{where}: {x!r} != {y!r}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


@pytest.fixture(scope="module")
def two_runs():
    problem = get_example("msd")
    return problem, run_method(problem, "global"), run_method(get_example("msd"), "global")


def test_same_verdict_and_numbers(two_runs):
    _, r1, r2 = two_runs
    assert r1.verdict == r2.verdict == "GAS"
    d1, d2 = r1.to_dict(), r2.to_dict()
    assert "timing" in d1
    assert_same(d1, d2, "result")
    np.testing.assert_allclose(r1.lyapunov.coefs, r2.lyapunov.coefs, rtol=TOL, atol=TOL)
    assert np.array_equal(r1.lyapunov.exps, r2.lyapunov.exps)
    assert r1.checks["residual_max"] == pytest.approx(r2.checks["residual_max"], rel=TOL, abs=TOL)


def test_same_certificate(two_runs):
    _, r1, r2 = two_runs
    assert list(r1.certificate) == list(r2.certificate) == ["decrease"]
    x1, x2 = r1.proofs[0].solution.x, r2.proofs[0].solution.x
    np.testing.assert_allclose(x1, x2, rtol=TOL, atol=TOL)
    assert_same(r1.certificate, r2.certificate, "certificate")


def test_recheck_deterministic(two_runs, tmp_path: Path):
    from nnsos.report.writer import write_json

    problem, r1, _ = two_runs
    data = write_json(r1, problem, tmp_path / "result.json")
    loaded = json.loads((tmp_path / "result.json").read_text())
    rep1 = recheck(loaded, samples=2000, seed=5, starts=3, rebuild=rebuild)
    rep2 = recheck(json.loads(json.dumps(data)), samples=2000, seed=5, starts=3, rebuild=rebuild)
    assert rep1["verdict"] == rep2["verdict"] == "confirmed"
    assert_same(rep1, rep2, "recheck")
