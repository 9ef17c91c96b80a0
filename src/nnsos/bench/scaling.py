"""Scaling benchmark: ReLU controllers of growing size on the paper's 2-state saturated plant.

Each network imitates the tube MPC of the paper's second example (same data, trained with Adam, cached;
:func:`nnsos.examples.mpc_problem` with ``hidden``), its output saturated by the paper's two ReLU neurons.
For every size the suite measures

* one step of Algorithm 1 (problem A at ``alpha_0``): SDP size, build, solve and check time;
* Algorithm 1 itself (quadratic ``sigma_q``, the paper's settings, a wall-clock budget per network): verdict,
  iterations, SDPs, certified area in the box ``[-4, 4] x [-2, 2]``;
* the two-step method, when its SDP is small enough to build (its multipliers live on the successor lifting
  variables too, so they grow fastest; the estimate is reported when it is skipped),

and fits the growth exponent ``t ~ neurons^k`` by least squares on the log-log data.
"""
from __future__ import annotations

import time
from typing import Callable

from nnsos.bench.common import first_problem_a, fit_exponent, markdown_table
from nnsos.examples import mpc_problem
from nnsos.problem import region_area, run_method

NETWORKS: tuple[tuple[int, ...], ...] = ((5, 5), (10, 10), (16, 16), (32, 32), (8, 8, 8))
"""The issue's sizes: 2x5, 2x10, 2x16, 2x32 and 3x8 hidden ReLU neurons."""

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


def run_network(hidden: tuple[int, ...], budget_s: float, epochs: int = 500, workers: int = 2,
                progress: Callable[[str], None] = lambda s: None) -> dict:
    """All measurements for one network (see the module docstring)."""
    neurons = sum(hidden) + 2  # plus the two saturation neurons
    problem = mpc_problem(epochs=epochs, hidden=hidden, sequential={"sigma_q": "quadratic", "workers": workers,
                                                                     "time_budget_s": budget_s})
    row = {"network": label(hidden), "neurons": neurons}
    step = first_problem_a(problem)
    row.update({f"A0_{k}": v for k, v in step.items()})
    progress(f"{row['network']}: first problem A {step['status']}, solve {step['solve_s']:.2f} s")
    t0 = time.perf_counter()
    res = run_method(problem, "sequential", progress=lambda s: progress(f"{row['network']}: {s}"))
    seq = res.extra.get("sequential", {})
    row.update({"seq_verdict": res.verdict, "seq_s": time.perf_counter() - t0, "seq_iterations": len(seq.get("iterations", [])),
                "seq_sdps": seq.get("sdps"), "seq_message": seq.get("message"),
                "seq_sound": res.checks.get("sound"), "seq_violations": res.checks.get("simulation_violations"),
                "seq_area": region_area(problem, res) if res.certified else None})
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


def run_scaling(networks: tuple[tuple[int, ...], ...] = NETWORKS, budget_s: float = 420.0, epochs: int = 500,
                workers: int = 2, progress: Callable[[str], None] = lambda s: None) -> dict:
    """The scaling table and growth exponents (first-step solve time and Algorithm 1 time against neurons)."""
    rows = [run_network(h, budget_s, epochs, workers, progress) for h in networks]
    n = [r["neurons"] for r in rows]
    exponents = {"first_step_solve": fit_exponent(n, [r["A0_solve_s"] for r in rows]),
                 "first_step_total": fit_exponent(n, [r["A0_build_s"] + r["A0_solve_s"] + r["A0_check_s"] for r in rows]),
                 "first_step_psd_scalars": fit_exponent(n, [r["A0_psd_scalars"] for r in rows])}
    return {"rows": rows, "growth_exponents": exponents, "budget_s": budget_s, "epochs": epochs}


COLUMNS = [("network", "network"), ("neurons", "neurons"), ("A0_variables", "vars"), ("A0_largest_block", "largest block"),
           ("A0_psd_scalars", "PSD scalars"), ("A0_rows", "rows"), ("A0_build_s", "build s"), ("A0_solve_s", "solve s"),
           ("A0_check_s", "check s"), ("seq_verdict", "Alg. 1"), ("seq_violations", "sim. violations"), ("seq_iterations", "iter"), ("seq_sdps", "SDPs"),
           ("seq_s", "Alg. 1 s"), ("seq_area", "area"), ("two_step_verdict", "two-step"), ("two_step_s", "two-step s")]


def markdown(result: dict) -> str:
    """The scaling table and exponents as Markdown."""
    exp = result["growth_exponents"]
    text = markdown_table(result["rows"], COLUMNS)
    fmt = lambda v: "n/a" if v is None else f"{v:.2f}"  # noqa: E731
    return (text + f"\n\nGrowth exponents (time ~ neurons^k): first-step solve {fmt(exp['first_step_solve'])}, "
            f"first-step build+solve+check {fmt(exp['first_step_total'])}; PSD scalars ~ neurons^"
            f"{fmt(exp['first_step_psd_scalars'])}. Algorithm 1 budget {result['budget_s']:g} s per network.\n")
