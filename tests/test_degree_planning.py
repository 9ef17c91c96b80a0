"""Degrees that follow the plant, and a rounding bound that is honest when contributions cancel (issue 14).

* ``x+ = 0.5 x + x^3`` has region of attraction ``|x| < 1/sqrt(2)``; ``V(x+)`` has degree 6, so Algorithm 1's
  ``m_V`` and ``m_Q`` must be quartic (with the paper's quadratic ones problem A is infeasible at every level).
* The rounding bound ``gamma_{K+64} sum |contributions|`` must count every product the check sums, also when they
  cancel, and a residual above it is real: a ``1e-30`` linear coefficient left in ``V`` is a defect, which the
  refinement now removes by snapping values below the resolution of the point to exact zeros.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nnsos.analysis.global_stability import build_global_program
from nnsos.analysis.initial import initial_sigma_q
from nnsos.analysis.local_two_step import build_local_sdp
from nnsos.analysis.options import GlobalOptions, LocalOptions
from nnsos.analysis.sequential_sdp import (DegreePlan, FixedMultipliers, Previous, SDPShape, build_problem_a,
                                          build_problem_b)
from nnsos.io.problem_file import load_problem, problem_from_dict
from nnsos.models.builders import feedforward_loop
from nnsos.models.networks import FeedForward, Layer
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.affine import AffinePoly
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import run_method
from nnsos.sos.certificate import check_certificate, rounding_bound
from nnsos.sos.program import SOSProgram

ROOT = Path(__file__).resolve().parents[1]
EDGE = 1 / np.sqrt(2)  # fixed points of x+ = 0.5 x + x^3 besides the origin


def cubic_1d_sets(cubic: float = 1.0):
    """``x+ = 0.5 x + cubic x^3`` with a zero-weight linear controller (the plant has no input)."""
    x, u = Polynomial.variables(2)
    net = FeedForward([Layer.build("k", np.zeros((1, 1)), np.zeros(1), "identity")])
    f = x * 0.5 + u + (x * x * x * cubic if cubic else 0.0)
    return build_loop_sets(feedforward_loop([f], net, ["x"]))


def block_degree(prog: SOSProgram, name: str) -> int:
    """Largest monomial degree of the basis of the Gram block ``name``."""
    (blk,) = [b for b in prog.blocks if b.name == name]
    return int(blk.basis.sum(axis=1).max())


# ------------------------------------------------------------------------------------------ degree planning
def test_algorithm_1_certifies_the_cubic_plant_inside_its_region_of_attraction():
    res = run_method(load_problem(ROOT / "problems" / "cubic1d.yaml"), "sequential")
    assert res.verdict == "LAS", res.reason
    sq = res.region  # sigma_q(x) <= level, in the state
    coefs = np.zeros(sq.degree + 1)
    for e, c in zip(sq.exps[:, 0], sq.coefs):
        coefs[sq.degree - int(e)] += c
    coefs[-1] -= res.region_level
    roots = np.sort(np.roots(coefs).real[np.abs(np.roots(coefs).imag) < 1e-12])
    lo, hi = roots[0], roots[-1]
    assert -EDGE < lo < 0 < hi < EDGE  # inside the true region of attraction: nothing unstable is certified
    assert hi - lo > 0.9 * 2 * EDGE  # and most of it (measured: |x| <= 0.70697)


def test_multiplier_degrees_of_problems_a_and_b_follow_the_plant():
    for cubic, d in ((0.0, 1), (1.0, 3)):
        sets = cubic_1d_sets(cubic)
        sq, _ = initial_sigma_q(sets)
        a = build_problem_a(sets, 0.1, sq)
        plan = a.plan
        assert plan == DegreePlan(d, 2, 2) and plan.decrease() == max(2 * d, 4) and plan.invariance() == max(2 * d, 4)
        # m_V = x^T S(x) x and m_Q span the identity's degree minus deg q: 2 (the paper's) or 4 (cubic plant)
        assert block_degree(a.program, "S") == (plan.decrease() - 2) // 2
        assert block_degree(a.program, "m_Q") == (plan.invariance() - 2) // 2
        assert block_degree(a.program, "decrease") == plan.decrease() // 2
        x = np.zeros(a.program.ndec)
        fixed = FixedMultipliers(a.m_V.value(x + 0.3), a.m_Q.value(x + 0.3))
        assert fixed.m_v.degree == plan.decrease() - 2 and fixed.m_q.degree == plan.invariance() - 2
        b = build_problem_b(sets, 0.1, fixed, Previous(sq, 0.1))
        assert b.plan == plan
        assert block_degree(b.program, "decrease") == plan.decrease() // 2
        assert block_degree(b.program, "invariance") == plan.invariance() // 2


def test_tau_multipliers_grow_with_the_plant_and_stay_scalars_for_a_linear_one():
    x1, x2, u = Polynomial.variables(3)
    net = FeedForward([Layer.build("h", np.array([[0.3, -0.2]]), np.zeros(1), "relu"),
                       Layer.build("o", np.array([[-0.2]]), np.zeros(1), "identity")])
    for cubic in (0.0, 0.1):
        plant = [x1 * 0.5 + u, x2 * 0.5]
        if cubic:
            plant = [plant[0] + x2 * x2 * x2 * cubic, plant[1] - x1 * x1 * x1 * cubic]
        sets = build_loop_sets(feedforward_loop(plant, net, ["x1", "x2"]))
        sq, _ = initial_sigma_q(sets)
        prog = build_problem_a(sets, 0.1, sq).program
        tau_blocks = [b for b in prog.blocks if b.name.startswith("tau_")]
        assert sets.I0() and len(tau_blocks) == len(sets.I0())
        if cubic:  # SOS tau_i of degree 6 - 2 - 1 -> 2
            assert all(int(b.basis.sum(axis=1).max()) == 1 for b in tau_blocks)
        else:  # non-negative constants: 1x1 blocks, which the conic form puts in the non-negative cone
            assert all(b.basis.shape[0] == 1 and not b.basis.any() for b in tau_blocks)


def test_global_and_two_step_builders_follow_the_plant():
    """Their identity degree is read off ``V - V(x+)`` (degree ``2 d`` for a quadratic ``V``)."""
    x = Polynomial.variables(1)[0]
    for cubic, d in ((0.0, 1), (1.0, 3)):
        sets = cubic_1d_sets(cubic)
        prog, _ = build_global_program(sets, GlobalOptions(lyapunov_degree=2))
        assert block_degree(prog, "decrease") == d
        prog, _ = build_local_sdp(sets, LocalOptions(q=[0.25 - x * x], lyapunov_degree=2))
        assert block_degree(prog, "decrease") == d
        # sigma_q q with q of degree 2 and no constant in sigma_q: only a plant of higher degree leaves room
        sig = [b for b in prog.blocks if b.name.startswith("sigma_q")]
        assert [int(b.basis.sum(axis=1).max()) for b in sig] == ([d - 1] if d > 1 else [])


# ------------------------------------------------------------------------------------------ rounding bound
CUBIC_2D = {"name": "cubic2d", "states": ["x1", "x2"],
            "plant": {"type": "explicit", "dynamics": ["0.5*x1 + 0.1*x2^3 + u", "0.5*x2 - 0.1*x1^3"]},
            "controller": {"layers": [{"W": [[-0.2, 0.1]], "b": [0.0], "activation": "identity"}]},
            "analysis": {"method": "local", "region": ["0.25 - x1^2 - x2^2"], "box": [[-0.5, 0.5], [-0.5, 0.5]],
                         "lyapunov_degree": 2}}


@pytest.fixture(scope="module")
def cubic_2d_local():
    problem = problem_from_dict(CUBIC_2D)
    sets = build_loop_sets(problem.loop)
    prog, _ = build_local_sdp(sets, LocalOptions(q=list(problem.region), lyapunov_degree=2))
    sol = prog.solve("clarabel")
    return problem, prog, sol


def test_cubic_two_state_plant_is_certified_and_its_linear_coefficients_are_exact_zeros(cubic_2d_local):
    problem, prog, sol = cubic_2d_local
    rep = check_certificate(prog, sol.x)
    assert rep.sound, rep.reason  # was: "residual 8.8e-30 on monomials outside the Gram support"
    (v,) = [b for b in prog.blocks if b.name == "V"]
    q = v.gram(sol.x)
    const = int(np.flatnonzero(v.basis.sum(axis=1) == 0)[0])
    # (I - A^T) b = 0 forces V's linear part b to vanish: exactly, not to 1e-30
    assert np.all(q[const, np.arange(q.shape[0]) != const] == 0.0)
    assert run_method(problem, "local").verdict == "LAS"


@pytest.mark.parametrize("delta", [1e-6, 1e-20])
def test_a_real_residual_outside_the_gram_support_is_rejected(cubic_2d_local, delta):
    _, prog, sol = cubic_2d_local
    (v,) = [b for b in prog.blocks if b.name == "V"]
    const = int(np.flatnonzero(v.basis.sum(axis=1) == 0)[0])
    x = sol.x.copy()
    for k in range(v.offset, v.offset + v.nsvec):  # the svec entry of Q[const, other]: a linear term of V
        unit = np.zeros_like(x)
        unit[k] = 1.0
        g = v.gram(unit)
        if g[const, const] == 0 and np.any(g[const] != 0):
            x[k] += delta
            break
    rep = check_certificate(prog, x)
    assert not rep.sound and "outside the Gram support" in rep.reason


def _zero_constraint(*terms: float) -> tuple[SOSProgram, np.ndarray]:
    """``sum_k terms[k] * z`` as a zero identity of separate fixed contributions."""
    prog = SOSProgram(1, ["z"])
    z = Polynomial.variables(1)[0]
    prog.scalar("unused")
    expr = AffinePoly.sum([AffinePoly.from_poly(z * t, prog.ndec) for t in terms])
    prog.add_zero(expr, "cancel")
    return prog, np.zeros(prog.ndec)


def test_rounding_bound_is_honest_when_contributions_cancel():
    # exact sum 0, float sum -1e-16: within the bound, which is positive and covers the float error
    prog, x = _zero_constraint(1.0, 1e-16, -1.0, -1e-16)
    (chk,) = check_certificate(prog, x).identities
    assert chk.residual_max == pytest.approx(1e-16) and chk.rounding_bound >= chk.residual_max and chk.sound
    # contributions that cancel exactly in floating point still have their magnitudes counted
    prog, x = _zero_constraint(1e-20, -1e-20)
    (chk,) = check_certificate(prog, x).identities
    assert chk.residual_max == 0.0 and chk.rounding_bound > 0.0 and chk.sound
    # a residual of half the contributions is real, however small, also beside a larger rounding residual
    prog, x = _zero_constraint(1e-20, -0.5e-20)
    assert not check_certificate(prog, x).sound
    z = Polynomial.variables(1)[0]
    prog.add_zero(AffinePoly.sum([AffinePoly.from_poly(z * z * t, prog.ndec) for t in (1.0, 1e-16, -1.0)]), "big")
    assert [c.sound for c in check_certificate(prog, x).identities] == [False, True]
    prog, x = _zero_constraint(1.0, 1e-16, -1.0)
    prog.add_zero(AffinePoly.sum([AffinePoly.from_poly(z * z * t, prog.ndec) for t in (1e-20, -0.5e-20)]) +
                  AffinePoly.sum([AffinePoly.from_poly(z * t, prog.ndec) for t in (1.0, 1e-16, -1.0, -1e-16)]), "mixed")
    (_, mixed) = check_certificate(prog, x).identities
    assert mixed.rounding_bound > mixed.residual_max  # z: rounding residual 1e-16 against the bound 1.5e-14
    assert not mixed.sound  # z^2: a real residual 5e-21, far below the z bound but above its own (1e-34)
    # below the normal range a relative bound alone is zero; the absolute term keeps it honest
    assert rounding_bound(0.0, 3) > 0.0 and rounding_bound(0.0, 0) == 0.0
    tiny = 2.0 ** -1074
    assert float(rounding_bound(2 * tiny, 2)) >= abs((tiny * 0.5) * 2.0 - tiny)


def test_a_composed_fixed_polynomial_keeps_the_magnitudes_of_its_products():
    """``sigma_q(x+)`` enters problem A as a composition in the construction tree: the check sums (and bounds)
    its products itself, also where they cancel (here the ``x1 x2`` coefficient ``2 - 2``)."""
    x1, x2 = Polynomial.variables(2)
    sq = x1 * x1 + x2 * x2
    subs = [x1 + x2, x1 - x2]
    composed = AffinePoly.from_poly(sq).compose(subs)
    mag = composed.expr.evaluate(np.zeros(0), lambda b: None, mode="abs")
    assert composed.expr.evaluate(np.zeros(0), lambda b: None).coefficient([1, 1]) == 0.0
    assert mag.coefficient([1, 1]) == 4.0
    net = FeedForward([Layer.build("k", np.zeros((1, 2)), np.zeros(1), "identity")])
    u = Polynomial.variables(3)[2]
    y1, y2 = Polynomial.variables(3)[:2]
    sets = build_loop_sets(feedforward_loop([(y1 + y2) * 0.5 + u, (y1 - y2) * 0.5], net, ["x1", "x2"]))
    prog = build_problem_a(sets, 0.1, (x1 * x1 + x2 * x2).embed(sets.nz, [0, 1]), SDPShape()).program
    (inv,) = [c for c in prog.constraints if c.name == "invariance"]
    grams = {b.id: np.zeros((b.size, b.size)) for b in prog.blocks}
    mag = inv.expr.expr.evaluate(np.zeros(prog.ndec), grams.__getitem__, mode="abs")
    value = inv.expr.expr.evaluate(np.zeros(prog.ndec), grams.__getitem__)
    e = [1, 1] + [0] * (sets.nz - 2)
    assert value.coefficient(e) == 0.0 and mag.coefficient(e) > 0.0
