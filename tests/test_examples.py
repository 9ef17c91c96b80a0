"""The paper's two small examples end to end: mass-spring-damper (GAS) and Example 1 (never certified)."""
from __future__ import annotations

import numpy as np
import pytest

from nnsos.examples import counterexample, get_example
from nnsos.io.problem_file import load_problem
from nnsos.problem import run_method

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def msd_result():
    return run_method(get_example("msd"))


def test_msd_is_certified_gas(msd_result):
    r = msd_result
    assert r.verdict == "GAS", r.reason
    assert r.solver_status == "optimal"
    assert r.checks["sound"] is True
    assert r.checks["simulation"]["n_samples"] >= 10_000
    assert r.checks["simulation_violations"] == 0
    # the remainder Gram matrix has a margin that covers the residual bound
    cert = r.checks["certificate"]["identities"][0]
    assert cert["gram_min_eig"] > cert["margin_needed"] > 0


def test_msd_lyapunov_matrix_same_order_as_paper(msd_result):
    # paper: diagonal of P on [x1, x2, x1^2, x1x2, x2^2] = 1.29e3, 1.60e3, 1.42e2, 4.80e2, 5.67e2
    eig = np.array(msd_result.extra["lyapunov_gram"]["P_eigenvalues"])
    assert eig.min() > 10 and eig.max() < 1e4
    p = np.array(msd_result.extra["lyapunov_gram"]["P"])
    assert np.all(np.diag(p) > 10) and np.diag(p).max() < 1e4


def test_msd_lyapunov_decreases_on_fresh_samples(msd_result):
    loop = get_example("msd").loop
    v = msd_result.lyapunov
    x = np.random.default_rng(123).uniform(-50, 50, size=(2000, 2))
    margin = v(x) - v(loop.step(x)) - np.sum(x * x, axis=1)
    assert np.all(margin >= -1e-7 * (1 + v(x)))


def test_msd_problem_file_matches_builtin():
    r = run_method(load_problem(ROOT / "problems" / "msd.yaml"))
    assert r.verdict == "GAS"
    builtin = get_example("msd").loop
    yaml_loop = load_problem(ROOT / "problems" / "msd.yaml").loop
    x = np.random.default_rng(0).normal(size=(50, 2)) * 3
    assert np.max(np.abs(builtin.step(x) - yaml_loop.step(x))) < 1e-6


def test_counterexample_paper_identity_holds():
    lhs, sos = counterexample.paper_identity()
    assert (lhs - sos).max_abs_coef() < 1e-12


@pytest.mark.parametrize("sublevel", ["fixed", "bisection"])
def test_counterexample_local_not_certified(sublevel):
    p = get_example("counterexample")
    p.settings.local.sublevel = sublevel
    r = run_method(p, "local")
    assert r.verdict == "not_certified"
    assert r.lyapunov is None and r.region is None


def test_counterexample_local_sdp_alone_is_feasible_but_no_certificate():
    r = run_method(get_example("counterexample"), "local-sdp-only")
    assert r.solver_status == "optimal"
    assert r.checks["sound"] is True  # the identity itself is proven ...
    assert r.verdict == "not_certified"  # ... and still proves nothing
    assert "alone is no certificate" in r.reason


def test_counterexample_global_not_certified():
    assert run_method(get_example("counterexample"), "global").verdict == "not_certified"
