"""Scaling benchmark: ReLU controllers of growing size on the paper's 2-state saturated plant.

Each network imitates the tube MPC of the paper's second example (same data, trained with Adam, cached;
:func:`nnsos.examples.mpc_problem` with ``hidden``), its output saturated by the paper's two ReLU neurons.
For every size the suite measures

* one step of Algorithm 1 (problem A at ``alpha_0``): SDP size, build, solve and check time;
* Algorithm 1 itself (quadratic ``sigma_q``, the paper's settings, a wall-clock budget per network): verdict,
  iterations, SDPs, certified area in the box ``[-4, 4] x [-2, 2]``;
* the two-step method, when its SDP is small enough to build (its multipliers live on the successor lifting
  variables too, so they grow fastest; the estimate is reported when it is skipped),

and fits the growth exponent ``t ~ neurons^k`` by least squares on the log-log data. Each row also gives the
overhead ratio ``(build + check) / solve`` (seconds outside the solver per solver second) and the interior-point
iterations of the certificate's SDP.

Named rows (:data:`NAMED_ROWS`, selected by name in ``--networks``) measure one whole run of a larger problem:
``relu32_global`` is Yin et al.'s 2-32-32-1 ReLU controller on the linearised pendulum, method ``global`` with a
quadratic ``V`` (:func:`relu32_global_problem`): verdict, build/solve/check seconds, peak resident memory, the
size of the written outputs and of the SDP.
"""
from __future__ import annotations

import resource
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Union

from nnsos.analysis.options import GlobalOptions, SequentialOptions, Settings
from nnsos.analysis.result import AnalysisResult
from nnsos.bench.common import first_problem_a, fit_exponent, markdown_table, psd_scalars
from nnsos.examples import mpc_problem
from nnsos.examples.benchmarks import pendulum_yin
from nnsos.models.builders import plant_loop
from nnsos.models.plant import PlantExpressions
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import Problem, region_area, run_method
from nnsos.report.writer import write_outputs

NETWORKS: tuple[tuple[int, ...], ...] = ((5, 5), (10, 10), (16, 16), (32, 32), (8, 8, 8))
"""The issue's sizes: 2x5, 2x10, 2x16, 2x32 and 3x8 hidden ReLU neurons."""

Network = Union[tuple[int, ...], str]
"""One entry of ``--networks``: hidden layer widths, or the name of a row of :data:`NAMED_ROWS`."""

RELU32_LABEL = "relu32 pendulum (global)"
"""The table's name of the ``relu32_global`` row."""

PAPER_SEQUENTIAL = {key: SequentialOptions.model_fields[key].default for key in (
    "sigma_q", "families", "eq_degree", "bounds_box", "initial_P", "pairs_keep", "ls_tol", "rel_tol", "line_search")}
"""Algorithm 1 as in the paper for every network of the suite: a quadratic ``sigma_q``, the default multiplier
families, no pair products, the linearisation's ``P - A^T P A = I`` start, ``rel_tol = 1e-3`` and the default
(backtracking) line searches (the MPC example's own tuning for its 2x5 network -- pair products, a start inside
the MPC feasible set, 0.5 % bisections -- is reset, so that the rows compare sizes, not settings)."""

TWO_STEP_LIMIT = 50_000
"""Largest estimated PSD scalar count of the two-step decrease SDP that the suite builds and solves."""


def label(hidden: tuple[int, ...]) -> str:
    """``"2x16"`` style name of a network."""
    return f"{len(hidden)}x{hidden[0]}" if len(set(hidden)) == 1 else "-".join(map(str, hidden))


def two_step_estimate(neurons: int, n: int = 2) -> int:
    """PSD scalars of the two-step decrease SDP's inequality multipliers: about ``2 m`` inequalities (``m`` lifting
    variables, each with its successor) times a ``(nv + 1)``-monomial Gram block, ``nv = n + 2 m``."""
    nv = n + 2 * neurons
    return 2 * 2 * neurons * (nv + 1) * (nv + 2) // 2


def overhead_ratio(timing: dict) -> float | None:
    """``(build_s + check_s) / solve_s`` of a timing record (``None`` without a positive solve time)."""
    solve = timing.get("solve_s")
    if not solve or solve <= 0:
        return None
    return (timing.get("build_s", 0.0) + timing.get("check_s", 0.0)) / solve


def solver_iterations(result: AnalysisResult) -> int | None:
    """Interior-point iterations summed over the programs of the certificate (``result.json`` ``solves``)."""
    solves = result.extra.get("solves") or []
    return sum(int(s["iterations"]) for s in solves) if solves else None


def run_network(hidden: tuple[int, ...], budget_s: float, epochs: int = 500, workers: int = 2,
                progress: Callable[[str], None] = lambda s: None) -> dict:
    """All measurements for one network (see the module docstring)."""
    neurons = sum(hidden) + 2  # plus the two saturation neurons
    problem = mpc_problem(epochs=epochs, hidden=hidden, sequential={**PAPER_SEQUENTIAL, "workers": workers,
                                                                     "time_budget_s": budget_s})
    row = {"network": label(hidden), "neurons": neurons}
    step = first_problem_a(problem)
    row.update({f"A0_{k}": v for k, v in step.items()})
    row["A0_overhead_ratio"] = overhead_ratio(step)
    progress(f"{row['network']}: first problem A {step['status']}, solve {step['solve_s']:.2f} s")
    t0 = time.perf_counter()
    res = run_method(problem, "sequential", progress=lambda s: progress(f"{row['network']}: {s}"))
    seq = res.extra.get("sequential", {})
    row.update({"seq_verdict": res.verdict, "seq_s": time.perf_counter() - t0, "seq_iterations": len(seq.get("iterations", [])),
                "seq_sdps": seq.get("sdps"), "seq_message": seq.get("message"),
                "seq_sound": res.checks.get("sound"), "seq_violations": res.checks.get("simulation_violations"),
                "seq_area": region_area(problem, res) if res.certified else None,
                "seq_overhead_ratio": overhead_ratio(res.timing), "seq_solver_iterations": solver_iterations(res)})
    estimate = two_step_estimate(neurons)
    row["two_step_estimate_scalars"] = estimate
    if estimate <= TWO_STEP_LIMIT:
        t0 = time.perf_counter()
        loc = run_method(problem, "local")
        row.update({"two_step_verdict": loc.verdict, "two_step_s": time.perf_counter() - t0,
                    "two_step_largest_block": max(loc.sdp.get("psd_blocks", [0]) or [0]),
                    "two_step_area": region_area(problem, loc) if loc.certified else None})
    else:
        row.update({"two_step_verdict": f"not run (~{estimate:,} PSD scalars)", "two_step_s": None})
    progress(f"{row['network']}: sequential {row['seq_verdict']} in {row['seq_s']:.1f} s, two-step {row['two_step_verdict']}")
    return row


def relu32_global_problem() -> Problem:
    """Yin et al.'s relu32 controller on the pendulum linearised at the origin (``sin(theta) ~ theta``), method
    ``global`` with a quadratic ``V``, sampled over the README's box."""
    theta, w, u = Polynomial.variables(3)
    dt, g, length, ml2 = pendulum_yin.DT, pendulum_yin.G, pendulum_yin.L, pendulum_yin.M * pendulum_yin.L ** 2
    polys = [theta + w * dt, w + (theta * (g / length) - w * (pendulum_yin.MU / ml2) + u * (1.0 / ml2)) * dt]
    loop = plant_loop(PlantExpressions(polys, [], [], ["theta", "w"], ["u"]), pendulum_yin.controller("relu32"),
                      name="relu32_lin")
    return Problem("relu32_lin", loop, "global", box=pendulum_yin.BOX,
                   settings=Settings(global_=GlobalOptions(lyapunov_degree=2)))


def _peak_rss_mb() -> float:
    """Peak resident memory of this process, MB: ``VmHWM`` of ``/proc/self/status`` where there is one (Linux
    carries ``ru_maxrss`` over ``exec``, so a spawned worker would report its parent's peak), else ``ru_maxrss``
    (KiB on Linux, bytes on macOS)."""
    status = Path("/proc/self/status")
    if status.exists():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024 / 1e6
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1e6 if sys.platform == "darwin" else peak * 1024 / 1e6


def measure_relu32_global() -> dict:
    """The ``relu32_global`` row, measured in this process: one run, its outputs written to a temporary folder."""
    problem = relu32_global_problem()
    t0 = time.perf_counter()
    res = run_method(problem, "global")
    wall = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t1 = time.perf_counter()
        write_outputs(res, problem, Path(tmp))
        write_s = time.perf_counter() - t1
        nbytes = sum(f.stat().st_size for f in Path(tmp).iterdir() if f.is_file())
    blocks = res.sdp.get("psd_blocks") or []
    return {"network": RELU32_LABEL, "name": "relu32_global", "verdict": res.verdict,
            "reason": res.reason, **{k: res.timing.get(k) for k in ("build_s", "solve_s", "check_s", "total_s")},
            "wall_s": wall, "overhead_ratio": overhead_ratio(res.timing), "solver_iterations": solver_iterations(res),
            "peak_rss_mb": round(_peak_rss_mb()), "outputs_mb": nbytes / 1e6, "write_s": write_s,
            "psd_blocks": len(blocks), "psd_scalars": psd_scalars(blocks), "rows": res.sdp.get("n_eq")}


def run_relu32_global(progress: Callable[[str], None] = lambda s: None) -> dict:
    """:func:`measure_relu32_global` in a fresh (spawned) process, so that its peak memory is the row's own."""
    progress(f"{RELU32_LABEL}: running in a worker process")
    with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
        row = pool.submit(measure_relu32_global).result()
    progress(f"{row['network']}: {row['verdict']} in {row['total_s']:.1f} s, peak {row['peak_rss_mb']:.0f} MB")
    return row


NAMED_ROWS: dict[str, Callable[[Callable[[str], None]], dict]] = {"relu32_global": run_relu32_global}
"""Rows selected by name only (not in the default list): name -> the function measuring the row, given
``progress``."""


def run_scaling(networks: tuple[Network, ...] = NETWORKS, budget_s: float = 420.0, epochs: int = 500,
                workers: int = 2, progress: Callable[[str], None] = lambda s: None) -> dict:
    """The scaling table and growth exponents (first-step solve time and Algorithm 1 time against neurons), and
    the named rows (``named_rows``) given by name in ``networks``."""
    rows = [run_network(h, budget_s, epochs, workers, progress) for h in networks if not isinstance(h, str)]
    named = [NAMED_ROWS[h](progress) for h in networks if isinstance(h, str)]
    n = [r["neurons"] for r in rows]
    exponents = {"first_step_solve": fit_exponent(n, [r["A0_solve_s"] for r in rows]),
                 "first_step_total": fit_exponent(n, [r["A0_build_s"] + r["A0_solve_s"] + r["A0_check_s"] for r in rows]),
                 "first_step_psd_scalars": fit_exponent(n, [r["A0_psd_scalars"] for r in rows])}
    return {"rows": rows, "named_rows": named, "growth_exponents": exponents, "budget_s": budget_s, "epochs": epochs}


COLUMNS = [("network", "network"), ("neurons", "neurons"), ("A0_variables", "vars"),
           ("A0_largest_block", "largest block"), ("A0_psd_scalars", "PSD scalars"), ("A0_rows", "rows"),
           ("A0_build_s", "build s"), ("A0_solve_s", "solve s"), ("A0_check_s", "check s"),
           ("A0_overhead_ratio", "(build+check)/solve"), ("seq_verdict", "Alg. 1"),
           ("seq_violations", "sim. violations"), ("seq_iterations", "iter"), ("seq_sdps", "SDPs"),
           ("seq_s", "Alg. 1 s"), ("seq_overhead_ratio", "Alg. 1 (build+check)/solve"),
           ("seq_solver_iterations", "cert. solver iter"),
           ("seq_area", "area"), ("two_step_verdict", "two-step"), ("two_step_s", "two-step s")]


NAMED_COLUMNS = [("network", "row"), ("verdict", "verdict"), ("build_s", "build s"), ("solve_s", "solve s"),
                 ("check_s", "check s"), ("total_s", "total s"), ("overhead_ratio", "(build+check)/solve"),
                 ("solver_iterations", "solver iter"), ("peak_rss_mb", "peak RSS MB"), ("write_s", "write s"),
                 ("outputs_mb", "outputs MB"), ("psd_blocks", "PSD blocks"), ("psd_scalars", "PSD scalars"), ("rows", "rows")]


def markdown(result: dict) -> str:
    """The scaling table and exponents, then the named rows, as Markdown."""
    parts = []
    if result["rows"]:
        exp = result["growth_exponents"]
        fmt = lambda v: "n/a" if v is None else f"{v:.2f}"  # noqa: E731
        parts.append(markdown_table(result["rows"], COLUMNS) + "\n\nGrowth exponents (time ~ neurons^k): "
                     f"first-step solve {fmt(exp['first_step_solve'])}, first-step build+solve+check "
                     f"{fmt(exp['first_step_total'])}; PSD scalars ~ neurons^{fmt(exp['first_step_psd_scalars'])}. "
                     f"Algorithm 1 budget {result['budget_s']:g} s per network.")
    if result.get("named_rows"):
        parts.append("Whole runs, each in its own process (peak RSS over the run and the writing of its outputs: "
                     "result.json, certificate, report, figures):\n\n"
                     + markdown_table(result["named_rows"], NAMED_COLUMNS))
    return "\n\n".join(parts) + "\n"
