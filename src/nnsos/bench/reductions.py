"""Reductions on against off, on the MPC-imitation network (issue: at least 3x fewer PSD scalars, same verdict).

For each reduction of :class:`~nnsos.analysis.reductions.Reductions` the suite switches it off alone, then
all of them together (the unreduced formulation), and builds Algorithm 1's first SDP (problem A at
``alpha_0``): PSD scalars, rows, build and solve time, and whether the certificate check proves it. A
formulation larger than ``solve_limit`` PSD scalars is only built and counted (an interior-point solve of
it would not finish here) and a solve stops after ``time_limit`` seconds; the table says so. Algorithm 1
itself is then run with all reductions on, with term sparsity off and with facial reduction off, and the
certified areas are compared.
"""
from __future__ import annotations

import time
from typing import Callable

from nnsos.analysis.reductions import Reductions
from nnsos.bench.common import first_problem_a, markdown_table, with_settings
from nnsos.examples import mpc_problem
from nnsos.problem import Problem, region_area, run_method


def _variants() -> list[tuple[str, Reductions]]:
    out = [("all on", Reductions())]
    out += [(f"{name} off", Reductions(**{name: False})) for name in Reductions.names()]
    return out + [("all off (unreduced)", Reductions.none())]


def run_reductions(problem: Problem | None = None, solve_limit: int = 60_000, time_limit: float = 300.0,
                   algorithm1: bool = True, progress: Callable[[str], None] = lambda s: None) -> dict:
    """The reductions table (first SDP per variant) and the Algorithm 1 on/off runs."""
    problem = problem or mpc_problem()
    rows = []
    for name, red in _variants():
        row = first_problem_a(problem, red, time_limit=time_limit, solve_limit=solve_limit)
        row["variant"] = name
        rows.append(row)
        progress(f"reductions / {name}: {row['psd_scalars']} PSD scalars, {row['status']}")
    base = rows[0]
    for r in rows:
        r["scalar_ratio"] = r["psd_scalars"] / base["psd_scalars"]
        r["solve_ratio"] = r["solve_s"] / base["solve_s"] if "solve_s" in r and base.get("solve_s") else None
    runs = []
    if algorithm1:
        for name, red in [("all on", Reductions()), ("term_sparsity off", Reductions(term_sparsity=False)),
                          ("facial off", Reductions(facial=False))]:
            p = with_settings(problem, reductions=red.to_dict())
            t0 = time.perf_counter()
            res = run_method(p, "sequential")
            seq = res.extra.get("sequential", {})
            runs.append({"variant": name, "verdict": res.verdict, "seconds": time.perf_counter() - t0,
                         "iterations": len(seq.get("iterations", [])), "sdps": seq.get("sdps"),
                         "area": region_area(p, res) if res.certified else None})
            progress(f"Algorithm 1 with {name}: {res.verdict}, {runs[-1]['seconds']:.1f} s")
    return {"first_sdp": rows, "algorithm1": runs}


COLUMNS = [("variant", "reductions"), ("variables", "vars"), ("largest_block", "largest block"),
           ("psd_scalars", "PSD scalars"), ("scalar_ratio", "x all-on"), ("psd_scalars_solved", "after facial"),
           ("rows", "rows"), ("build_s", "build s"),
           ("solve_s", "solve s"), ("solve_ratio", "solve x"), ("status", "status"), ("certified", "certified")]
RUN_COLUMNS = [("variant", "reductions"), ("verdict", "verdict"), ("iterations", "iterations"), ("sdps", "SDPs"),
               ("seconds", "seconds"), ("area", "certified area")]


def markdown(result: dict) -> str:
    """Both tables as Markdown."""
    text = markdown_table(result["first_sdp"], COLUMNS)
    if result["algorithm1"]:
        text += "\n\nAlgorithm 1 (MPC example settings):\n\n" + markdown_table(result["algorithm1"], RUN_COLUMNS)
    return text + "\n"
