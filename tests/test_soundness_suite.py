"""Soundness suite (issue "Trustworthy under bad input, solver faults and doubt", item 4).

Every loop of :mod:`soundness_suite` is run with every method. Conservatism is allowed (a stable loop may be
``not_certified``); a false certificate is not:

* an ``"unstable"`` loop is never ``GAS``/``LAS``, an ``"LAS"`` loop is never ``GAS``;
* whenever a method certifies a region, 5,000 states sampled uniformly in it (inside the problem's box) all
  converge to the origin in simulation; a ``GAS`` verdict is checked the same way on the box and beyond.

The truth labels themselves are checked by simulation, independently of nnsos' analyses.
"""
from __future__ import annotations

import numpy as np
import pytest

from nnsos.check.simulation import converged, sample_region
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.problem import METHODS, run_method
from soundness_suite import LOOPS, TRUTHS, justification

REGION_SAMPLES = 5_000
STEPS = 2_000  # the mass-spring-damper contracts by about 0.98 per step


def _steps(problem) -> int:
    return STEPS if problem.name == "msd" else 400


def _converged(loop, x0: np.ndarray, steps: int) -> np.ndarray:
    """:func:`converged` after ``steps`` steps, simulating the slow states only (600 steps settle most)."""
    ok = converged(loop, x0, steps=min(steps, 600))
    if steps > 600 and not ok.all():
        ok[~ok] = converged(loop, x0[~ok], steps=steps)
    return ok


# ----------------------------------------------------------------------------------- the analyses themselves
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", list(LOOPS))
def test_no_false_certificate(name, method):
    problem, truth = LOOPS[name]()
    result = run_method(problem, method)
    detail = (name, truth, method, result.verdict, result.reason, result.checks.get("residual_max"),
              result.checks.get("gram_min_eig"))
    assert result.verdict in ("GAS", "LAS", "not_certified"), detail
    if truth == "unstable":
        assert not result.certified, detail
    if truth == "LAS":
        assert result.verdict != "GAS", detail
    if not result.certified:
        return
    lo, hi = problem.box
    steps = _steps(problem)
    if result.region is not None:
        sets = build_loop_sets(problem.loop)
        level = result.region_level
        f = sets.evaluator(result.region, result.region_vars)
        pts = sample_region(lambda x: f(x) <= level, lo, hi, REGION_SAMPLES, seed=11)
        assert pts.shape[0] == REGION_SAMPLES, (detail, "certified region too small to sample", pts.shape)
        # and wherever the region reaches beyond the box (three times the box, 1,000 more states at most)
        wide = sample_region(lambda x: (f(x) <= level) & np.any((x < lo) | (x > hi), axis=1), 3 * lo, 3 * hi,
                             1_000, seed=13, max_rounds=5)
        pts = np.vstack([pts, wide])
        ok = _converged(problem.loop, pts, steps)
        assert ok.all(), (detail, "certified region contains non-converging states", pts[~ok][:5])
    if result.verdict == "GAS":
        rng = np.random.default_rng(12)
        pts = np.vstack([rng.uniform(s * lo, s * hi, size=(1_000, lo.size)) for s in (1.0, 10.0)])
        ok = _converged(problem.loop, pts, steps)
        assert ok.all(), (detail, "GAS certified but states do not converge", pts[~ok][:5])


# ----------------------------------------------------------------------------------- the truth labels
def test_suite_size_and_labels():
    truths = {name: make()[1] for name, make in LOOPS.items()}
    assert len(truths) >= 15
    assert set(truths.values()) == set(TRUTHS)
    assert sum(t == "unstable" for t in truths.values()) >= 8
    for name in LOOPS:
        assert justification(name), name


@pytest.mark.parametrize("name", list(LOOPS))
def test_truth_label_by_simulation(name):
    problem, truth = LOOPS[name]()
    loop, (lo, hi) = problem.loop, problem.box
    loop.check_equilibrium()
    rng = np.random.default_rng(5)
    near = rng.uniform(-1e-2, 1e-2, size=(500, loop.n))
    near = near[np.linalg.norm(near, axis=1) > 2e-3]  # converged() counts |x| < 1e-3 as converged
    steps = _steps(problem)
    if truth == "unstable":
        assert not _converged(loop, near, steps).all(), "some state near the origin must fail to converge"
        return
    assert _converged(loop, near, steps).all(), "the origin must attract every nearby state"
    box = rng.uniform(lo, hi, size=(1_000, loop.n))
    if truth == "LAS":
        assert not _converged(loop, box, steps).all(), "an LAS loop must have non-converging states in its box"
    else:
        pts = np.vstack([box, rng.uniform(10 * lo, 10 * hi, size=(1_000, loop.n))])
        assert _converged(loop, pts, steps).all(), "a GAS loop must attract every sampled state"


def test_limit_cycle_trajectories_leave_the_origin():
    """Near 0 the limit-cycle loop spirals out onto the attracting unit circle."""
    loop = LOOPS["limit_cycle"]()[0].loop
    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    x0 = 1e-3 * np.column_stack([np.cos(ang), np.sin(ang)])
    traj = loop.simulate(x0, 200)
    radius = np.linalg.norm(traj, axis=2)
    assert np.all(np.abs(radius[-1] - 1.0) < 1e-6)
    growing = radius[:-1] < 0.99
    assert np.all(np.diff(radius, axis=0)[growing] > 0)  # r+ = r (1.2 - 0.2 r^2) > r for 0 < r < 1
    far = loop.simulate(1.4 * np.column_stack([np.cos(ang), np.sin(ang)]), 200)
    assert np.all(np.abs(np.linalg.norm(far[-1], axis=1) - 1.0) < 1e-6)  # attracting from outside too


@pytest.mark.parametrize("name, roa", [("sat1d", 2.0), ("sat_strong_big_q", 1.5), ("cubic_relu", 1 / np.sqrt(2))])
def test_exact_regions_of_attraction(name, roa):
    loop = LOOPS[name]()[0].loop
    inside = np.linspace(-roa, roa, 2_001)[1:-1, None] * (1 - 1e-6)
    outside = np.concatenate([np.linspace(roa, 2 * roa, 500), np.linspace(-2 * roa, -roa, 500)])[:, None] * (1 + 1e-6)
    assert converged(loop, inside, steps=2_000).all()
    assert not converged(loop, outside).any()


def test_saturated_lqr_has_an_invariant_unbounded_set():
    """x2 >= 2 is invariant for the saturated LQR loops: they cannot be globally stable."""
    for name in ("sat_lqr", "sat_lqr_relu_pair"):
        loop = LOOPS[name]()[0].loop
        rng = np.random.default_rng(1)
        x = np.column_stack([rng.uniform(-50, 50, 1_000), rng.uniform(2, 50, 1_000)])
        for _ in range(50):
            x = loop.step(x)
            assert np.all(x[:, 1] >= 2.0 - 1e-12), name


@pytest.mark.parametrize("name, rho", [("lin_expanding", 1.2), ("lin_spiral_out", 1.05), ("lin_identity", 1.0),
                                       ("lin_rotation", 1.0), ("lin_jordan", 1.0), ("cubic_marginal", 1.0),
                                       ("limit_cycle", 1.2), ("sat_weak", 1.1),
                                       ("backward_euler_unstable", 1 / 0.9), ("counterexample", 2.0),
                                       ("lin_stable", np.sqrt(0.42))])
def test_spectral_radii(name, rho):
    a = LOOPS[name]()[0].loop.linearization()
    assert max(abs(np.linalg.eigvals(a))) == pytest.approx(rho, rel=1e-6)


@pytest.mark.parametrize("name", ["relu_one_sided", "leaky_one_sided", "relu_marginal_one_sided", "relu_one_sided_2d"])
def test_one_sided_loops_look_stable_when_linearised(name):
    """The ReLU kink hides the instability from the (one-sided) linearisation: only x > 0 escapes."""
    loop = LOOPS[name]()[0].loop
    assert max(abs(np.linalg.eigvals(loop.linearization()))) < 1.0
    x0 = np.zeros((2, loop.n))
    x0[0, 0], x0[1, 0] = 0.01, -0.01
    assert converged(loop, x0).tolist() == [False, True]
