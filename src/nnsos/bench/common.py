"""Shared pieces of the benchmark suite: SDP size summaries, problem A at the start of Algorithm 1, tables."""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from nnsos.analysis.reductions import Reductions
from nnsos.analysis.initial import initial_sigma_q
from nnsos.analysis.sequential_sdp import SDPShape, build_problem_a
from nnsos.sos.certificate import check_certificate
from nnsos.errors import InputError
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.problem import Problem
from nnsos.sos.program import SOSProgram


def psd_scalars(blocks: list[int]) -> int:
    """Scalars of the PSD blocks (``s (s + 1) / 2`` each)."""
    return int(sum(s * (s + 1) // 2 for s in blocks))


def _build_first_problem_a(problem: Problem, reductions: Reductions) -> tuple[dict, SOSProgram]:
    """Build Algorithm 1's first SDP (problem A at ``alpha_0`` with the linearisation's ``sigma_q``): its size
    (``variables``, ``psd_blocks``, ``largest_block``, ``psd_scalars``, ``rows``, ``columns``, ``build_s``) and
    the program. Problem A keeps ``sigma_q`` fixed, so its size does not depend on the ``sigma_q`` basis."""
    seq = problem.settings.sequential
    t0 = time.perf_counter()
    sets = build_loop_sets(problem.loop, eliminate=reductions.eliminate)
    sq, why = initial_sigma_q(sets)
    if sq is None:
        raise InputError(f"{problem.name}: Algorithm 1 has no first problem A: {why}")
    sdp = build_problem_a(sets, seq.alpha0, sq, SDPShape(lyapunov_degree=seq.lyapunov_degree, reductions=reductions))
    data, _ = sdp.program.to_conic()
    size = {"variables": sets.nz, "psd_blocks": len(data.psd_sizes), "largest_block": max(data.psd_sizes, default=0),
            "psd_scalars": psd_scalars(data.psd_sizes), "rows": data.m, "columns": data.n,
            "build_s": time.perf_counter() - t0}
    return size, sdp.program


def first_problem_a(problem: Problem, reductions: Reductions = Reductions(), solver: str = "clarabel",
                    time_limit: float | None = None, solve_limit: int | None = None) -> dict:
    """Build Algorithm 1's first SDP, then solve and check it: the size and cost of one step of the method, and
    whether its certificate holds.

    ``psd_scalars`` counts the program as built, ``psd_scalars_solved`` what the solver got after facial
    reduction and presolve. A program with more than ``solve_limit`` PSD scalars is only built and counted
    (status ``"not solved (too large)"``)."""
    row, program = _build_first_problem_a(problem, reductions)
    if solve_limit is not None and row["psd_scalars"] > solve_limit:
        return {**row, "status": "not solved (too large)", "certified": None}
    t1 = time.perf_counter()
    sol = program.solve(solver, time_limit=time_limit, **reductions.solver_kwargs())
    t2 = time.perf_counter()
    rep = check_certificate(program, sol.x) if sol.ok else None
    t3 = time.perf_counter()
    facial = sol.presolve_info.get("facial_reduction") or {}
    row.update({"psd_scalars_solved": psd_scalars(sol.presolve_info.get("psd_blocks", [])),
                "facial_removed_monomials": facial.get("removed_monomials", 0), "status": sol.status.value,
                "certified": bool(rep is not None and rep.sound), "solve_s": t2 - t1, "check_s": t3 - t2})
    return row


def fit_exponent(sizes: list[float], times: list[float]) -> float | None:
    """Least-squares slope of ``log(time)`` against ``log(size)`` (``None`` with fewer than two points)."""
    pts = [(np.log(s), np.log(t)) for s, t in zip(sizes, times) if s > 0 and t and t > 0]
    if len(pts) < 2:
        return None
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def markdown_table(rows: list[dict], columns: list[tuple[str, str]]) -> str:
    """A Markdown table of ``rows`` with ``(key, header)`` columns; floats get 3 significant digits."""
    def fmt(v) -> str:
        if isinstance(v, float):
            return f"{v:.3g}"
        return "" if v is None else str(v)

    lines = ["| " + " | ".join(h for _, h in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(k)) for k, _ in columns) + " |" for r in rows]
    return "\n".join(lines)


def with_settings(problem: Problem, **sections: dict) -> Problem:
    """A copy of ``problem`` whose settings sections are updated (``sequential={"max_iter": 3}``, ...;
    :meth:`~nnsos.analysis.options.Settings.updated`)."""
    return replace(problem, settings=problem.settings.updated(**sections))
