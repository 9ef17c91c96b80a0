"""The MPC imitation pipeline (paper section "MPC Imitation"): tube design, data, training, LP, loop."""
from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("daqp")

from nnsos.check.simulation import empirical_roa  # noqa: E402

BOX = (np.array([-4.0, -2.0]), np.array([4.0, 2.0]))
from nnsos.examples.mpc import build_mpc_network, mpc_loop  # noqa: E402
from nnsos.examples.mpc.data import DataSettings, load_or_generate, sample_points  # noqa: E402
from nnsos.examples.mpc.train import TrainSettings, forward, remove_offset  # noqa: E402
from nnsos.examples.mpc.tube import mpi_set, tube_mpc, zonotope_hrep  # noqa: E402


@pytest.fixture(scope="module")
def mpc():
    return tube_mpc()


def test_tube_design_numbers(mpc):
    assert np.allclose(mpc.K[0], [-1.873, -3.321], atol=1e-3)
    ak = mpc.A + mpc.B @ mpc.K
    assert np.max(np.abs(np.linalg.eigvals(ak))) < 1
    assert abs(mpc.v_max - 0.849) < 1e-2
    assert 8 <= len(mpc.Xf_h) <= 40
    assert mpc.e_invariance_gap() < 1e-6  # E is robust positive invariant (to rounding of the tail)
    # X_f is positively invariant under A_K and satisfies |K x| <= v_max: vertices via random LP directions
    from scipy.optimize import linprog
    for th in np.linspace(0, 2 * np.pi, 24, endpoint=False):
        res = linprog(-np.array([np.cos(th), np.sin(th)]), A_ub=mpc.Xf_H, b_ub=mpc.Xf_h, bounds=(None, None),
                      method="highs")
        x = res.x
        assert abs(mpc.K[0] @ x) <= mpc.v_max + 1e-7
        assert np.all(mpc.Xf_H @ (ak @ x) <= mpc.Xf_h + 1e-7)


def test_prototype_finite_sum_variant():
    m = tube_mpc(e_method="sum")
    assert abs(m.v_max - 0.849) < 1e-3
    assert m.E_generators.shape[1] == 40
    assert len(m.Xf_h) == 20


def test_zonotope_hrep_square():
    h, hv = zonotope_hrep(np.eye(2))
    pts = np.array([[1, 1], [-1, 1], [0.5, -1]])
    assert np.all(h @ pts.T <= hv[:, None] + 1e-12)
    assert np.any(h @ np.array([1.01, 0]) > hv)


def test_mpi_set_of_contraction():
    h, hv = mpi_set(0.5 * np.eye(2), np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), np.ones(4))
    assert len(hv) == 4


def test_qp_origin_and_consistency(mpc):
    u, ok = mpc.solve(np.zeros((1, 2)))
    assert ok[0] and abs(u[0]) < 1e-9
    x = np.array([[0.5, -0.2], [2.0, 0.5], [-1.0, 1.0], [2.6, 1.2], [0.0, 2.0]])
    u, ok = mpc.solve(x)
    assert not ok[-1] and np.isnan(u[-1])
    assert np.all(np.abs(u[ok]) <= 1 + 1e-9)
    # against an independent QP solver (cvxopt) on the feasible points
    cvxopt = pytest.importorskip("cvxopt")
    from cvxopt import solvers

    solvers.options["show_progress"] = False
    rows, upper, lower = mpc._constraints()
    n_e = len(mpc.E_h) // 2
    for xi, ui, oki in zip(x, u, ok):
        if not oki:
            continue
        shift = np.zeros(len(upper))
        shift[:n_e] = mpc.E_H[:n_e] @ xi
        fin = lower > -1e29
        g = np.vstack([rows, -rows[fin]])
        hh = np.concatenate([upper + shift, -(lower + shift)[fin]])
        sol = solvers.qp(cvxopt.matrix(mpc.qp_H), cvxopt.matrix(np.zeros(mpc.n_vars)), cvxopt.matrix(g),
                         cvxopt.matrix(hh))
        y = np.array(sol["x"]).ravel()
        assert abs(mpc.K[0] @ (xi - y[:2]) + y[2] - ui) < 1e-5


def test_feasible_set_area(mpc):
    polygon, area = mpc.feasible_set(180)
    assert abs(area - 6.89) < 0.1
    ext = mpc.feasible_extent()
    assert abs(ext[0] - 2.62) < 0.03 and abs(ext[1] - 1.27) < 0.03
    # boundary points are feasible, slightly outside points are not
    _, ok_in = mpc.solve(polygon[::20] * 0.99)
    _, ok_out = mpc.solve(polygon[::20] * 1.02)
    assert ok_in.all() and not ok_out.any()


def test_samples_reproducible():
    s = DataSettings(grid=20, jitter=0.5, seed=3)
    assert np.array_equal(sample_points(s), sample_points(s))
    assert not np.array_equal(sample_points(s), sample_points(DataSettings(grid=20, jitter=0.5, seed=4)))


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    pytest.importorskip("torch")
    cache = tmp_path_factory.mktemp("mpc-cache")
    t0 = time.perf_counter()
    first = build_mpc_network(cache_dir=cache, epochs=200, samples_grid=50, seed=0, batch_size=128, lr=1e-2)
    t_first = time.perf_counter() - t0
    return cache, first, t_first


def test_small_training_and_lp(small_run):
    _, res, _ = small_run
    meta = res["meta"]
    assert meta["n_samples"] == 2500 and 1000 < meta["n_feasible"] < 1400
    assert meta["mse"] < 0.05
    assert abs(forward(res, np.zeros((1, 2)))[0]) < 1e-12
    assert meta["lp"]["phi0_after"] < 1e-12
    assert meta["lp"]["lp_objective"] <= meta["lp"]["phi0_before"] + 1e-12  # never worse than moving b3 only
    loop = mpc_loop(res)
    loop.check_equilibrium()
    assert loop.n == 2 and loop.n_w == 12
    assert np.allclose(np.sort(np.linalg.eigvals(loop.linearization())), np.sort(meta["A_lin_eigenvalues"]))


def test_loop_matches_network(small_run):
    _, res, _ = small_run
    loop = mpc_loop(res)
    x = np.random.default_rng(1).uniform(-2, 2, (50, 2))
    u = np.clip(forward(res, x), -1, 1)
    expect = np.column_stack([x[:, 0] + 0.1 * x[:, 1], 1.05 * x[:, 1] + 0.1 * u])
    assert np.allclose(loop.step(x), expect, atol=1e-12)


def test_cache_reuse(small_run):
    cache, first, t_first = small_run
    t0 = time.perf_counter()
    second = build_mpc_network(cache_dir=cache, epochs=200, samples_grid=50, seed=0, batch_size=128, lr=1e-2)
    t_second = time.perf_counter() - t0
    assert all(second["meta"]["loaded"].values())
    assert t_second < t_first
    for k in ("W1", "b1", "W2", "b2", "W3", "b3"):
        assert np.array_equal(first[k], second[k])
    assert len(list(cache.glob("train-*.pt"))) == 1


def test_lp_moves_output_layer_minimally():
    rng = np.random.default_rng(0)
    w = {"W1": rng.normal(size=(5, 2)), "b1": rng.uniform(0.5, 1, 5), "W2": rng.normal(size=(5, 5)),
         "b2": rng.uniform(0.5, 1, 5), "W3": rng.normal(size=(1, 5)), "b3": np.array([0.3])}
    new, info = remove_offset(w)
    lam0 = forward(w, np.zeros((1, 2)), last_hidden=True)[0]
    r = float((w["W3"] @ lam0 + w["b3"])[0])
    assert abs(forward(new, np.zeros((1, 2)))[0]) < 1e-12
    # analytic optimum: min(|r|, |r| / ||lambda_0||_1)
    assert info["lp_objective"] == pytest.approx(min(abs(r), abs(r) / np.abs(lam0).sum()), rel=1e-6)


def test_empirical_roa_small(small_run):
    _, res, _ = small_run
    mask, area = empirical_roa(mpc_loop(res), BOX, grid=40, steps=200)
    assert mask.shape == (1600,)
    assert mask.reshape(40, 40)[20, 20]  # near the origin
    assert 5.0 < area < 32.0


@pytest.mark.slow
def test_full_size_run():
    res = build_mpc_network()
    meta = res["meta"]
    assert meta["n_samples"] == 62_500
    assert meta["mse"] < 5e-3
    loop = mpc_loop(res)
    loop.check_equilibrium()
    assert np.all(np.abs(meta["A_lin_eigenvalues"]) < 1)
    _, area = empirical_roa(loop, BOX)
    assert area > meta["feasible_area"]


@pytest.mark.slow
def test_full_mpc_example_algorithm1():
    """The full example (about 6 minutes): LAS with a quartic sigma_q inside the chords' box, checked regions
    that never shrink, and at least 98 % of the MPC feasible set's area (measured: 100.0 %, Algorithm 1 in under
    3 minutes)."""
    from nnsos.examples import mpc_problem
    from nnsos.problem import run_problem

    prob = mpc_problem()
    prob.compare = ()
    res = run_problem(prob)
    assert res.verdict == "LAS", res.reason
    assert res.region.degree == 4 and res.checks["simulation_violations"] == 0
    assert res.extra["sequential"]["regions_shrunk_points"] == 0
    assert res.extra["sequential"]["bounds_box"]["cuts"] > 0
    areas = res.extra["areas"]
    assert areas["certified"] >= 0.98 * areas["mpc_feasible_set"]


def test_training_without_torch_says_how_to_install(monkeypatch, tmp_path):
    import sys

    from nnsos.errors import InputError
    from nnsos.examples.mpc.train import train

    data = load_or_generate(DataSettings(grid=10), cache=tmp_path)
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(InputError, match=r"pip install torch==2\.13\.0"):
        train(data, TrainSettings(epochs=1), cache=tmp_path)


def test_reduced_mpc_example_algorithm1(tmp_path, monkeypatch):
    """CI-sized MPC imitation end to end: small data and training, Algorithm 1 with a quartic sigma_q."""
    monkeypatch.setenv("NNSOS_MPC_CACHE", str(tmp_path))
    from nnsos.examples import mpc_problem
    from nnsos.problem import run_problem

    prob = mpc_problem(epochs=200, samples_grid=50, sequential={"max_iter": 2}, roa_grid=60)
    prob.compare = ()
    res = run_problem(prob)
    assert res.verdict == "LAS", res.reason
    assert res.region is not None and res.region.degree == 4  # genuinely quartic sigma_q
    its = res.extra["sequential"]["iterations"]
    assert [it["alpha_A"] for it in its] == sorted(it["alpha_A"] for it in its)
    assert res.extra["sequential"]["regions_shrunk_points"] == 0
    areas = res.extra["areas"]
    assert 0 < areas["certified"] <= areas["empirical_roa"]
