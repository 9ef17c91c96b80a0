"""Algorithm 1 on networks of true smooth activations: constant multipliers of the cuts and the ``iqc`` start."""
from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from nnsos.analysis.initial import initial_sigma_q, iqc_start
from nnsos.analysis.options import SequentialOptions, Settings
from nnsos.analysis.sequential_sdp import SDPShape, build_problem_a, constant_cuts
from nnsos.models.builders import feedforward_loop
from nnsos.models.networks import FeedForward, Layer
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import Problem, run_method

BOX = (np.array([-2.0, -2.0]), np.array([2.0, 2.0]))


def _tanh_loop():
    """``x+ = A x + B u`` (``|eig A| = 0.92``) with a 2-3-3-1 tanh network: the second layer's cuts are quadratic
    in the first layer's outputs."""
    x1, x2, u = Polynomial.variables(3)
    plant = [0.9 * x1 + 0.2 * x2, -0.2 * x1 + 0.9 * x2 + 0.1 * u]
    net = FeedForward([Layer.build("l1", [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], None, "tanh"),
                       Layer.build("l2", [[0.5, -0.3, 0.2], [0.1, 0.4, -0.5], [-0.2, 0.3, 0.6]], None, "tanh"),
                       Layer.build("out", [[-0.4, 0.3, -0.2]])])
    return feedforward_loop(plant, net, ["x1", "x2"], name="tanh_2x3")


def _decrease_block(sets, shape: SDPShape) -> int:
    sq = Polynomial.from_terms([[2, 0], [0, 2]], [1.0, 1.0]).embed(sets.nz, [0, 1])
    prog = build_problem_a(sets, 0.1, sq, shape).program
    return max(blk.size for blk in prog.blocks if blk.name.startswith("decrease"))


def test_constant_cut_multipliers_keep_the_remainder_of_a_relu_network():
    """With polynomial multipliers, a cut quadratic in the first layer's outputs times a multiplier in the state
    needs the monomials ``x_k dlambda_i`` in the remainder; with constants the remainder is ``[x, dlambda, x^2]``."""
    sets = build_loop_sets(_tanh_loop(), bounds_box=BOX)
    constant = constant_cuts(sets, SDPShape(cut_multipliers="constant"))
    lifted = [int(g.exps[:, sets.n:].sum(axis=1).max()) for g in sets.g]
    assert constant == {i for i, d in enumerate(lifted) if d >= 2} and constant  # the second layer's cuts
    assert all(d <= 1 for i, d in enumerate(lifted) if i not in constant)  # the first layer's: d = v(x), linear
    assert constant_cuts(sets, SDPShape()) == set()
    lean = _decrease_block(sets, SDPShape(cut_multipliers="constant"))
    full = _decrease_block(sets, SDPShape())
    n, lifts = sets.n, sets.nz - sets.n
    assert lean <= n + lifts + n * (n + 1) // 2 < full


def test_iqc_start_with_constant_cuts_certifies_a_region_containing_the_start():
    sets = build_loop_sets(_tanh_loop(), bounds_box=BOX)
    p, why = iqc_start(sets)
    assert p is not None and "iqc ellipse" in why, why
    assert np.linalg.eigvalsh(p).min() > 0
    seq = {"bounds_box": BOX, "start": "iqc", "cut_multipliers": "constant", "alpha0": 0.9, "delta_alpha": 0.1,
           "workers": 1, "max_iter": 2}
    problem = Problem("tanh_2x3", sets.loop, "sequential", box=BOX,
                      settings=Settings.model_validate({"sequential": seq}))
    res = run_method(problem, "sequential")
    assert res.verdict == "LAS", res.reason
    # the regions never shrink, so the certified one contains iteration 1's {x^T P x <= alpha_A}, P the start
    level = res.extra["sequential"]["iterations"][0]["alpha_A"]
    assert level >= 0.9 * 0.25
    angles = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    circle = np.column_stack([np.cos(angles), np.sin(angles)])
    edge = circle / np.sqrt(np.einsum("ni,ij,nj->n", circle, p, circle))[:, None] * np.sqrt(0.99 * level)
    assert np.all(sets.evaluator(res.region, res.region_vars)(edge) <= res.region_level)


def test_start_iqc_settings_are_checked():
    with pytest.raises(ValidationError, match="leave initial_P unset"):
        SequentialOptions(start="iqc", initial_P=np.eye(2), bounds_box=BOX)
    with pytest.raises(ValidationError, match="needs bounds_box"):
        SequentialOptions(start="iqc")
    with pytest.raises(ValidationError, match="needs start 'iqc'"):
        SequentialOptions(iqc_pairs=True, bounds_box=BOX)
    with pytest.raises(ValidationError):
        SequentialOptions(cut_multipliers="diagonal")


def test_linearisation_start_is_the_default_and_unchanged():
    sets = build_loop_sets(_tanh_loop(), bounds_box=BOX)
    assert SequentialOptions().start == "linearisation" and SequentialOptions().cut_multipliers == "sos"
    sq, why = initial_sigma_q(sets)
    assert sq is not None and "spectral radius" in why
