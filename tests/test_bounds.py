"""Pre-activation bounds over a box and the ReLU cuts they give (nnsos.models.bounds, bounds_box of Algorithm 1)."""
from __future__ import annotations

from dataclasses import replace as dc_replace

import numpy as np
import pytest

from nnsos.analysis.global_stability import GlobalOptions, search_global
from nnsos.errors import InputError
from nnsos.examples import get_example
from nnsos.models.activations import TanhApprox
from nnsos.models.bounds import evaluation_order, interval_bounds
from nnsos.models.builders import feedforward_loop
from nnsos.models.loop import NeuralLoop
from nnsos.models.networks import FeedForward, Layer
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import run_method

from soundness_suite import relu_one_sided, relu_one_sided_2d

BOX = (np.array([-2.0, -1.0]), np.array([2.0, 1.0]))


def _relu_loop(seed: int, hidden: tuple[int, ...] = (4, 4)) -> NeuralLoop:
    """The paper's saturated plant under a random ReLU network (bias-free, so the origin is an equilibrium)."""
    rng = np.random.default_rng(seed)
    sizes = (2,) + hidden + (1,)
    layers = [Layer.build(f"l{i + 1}", rng.normal(size=(sizes[i + 1], sizes[i])), np.zeros(sizes[i + 1]),
                          "relu" if i + 1 < len(sizes) - 1 else "identity") for i in range(len(sizes) - 1)]
    x1, x2, u = Polynomial.variables(3)
    return feedforward_loop([x1 + x2 * 0.1, x2 * 1.05 + u * 0.1], FeedForward(layers), ["x1", "x2"],
                            saturation=(-1.0, 1.0), saturation_form="relu_pair")


def _pre_activations(loop: NeuralLoop, x: np.ndarray) -> np.ndarray:
    return x @ loop.C.T + loop.neurons(x) @ loop.D.T + loop.b


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_interval_bounds_enclose_and_are_tight(seed):
    loop = _relu_loop(seed)
    lo, hi = interval_bounds(loop, *BOX)
    pts = np.random.default_rng(seed).uniform(BOX[0], BOX[1], size=(200_000, 2))
    corners = np.array([[a, b] for a in (BOX[0][0], BOX[1][0]) for b in (BOX[0][1], BOX[1][1])])
    v = _pre_activations(loop, np.vstack([pts, corners]))
    assert np.all(v.min(axis=0) >= lo) and np.all(v.max(axis=0) <= hi)
    first = np.flatnonzero(~np.any(loop.D != 0, axis=1))  # neurons reading only the state: the range is exact
    width = hi - lo
    assert np.allclose(lo[first], v.min(axis=0)[first], atol=1e-3 * width[first])
    assert np.allclose(hi[first], v.max(axis=0)[first], atol=1e-3 * width[first])
    # later layers: within 5 % of the sampled range, where one interval over the whole box is far looser
    assert np.all(width <= 1.05 * (v.max(axis=0) - v.min(axis=0)) + 1e-6)
    coarse = interval_bounds(loop, *BOX, max_cells=1)
    assert np.all(coarse[0] <= lo) and np.all(coarse[1] >= hi) and np.any(coarse[1] - coarse[0] > 1.5 * width)


def test_interval_bounds_refuse_what_they_cannot_bound():
    with pytest.raises(InputError, match="cycle"):
        evaluation_order(np.array([[0.0, 1.0], [0.5, 0.0]]))
    loop = _relu_loop(0)
    with pytest.raises(InputError, match="corners of length 2"):
        interval_bounds(loop, np.zeros(3), np.ones(3))
    with pytest.raises(InputError, match="lo < hi"):
        interval_bounds(loop, np.ones(2), np.zeros(2))
    x, w = Polynomial.variables(2)
    smooth = NeuralLoop(np.array([[1.0]]), np.zeros((1, 1)), np.zeros(1), [TanhApprox()], [0.5 * x + 0.1 * w], ["x"])
    with pytest.raises(InputError, match="monotone"):
        interval_bounds(smooth, -np.ones(1), np.ones(1))


def test_relu_cuts_hold_on_the_box_and_cut_the_relaxation():
    loop = _relu_loop(1)
    sets = build_loop_sets(loop, bounds_box=BOX)
    plain = build_loop_sets(loop)
    cuts = [g for g, t in zip(sets.g, sets.g_tags) if ":cut" in t]
    lo, hi = interval_bounds(loop, *BOX)
    assert len(cuts) == int(np.sum((lo < 0) & (hi > 0))) > 0
    assert sets.valid_box is not None and plain.valid_box is None and len(sets.g) == len(plain.g) + len(cuts)
    z = sets.lift(np.random.default_rng(0).uniform(BOX[0], BOX[1], size=(20_000, 2)))
    assert min(float(c(z).min()) for c in cuts) >= -1e-9  # valid for every state in the box
    assert all(float(c(np.zeros(sets.nz))) > 0 for c in cuts)  # strictly positive at the equilibrium
    # a neuron output far above its pre-activation satisfies the neuron's own inequalities, not its chord
    tag = next(t for t in sets.g_tags if ":cut" in t)
    label = tag.split(":")[0]
    far = np.zeros((1, sets.nz))
    far[0, sets.names.index("d" + label)] = 10.0 * float(np.abs(hi).max() + np.abs(lo).max())
    own = [g for g, t in zip(sets.g, sets.g_tags) if t.startswith(label + ":relu:g")]
    assert len(own) == 2 and all(float(g(far)[0]) >= 0 for g in own)
    assert float(sets.g[sets.g_tags.index(tag)](far)[0]) < 0
    with pytest.raises(InputError, match="bounds_box"):
        search_global(sets, GlobalOptions())


@pytest.mark.parametrize("case", [relu_one_sided, relu_one_sided_2d])
def test_unstable_relu_loops_are_never_certified_with_cuts(case):
    prob, _ = case()
    box = (0.5 * prob.box[0], 0.5 * prob.box[1])
    prob = dc_replace(prob, settings=prob.settings.updated(sequential={"bounds_box": box, "workers": 1}))
    assert run_method(prob, "sequential").verdict == "not_certified"


def test_algorithm1_region_stays_inside_the_bounds_box():
    prob = get_example("sat_lqr")
    half = (np.array([-1.5, -0.5]), np.array([1.5, 0.5]))
    res = run_method(dc_replace(prob, settings=prob.settings.updated(sequential={"bounds_box": half, "workers": 1})),
                     "sequential")
    assert res.verdict == "LAS", res.reason
    assert res.extra["sequential"]["bounds_box"]["lo"] == [-1.5, -0.5]
    assert {b.name for b in res.proofs[0].program.blocks} >= {"in_box_x1", "in_box_x2"}  # containment proven
    sets = build_loop_sets(prob.loop)
    pts = np.random.default_rng(3).uniform(prob.box[0], prob.box[1], size=(200_000, 2))
    inside = sets.evaluator(res.region, res.region_vars)(pts) <= res.region_level
    assert inside.sum() > 100
    assert np.all(np.abs(pts[inside]) <= half[1] + 1e-9)
