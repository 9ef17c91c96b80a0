"""Built-in examples: the paper's problems as code, each a function returning a :class:`~nnsos.problem.Problem`."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from nnsos.analysis.options import LocalOptions, SequentialOptions, Settings
from nnsos.errors import InputError
from nnsos.problem import Problem


def _msd() -> Problem:
    from nnsos.examples import msd
    from nnsos.report import plots

    return Problem("msd", msd.build(), "global", box=(np.array([-6.0, -6.0]), np.array([6.0, 6.0])),
                   figures=[lambda out: plots.activation_comparison(out / "activations.png")])


def _counterexample() -> Problem:
    from nnsos.examples import counterexample
    from nnsos.report import plots

    def figure(out: Path) -> Path:
        return plots.counterexample_figure(counterexample.paper_lyapunov(), counterexample.Q_BOUND,
                                           out / "counterexample.png")

    return Problem("counterexample", counterexample.build(), "local", region=counterexample.region(),
                   box=(np.array([-1.0]), np.array([1.0])), settings=Settings(local=LocalOptions(multiplier_degree=6)),
                   figures=[figure])


def _sat1d() -> Problem:
    from nnsos.examples import saturated
    from nnsos.poly.polynomial import Polynomial

    (x,) = Polynomial.variables(1)
    return Problem("sat1d", saturated.sat1d(), "sequential", region=[2.25 - x * x],
                   box=(np.array([-3.0]), np.array([3.0])), settings=Settings(local=LocalOptions(lyapunov_degree=4)))


def _sat_lqr() -> Problem:
    from nnsos.examples import saturated
    from nnsos.poly.polynomial import Polynomial

    x1, x2 = Polynomial.variables(2)
    return Problem("sat_lqr", saturated.sat_lqr(), "sequential", region=[1.0 - x1 * x1 / 4.0 - x2 * x2],
                   box=(np.array([-4.0, -2.0]), np.array([4.0, 2.0])),
                   settings=Settings(local=LocalOptions(lyapunov_degree=2, multiplier_degree=4)))


def mpc_problem(epochs: int = 2000, samples_grid: int = 250, sequential: dict | None = None,
                roa_grid: int = 200, hidden: tuple[int, ...] = (5, 5)) -> Problem:
    """The paper's MPC imitation (section "MPC Imitation"): tube MPC, data, training (all cached), then Algorithm 1
    with the two-step method for comparison; ``epochs``/``samples_grid`` give the reduced CI variant and
    ``hidden`` other network sizes (the scaling benchmark)."""
    from nnsos.check.simulation import empirical_roa
    from nnsos.examples import mpc
    from nnsos.poly.polynomial import Polynomial

    net = mpc.build_mpc_network(epochs=epochs, samples_grid=samples_grid, hidden=tuple(hidden))
    meta = net["meta"]
    loop = mpc.mpc_loop(net)
    box = (np.array([-4.0, -2.0]), np.array([4.0, 2.0]))
    x1, x2 = Polynomial.variables(2)
    ext = np.abs(np.asarray(meta["feasible_extent"], dtype=float)).reshape(-1)
    a, b = 0.9 * ext[0], 0.9 * ext[-1]
    q = 1.0 - x1 * x1 / (a * a) - x2 * x2 / (b * b)

    def post(problem: Problem, result) -> dict:
        _, roa_area = empirical_roa(problem.loop, box, grid=roa_grid, steps=300)
        cert = result.extra.get("certified_area_in_box") or 0.0
        feas = float(meta["feasible_area"])
        return {"areas": {"box": [box[0].tolist(), box[1].tolist()], "certified": cert,
                          "mpc_feasible_set": feas, "empirical_roa": roa_area,
                          "certified_over_empirical": cert / roa_area if roa_area else None,
                          "certified_over_mpc_feasible": cert / feas if feas else None},
                "mpc": {"timings_s": meta["timings"], "loaded_from_cache": meta["loaded"], "K": meta["K"],
                        "v_max": meta["v_max"], "n_Xf": meta["n_Xf"], "n_samples": meta["n_samples"],
                        "n_feasible": meta["n_feasible"], "mse": meta["mse"], "lp": meta["lp"],
                        "A_lin_eigenvalues": meta["A_lin_eigenvalues"]},
                "paper": {"iterations": 7, "alpha_B": 2.84, "note": "the paper's own trained network"}}

    from scipy.spatial import ConvexHull

    from nnsos.analysis.initial import inscribed_lyapunov_P
    from nnsos.analysis.sequential_sdp import FAMILIES

    # the pair products g_i g_j let the certificate follow neurons switching: without them Algorithm 1 stops at
    # the activation region of the origin (certified 1.85 of its 1.96 in the box), with them it reaches past it
    # degree-2 multipliers on the equalities let the pair products act (without them facial reduction finds most
    # pair multipliers forced to zero), and ReLU chords over a box around the MPC feasible set tighten the
    # relaxation where neurons switch; Algorithm 1 proves its region stays inside that box
    # Algorithm 1 keeps the tilt of its first ellipse: start from the largest Lyapunov ellipse of the
    # linearisation inside the MPC feasible set instead of the paper's P - A^T P A = I (steep, across that set);
    # each line search keeps the 56 of 561 pair products that carried most weight in the step it starts from,
    # and stops at 0.5 %, as does the iteration (measured: 102 % of the feasible set's area in 4 iterations,
    # under 3 minutes; a fifth iteration at 0.1 % adds nothing; with 0.1 % line searches 105 % in about 10 minutes);
    # the paper's bisections: the backtracking default took 95 s but reached 96.9 % (5 iterations, 34 SDPs)
    hull = ConvexHull(np.asarray(meta["feasible_polygon"]))
    p0 = inscribed_lyapunov_P(loop.linearization(), np.hstack([hull.equations[:, :2], -hull.equations[:, 2:]]))
    seq = {"sigma_q": "quartic_sparse", "families": FAMILIES + ("g_pairs",), "eq_degree": 2,
           "bounds_box": (np.array([-3.0, -1.5]), np.array([3.0, 1.5])), "initial_P": p0, "pairs_keep": 56,
           "ls_tol": 0.005, "rel_tol": 0.005, "line_search": "paper", **(sequential or {})}
    name = "mpc" if tuple(hidden) == (5, 5) else "mpc_" + "x".join(str(h) for h in hidden)
    return Problem(name, loop, "sequential", region=[q], box=box,
                   settings=Settings(sequential=SequentialOptions(**seq),
                                     local=LocalOptions(lyapunov_degree=2, multiplier_degree=4)),
                   compare=("local",), postprocess=post,
                   curves=[(np.asarray(meta["feasible_polygon"]), "MPC feasible set")])


def _benchmark(module: str, builder: str, *args: str) -> Callable[[], Problem]:
    """A builder of :mod:`nnsos.examples.benchmarks`, imported when the example is built."""

    def build() -> Problem:
        import importlib

        return getattr(importlib.import_module(f"nnsos.examples.benchmarks.{module}"), builder)(*args)

    return build


EXAMPLES: dict[str, tuple[str, Callable[[], Problem]]] = {
    "msd": ("paper: implicit mass-spring-damper, global stability with a quartic V (default, make demo)", _msd),
    "counterexample": ("paper Example 1: x+ = 2x over Q = {x^2 <= 1/4}; must never be certified", _counterexample),
    "mpc": ("paper: ReLU network imitating a tube MPC; Algorithm 1 vs two-step (trains once, cached)", mpc_problem),
    "sat1d": ("x+ = 1.5x - sat(x): locally, not globally stable; region of attraction (-2, 2)", _sat1d),
    "sat_lqr": ("paper's saturated unstable plant with its LQR gain: local stability only", _sat_lqr),
    "pendulum_yin": ("benchmark: pendulum (true sin) with Yin et al.'s 2-32-32-1 tanh network; Algorithm 1 vs the "
                     "iqc ellipse (--variant relu32, leaky_relu32)", _benchmark("pendulum_yin", "problem", "tanh32")),
    "pendulum_yin_relu32": ("benchmark: pendulum_yin with the 2-32-32-1 ReLU network",
                            _benchmark("pendulum_yin", "problem", "relu32")),
    "pendulum_yin_leaky_relu32": ("benchmark: pendulum_yin with the 2-32-32-1 leaky ReLU network (slope 0.6)",
                                  _benchmark("pendulum_yin", "problem", "leaky_relu32")),
    "pendulum_lsnc": ("benchmark: pendulum (true sin) with Yang et al.'s clamped 2-8-8-8-1 ReLU network; vs their "
                      "x^T P x < 75.25", _benchmark("lsnc", "pendulum_problem")),
    "path_tracking_lsnc": ("benchmark: path tracking (sin, cos, quotient) with Yang et al.'s clamped ReLU network; "
                           "vs their x^T P x < 1.858", _benchmark("lsnc", "path_tracking_problem")),
}


DEFAULT_VARIANTS = {"pendulum_yin": "tanh32"}
"""The variant an example runs without ``--variant`` (that name selects it too)."""


def example_name(name: str, variant: str | None = None) -> str:
    """The registered name of ``name`` with ``variant``: ``<name>_<variant>``, or ``name`` itself for no variant
    or its default one (:data:`DEFAULT_VARIANTS`)."""
    return name if variant is None or DEFAULT_VARIANTS.get(name) == variant else f"{name}_{variant}"


def get_example(name: str) -> Problem:
    """Build a built-in example by name."""
    if name not in EXAMPLES:
        raise InputError(f"unknown example {name!r}; available: {', '.join(sorted(EXAMPLES))}")
    text, build = EXAMPLES[name]
    problem = build()
    problem.description = text
    problem.source = {"example": name}
    return problem


def describe() -> dict[str, str]:
    """Name -> one-line description of every example."""
    return {name: text for name, (text, _) in EXAMPLES.items()}
