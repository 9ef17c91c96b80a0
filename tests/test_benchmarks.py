"""The public benchmarks as built-in examples: data, loops equal to the READMEs' equations, equilibria, peer areas."""
from __future__ import annotations

import numpy as np
import pytest

from nnsos.analysis.result import AnalysisResult
from nnsos.examples import EXAMPLES, get_example
from nnsos.examples.benchmarks import DATA, BenchmarkAreas, Peer, data_dir, lsnc, pendulum_yin
from nnsos.models.semialgebraic import build_loop_sets

RNG = np.random.default_rng(7)
YIN_VARIANTS = ("tanh32", "relu32", "leaky_relu32")


def _csv(folder, name):
    return np.loadtxt(data_dir(folder) / name, delimiter=",", ndmin=2)


def _yin_direct(variant: str, x: np.ndarray) -> np.ndarray:
    """The README's pendulum with the network, written out in numpy (leaky slope 0.6 of the training script)."""
    act = {"tanh32": np.tanh, "relu32": lambda v: np.maximum(v, 0.0),
           "leaky_relu32": lambda v: np.maximum(v, 0.6 * v)}[variant]
    folder = f"pendulum-yin2021/{variant}"
    w1, w2, w3 = (_csv(folder, f"W{i}.csv") for i in (1, 2, 3))
    u = (act(act(x @ w1.T) @ w2.T) @ w3.T)[:, 0]
    dt, g, m, length, mu = 0.02, 10.0, 0.15, 0.5, 0.05
    theta, w = x[:, 0], x[:, 1]
    return np.column_stack([theta + dt * w, w + dt * (g / length * np.sin(theta) - mu / (m * length ** 2) * w
                                                      + u / (m * length ** 2))])


def _lsnc_u(bench: lsnc.Benchmark, x: np.ndarray) -> np.ndarray:
    ws = [_csv(bench.folder, f"W{i}.csv") for i in range(1, 5)]
    bs = [np.loadtxt(data_dir(bench.folder) / f"b{i}.csv", delimiter=",", ndmin=1) for i in range(1, 5)]

    def net(z):
        for w, b in zip(ws[:-1], bs[:-1]):
            z = np.maximum(z @ w.T + b, 0.0)
        return (z @ ws[-1].T + bs[-1])[:, 0]

    return np.clip(net(x) - net(np.zeros((1, 2))) + bench.u_eq, *bench.clamp)


def _pendulum_lsnc_direct(x: np.ndarray) -> np.ndarray:
    u = _lsnc_u(lsnc.PENDULUM, x)
    dt, m, length, beta, g = 0.05, 0.15, 0.5, 0.1, 9.81
    theta, w = x[:, 0], x[:, 1]
    return np.column_stack([theta + dt * w, w + dt * (-beta / (m * length ** 2) * w + g / length * np.sin(theta)
                                                      + u / (m * length ** 2))])


def _path_tracking_direct(x: np.ndarray) -> np.ndarray:
    u = _lsnc_u(lsnc.PATH_TRACKING, x)
    dt, v, length, radius = 0.05, 2.0, 1.0, 10.0
    d, theta = x[:, 0], x[:, 1]
    return np.column_stack([d + dt * v * np.sin(theta),
                            theta + dt * (v * u / length - np.cos(theta) / (radius / v - np.sin(theta)))])


CASES = [(f"pendulum_yin_{v}" if v != "tanh32" else "pendulum_yin", lambda x, v=v: _yin_direct(v, x))
         for v in YIN_VARIANTS]
CASES += [("pendulum_lsnc", _pendulum_lsnc_direct), ("path_tracking_lsnc", _path_tracking_direct)]


def test_data_shipped_with_licences():
    for folder in ("pendulum-yin2021", "pendulum-lsnc2024", "path-tracking-lsnc2024"):
        assert (DATA / folder / "LICENSE").read_text().startswith("MIT License")
        assert (DATA / folder / "README.md").is_file()
    for variant in YIN_VARIANTS:
        net = pendulum_yin.controller(variant)
        assert (net.n_inputs, net.widths, net.n_outputs) == (2, [32, 32], 1)
        assert all(not layer.b.any() for layer in net.layers)
    for bench in (lsnc.PENDULUM, lsnc.PATH_TRACKING):
        net = lsnc.controller(bench)
        assert (net.widths, net.n_outputs) == ([8, 8, 8], 1)
        p = bench.peer_P()
        assert p.shape == (2, 2) and np.allclose(p, p.T) and np.all(np.linalg.eigvalsh(p) > 0)


@pytest.mark.parametrize("name, direct", CASES, ids=[c[0] for c in CASES])
def test_loop_is_the_readme_loop(name, direct):
    problem = get_example(name)
    lo, hi = problem.box
    x = RNG.uniform(lo, hi, size=(200, 2))
    np.testing.assert_allclose(problem.loop.step(x), direct(x), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(problem.postprocess.step(x), direct(x), rtol=1e-12, atol=1e-12)  # empirical ROA's
    assert problem.source == {"example": name}
    assert problem.method == "sequential" and problem.settings.sequential.bounds_box is not None


@pytest.mark.parametrize("name", [c[0] for c in CASES])
def test_equilibrium_at_origin(name):
    loop = get_example(name).loop
    assert np.max(np.abs(loop.step(np.zeros((1, 2))))) <= 1e-15
    build_loop_sets(loop)  # shifts to the equilibrium (raises if the origin is not one)


@pytest.mark.parametrize("bench", [lsnc.PENDULUM, lsnc.PATH_TRACKING], ids=["pendulum", "path_tracking"])
def test_controller_gives_u_eq_at_origin(bench):
    assert lsnc.controller(bench).forward(np.zeros(2))[0] == pytest.approx(bench.u_eq, abs=1e-14)
    x = RNG.uniform(-1, 1, size=(50, 2))
    np.testing.assert_allclose(np.clip(lsnc.controller(bench).forward(x)[:, 0], *bench.clamp), _lsnc_u(bench, x),
                               rtol=1e-12, atol=1e-13)


def test_leaky_slope_is_the_training_scripts():
    act = pendulum_yin.controller("leaky_relu32").layers[0].activations[0]
    assert act.name == "leaky_relu" and act.params() == {"slope": 0.6}


def test_yin_iqc_uses_the_same_symmetric_box():
    settings = get_example("pendulum_yin").settings
    lo, hi = settings.iqc.bounds_box
    np.testing.assert_array_equal(-lo, hi)
    for a, b in zip(settings.sequential.bounds_box, settings.iqc.bounds_box):
        np.testing.assert_array_equal(a, b)
    assert get_example("pendulum_yin").compare == ("iqc",)


@pytest.mark.parametrize("name, level", [("pendulum_lsnc", 75.2487), ("path_tracking_lsnc", 1.8576)])
def test_peer_area_positive_inside_box(name, level):
    problem = get_example(name)
    post = BenchmarkAreas(problem.box, problem.postprocess.peer, problem.postprocess.step, grid=80, steps=300)
    empty = AnalysisResult("not_certified", "test", "sequential", "clarabel", "n/a")
    out = post(problem, empty)
    areas = out["areas"]
    assert out["peer"]["level"] == level
    assert 0 < areas["peer"] < areas["box"] == pytest.approx(float(np.prod(problem.box[1] - problem.box[0])))
    assert areas["certified"] is None and areas["certified_over_peer"] is None
    # the ellipse's own area bounds its part inside the box (lattice error: one cell row around it)
    p = np.asarray(out["peer"]["P"])
    ellipse = np.pi * level / np.sqrt(np.linalg.det(p))
    assert areas["peer"] <= ellipse * 1.05
    assert 0 < areas["empirical"] <= areas["box"]
    assert np.array_equal(post.masks["peer"], post.fields["peer"] < 0.0)


def test_regions_figure_draws_the_regions_and_the_box_of_the_cuts(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    drawn = {}
    monkeypatch.setattr(Figure, "savefig", lambda fig, path, **kw: drawn.update(axes=fig.axes[0], path=path))
    problem = get_example("pendulum_lsnc")
    post = BenchmarkAreas(problem.box, problem.postprocess.peer, problem.postprocess.step, grid=40, steps=50)
    post(problem, AnalysisResult("not_certified", "test", "sequential", "clarabel", "n/a"))
    post.figure(problem)(tmp_path)
    ax = drawn["axes"]
    labels = [line.get_label() for line in ax.get_lines()]
    assert any("75.2487" in label for label in labels) and any("box of the cuts" in label for label in labels)
    (box,) = ax.patches  # Algorithm 1's bounds_box, |theta| <= 1.6, |w| <= 12
    assert box.get_xy() == pytest.approx((-1.6, -12.0)) and box.get_width() == pytest.approx(3.2)
    assert drawn["path"] == tmp_path / "regions.png"


def test_iqc_peer_read_from_the_comparison_record():
    peer = Peer("iqc")
    result = AnalysisResult("LAS", "test", "sequential", "clarabel", "solved")
    assert peer.form(result)[0] is None
    result.extra["comparison"] = {"iqc": {"verdict": "LAS", "details": {"P": [[2.0, 0.0], [0.0, 1.0]]}}}
    p, level = peer.form(result)
    assert level == 1.0 and p[0, 0] == 2.0


def test_registered_with_variants():
    for name in ("pendulum_yin", "pendulum_yin_relu32", "pendulum_yin_leaky_relu32", "pendulum_lsnc",
                 "path_tracking_lsnc"):
        assert name in EXAMPLES


def test_cli_variant_selects_the_example(monkeypatch):
    from typer.testing import CliRunner

    import nnsos.cli as cli

    seen = []
    monkeypatch.setattr(cli, "_run", lambda problem, *args: seen.append(problem.source))
    for variant in ("relu32", "tanh32"):  # tanh32, the default variant, is pendulum_yin itself
        res = CliRunner().invoke(cli.app, ["example", "pendulum_yin", "--variant", variant])
        assert res.exit_code == 0, res.output
    assert seen == [{"example": "pendulum_yin_relu32"}, {"example": "pendulum_yin"}]
    res = CliRunner().invoke(cli.app, ["example", "pendulum_yin", "--variant", "relu64"])
    assert res.exit_code == 2 and "unknown example 'pendulum_yin_relu64'" in res.output


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pendulum_yin", "pendulum_yin_leaky_relu32", "pendulum_yin_relu32"])
def test_yin_pendulum_certified_from_the_iqc_ellipse(name):
    """The tanh32 (64 true tanh neurons, constant multipliers of the cuts), leaky_relu32 and relu32 (64 neurons at
    their kinks, pair products; relu32's ellipse with the pairs too) variants on the true pendulum, issue 15's
    must-show for relu32 included: Algorithm 1 started from the ``iqc`` ellipse of its box is LAS, sound and clean
    in simulation, and its region is nearly that ellipse (measured 0.993, 1.01 and 1.0 of the peer's lattice area;
    5 to 8 minutes each)."""
    from nnsos.problem import run_problem

    res = run_problem(get_example(name))
    assert res.verdict == "LAS", res.reason
    assert res.checks["sound"] and res.checks["simulation_violations"] == 0
    assert res.extra["comparison"]["iqc"]["verdict"] == "LAS"
    assert res.extra["areas"]["certified_over_peer"] >= 0.95


@pytest.mark.slow
@pytest.mark.parametrize("name, ratio", [("pendulum_lsnc", 0.24), ("path_tracking_lsnc", 0.24)])
def test_lsnc_benchmarks_certified_with_their_measured_ratio(name, ratio):
    """Both Yang et al. benchmarks: LAS, sound, clean in simulation, and at least the ratio to the peer's area
    measured at this stop (0.249 and 0.244; about 40 s each)."""
    from nnsos.problem import run_problem

    res = run_problem(get_example(name))
    assert res.verdict == "LAS", res.reason
    assert res.checks["sound"] and res.checks["simulation_violations"] == 0
    assert res.extra["areas"]["certified_over_peer"] >= ratio
