"""Method ``iqc`` (quadratic-constraint ellipse, Yin et al. 2021) and Algorithm 1's start on kinks at the equilibrium."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nnsos.analysis.initial import initial_sigma_q, kinks_at_equilibrium
from nnsos.analysis.iqc import quadratic_lyapunov_P
from nnsos.analysis.options import IQCOptions, Settings
from nnsos.errors import InputError
from nnsos.models.activations import ReLU
from nnsos.models.loop import NeuralLoop
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import Problem, run_method
from soundness_suite import LOOPS


def _one_neuron(act, gain: float, bias: float = 0.0) -> NeuralLoop:
    x, w = Polynomial.variables(2)
    shift = act.forward(np.array([bias]))[0]
    return NeuralLoop(np.array([[1.0]]), np.zeros((1, 1)), np.array([bias]), [act], [0.5 * x + gain * (w - shift)],
                      ["x"])


def test_iqc_fills_the_box_of_a_linear_loop():
    """x+ = A x with |eig| 0.65: the largest ellipse of the unit box, the unit disc (area pi), is certified."""
    problem, _ = LOOPS["lin_stable"]()
    res = run_method(problem, "iqc")
    assert res.verdict == "LAS", res.reason
    assert res.extra["iqc"]["ellipse_area"] == pytest.approx(np.pi, rel=5e-3)
    assert res.extra["iqc"]["ellipse_area"] < np.pi  # inside the box, never beyond


def test_iqc_true_tanh_and_its_refusals():
    problem, _ = LOOPS["tanh_gas"]()
    res = run_method(problem, "iqc")
    assert res.verdict == "LAS", res.reason
    level = res.region_level
    assert res.region(np.array([[1.99]]))[0] <= level < res.region(np.array([[2.01]]))[0]  # the whole box [-2, 2]
    unstable, _ = LOOPS["tanh_radius_101"]()
    assert run_method(unstable, "iqc").verdict == "not_certified"
    lopsided = dataclasses.replace(problem, settings=Settings(iqc=IQCOptions(bounds_box=(np.array([-1.0]),
                                                                                          np.array([2.0])))))
    res = run_method(lopsided, "iqc")
    assert res.verdict == "not_certified" and "symmetric" in res.reason


def test_iqc_refuses_a_nonlinear_successor_map():
    problem, _ = LOOPS["quotient_gas"]()
    res = run_method(problem, "iqc")
    assert res.verdict == "not_certified" and "affine" in res.reason


def test_kinks_found_only_at_kinks():
    assert kinks_at_equilibrium(_one_neuron(ReLU(), -0.3)) == ["w1"]
    assert kinks_at_equilibrium(_one_neuron(ReLU(), -0.3, bias=0.5)) == []


def test_algorithm1_starts_on_a_kink():
    """x+ = 0.5 x - 0.3 relu(x): slopes 0.2 and 0.5, a kink at 0 (linearisation undefined): the start is a common
    quadratic Lyapunov function of both pieces, and Algorithm 1 certifies; with slope 1.3 on one side none exists."""
    stable = build_loop_sets(_one_neuron(ReLU(), -0.3))
    sq, why = initial_sigma_q(stable)
    assert sq is not None and "kinks" in why, why
    problem = Problem("kink", stable.loop, "sequential", box=(np.array([-2.0]), np.array([2.0])),
                      settings=Settings.model_validate({"sequential": {"workers": 1, "max_iter": 2}}))
    res = run_method(problem, "sequential")
    assert res.verdict == "LAS", res.reason
    unstable = build_loop_sets(_one_neuron(ReLU(), 0.8))
    p, why = quadratic_lyapunov_P(unstable)
    assert p is None and "no common quadratic" in why
    sq, why = initial_sigma_q(unstable)  # only the averaged slope 0.9 is left as a start: problem A decides
    assert sq is not None and "no common quadratic" in why and "averaged" in why
    problem = dataclasses.replace(problem, loop=unstable.loop)
    assert run_method(problem, "sequential").verdict == "not_certified"
    # slopes 0.5 and 1.6 (average 1.05): no start at all
    sq, why = initial_sigma_q(build_loop_sets(_one_neuron(ReLU(), 1.1)))
    assert sq is None and "no initial solution" in why


def test_constant_pair_multipliers_start_algorithm1_where_single_ones_cannot():
    """relu_stabilised (u = -(relu(k x) - relu(-k x)), both neurons at their kinks at 0): with multipliers of
    single inequalities problem A is infeasible at every level, with the products g_i g_j of the linear
    inequalities times non-negative constants (``pair_degree: 2``, the quadratic constraints of the start) it is
    certified, and the pair multipliers are non-negative scalars (1x1 blocks, the non-negative cone)."""
    from nnsos.analysis.sequential_sdp import FAMILIES, SDPShape, build_problem_a

    problem, _ = LOOPS["relu_stabilised"]()
    single = {"workers": 1, "max_iter": 2}
    paired = {**single, "families": list(FAMILIES) + ["g_pairs"], "pair_degree": 2}
    runs = {name: run_method(dataclasses.replace(problem, method="sequential",
                                                 settings=Settings.model_validate({"sequential": cfg})), "sequential")
            for name, cfg in (("single", single), ("paired", paired))}
    assert runs["single"].verdict == "not_certified" and "problem A infeasible" in runs["single"].reason
    assert runs["paired"].verdict == "LAS", runs["paired"].reason
    sets = build_loop_sets(problem.loop)
    sq, _ = initial_sigma_q(sets)
    sdp = build_problem_a(sets, 0.1, sq, SDPShape(families=frozenset(paired["families"]), pair_degree=2))
    sizes = {sdp.program.blocks[k].size for ids in sdp.pair_blocks.values() for k in ids}
    assert sdp.pair_blocks and sizes == {1}


def test_given_start_on_a_kink_is_checked_whatever_its_scale():
    """Being a common quadratic Lyapunov function does not depend on the scale of ``P``: on x+ = 0.5 x - 0.3 relu(x)
    (slopes 0.2 and 0.5) every ``P > 0`` is one, the small ``P`` of an ellipse on level 1 included; with slope 1.3
    on one side none is."""
    stable = build_loop_sets(_one_neuron(ReLU(), -0.3))
    for scale in (1e-4, 1.0, 1e4):
        sq, why = initial_sigma_q(stable, np.array([[scale]]))
        assert sq is not None and "common quadratic Lyapunov function near 0" in why
        assert sq.coefficient([2] + [0] * (stable.nz - 1)) == pytest.approx(scale)
    unstable = build_loop_sets(_one_neuron(ReLU(), 0.8))
    for scale in (1e-4, 1.0):
        with pytest.raises(InputError, match="common quadratic Lyapunov function"):
            initial_sigma_q(unstable, np.array([[scale]]))


def test_the_same_search_twice_solves_once(monkeypatch):
    """An Algorithm 1 ``start: iqc`` and the ``iqc`` peer over the same box (``pendulum_yin``) share one search: the
    second gets a copy of the first claim, with the same ellipse; another box solves again."""
    from nnsos.analysis import iqc
    from nnsos.analysis.iqc import search_iqc
    from nnsos.sos.program import SOSProgram

    monkeypatch.setattr(iqc, "_LAST_SEARCH", {})  # whatever an earlier test searched
    problem, _ = LOOPS["tanh_gas"]()
    solves = []
    solve = SOSProgram.solve
    monkeypatch.setattr(SOSProgram, "solve", lambda self, *a, **k: solves.append(1) or solve(self, *a, **k))
    box = (np.array([-2.0]), np.array([2.0]))
    first = search_iqc(build_loop_sets(problem.loop, bounds_box=box), IQCOptions())
    n_first = len(solves)
    again = search_iqc(build_loop_sets(problem.loop, bounds_box=box), IQCOptions(bounds_box=box))
    assert n_first > 0 and len(solves) == n_first
    assert again is not first and again.extra["iqc"]["P"] == first.extra["iqc"]["P"]
    again.extra["iqc"]["P"] = None  # a copy: changing it changes no other claim
    assert search_iqc(build_loop_sets(problem.loop, bounds_box=box), IQCOptions()).extra["iqc"]["P"] is not None
    smaller = (np.array([-1.0]), np.array([1.0]))
    other = search_iqc(build_loop_sets(problem.loop, bounds_box=smaller), IQCOptions())
    assert len(solves) > n_first and other.extra["iqc"]["P"] != first.extra["iqc"]["P"]
