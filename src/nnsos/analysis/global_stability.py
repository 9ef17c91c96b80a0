"""Global asymptotic stability: SDP ``eq:SDPFormulationGlobalAsymptoticStability`` (Theorem 2 of Korda 2022).

Find ``V(x) = nu(x)^T P nu(x)`` (``eq:OrigLyapunovParam`` with ``sigma^V_ineq = 0``; ``nu`` has no
constant monomial because it cancels in the decrease condition) such that the decrease condition
``eq:LyapunovDecreaseCond`` holds on ``K_L``::

    V(x) - V(x+) - ||x||^2 - sum_i sigma_i g_i - sum_{i<j} sigma_ij g_i g_j - sum_k p_k h_k  is SOS,

with ``x+`` substituted (``x+ - f(x, u) = 0`` eliminated), SOS multipliers without constant term (the
condition is tight at the equilibrium), products of the linear inequalities, and free multipliers on the
equalities, every degree planned against the identity's degree. By Lemma ``lemma:MinimumLemma`` with
``X = R^n`` any such ``V`` is a Lyapunov function and the loop is GAS.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from nnsos.analysis.multipliers import (accumulate, free_times, identity_degree, lyapunov_basis, pair_products,
                                        sos_times)
from nnsos.analysis.result import AnalysisResult, decide
from nnsos.sos.certificate import check_certificate
from nnsos.check.simulation import check_trajectories, sample_global
from nnsos.models.semialgebraic import LoopSets, require_unbounded
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram


@dataclass
class GlobalOptions:
    """Settings of the global analysis.

    Parameters
    ----------
    lyapunov_degree
        Even degree of ``V`` in ``x`` (4: quartic, as in the paper's mass-spring-damper example).
    products
        Which products ``g_i g_j`` get SOS multipliers: ``"none"``, ``"linear"`` or ``"all"``.
    samples, steps
        Simulation check: number of initial states and steps per trajectory.
    """

    lyapunov_degree: int = 4
    products: str = "linear"
    samples: int = 10_000
    steps: int = 10
    seed: int = 0


def build_global_program(sets: LoopSets, opts: GlobalOptions) -> tuple[SOSProgram, AffinePoly]:
    """The SOS program of the global analysis; returns the program and the affine polynomial ``V``."""
    prog = SOSProgram(sets.nz, list(sets.names))
    nu = lyapunov_basis(sets.nz, sets.n, opts.lyapunov_degree)
    v, _ = prog.sos_poly(nu, "P")
    zv = Polynomial.variables(sets.nz)
    v_next = v.compose(list(sets.xplus) + zv[sets.n:])
    xsq = sum((zv[i] * zv[i] for i in range(sets.n)), Polynomial.zero(sets.nz))
    lhs = v - v_next - xsq
    target = identity_degree(lhs)
    ineqs = list(sets.g) + [p for _, _, p in pair_products(sets.g, opts.products)]
    terms = [sos_times(prog, gi, target, name=f"sigma_g{i}") for i, gi in enumerate(ineqs)]
    terms += [free_times(prog, hk, target, min_degree=2, name=f"p_h{k}") for k, hk in enumerate(sets.h)]
    identity = lhs - accumulate(terms, prog)
    prog.add_sos(identity, monomials(sets.nz, target // 2, 1), "decrease")
    return prog, v


def verify_global(sets: LoopSets, opts: GlobalOptions | None = None, solver: str = "clarabel",
                  solver_options: dict | None = None) -> AnalysisResult:
    """Run the global analysis end to end: build, solve, check the certificate, simulate, decide."""
    require_unbounded(sets)
    opts = opts or GlobalOptions()
    t0 = time.perf_counter()
    prog, v = build_global_program(sets, opts)
    t1 = time.perf_counter()
    sol = prog.solve(solver, **(solver_options or {}))
    t2 = time.perf_counter()
    report = check_certificate(prog, sol.x) if sol.ok else None
    sim = None
    lyap = None
    if report is not None and report.sound:
        lyap, _ = sets.unshift(sol.value(v))
        x0 = sample_global(sets.n, opts.samples, seed=opts.seed)
        sim = check_trajectories(sets.loop, lambda x: lyap(x), x0, opts.steps)
    t3 = time.perf_counter()
    verdict, reason = decide(sol, report, sim.violations if sim else None, "GAS")
    checks = {"residual_max": report.residual_max if report else None,
              "gram_min_eig": report.gram_min_eig if report else None,
              "sound": bool(report.sound) if report else False,
              "simulation_violations": sim.violations if sim else None,
              "certificate": report.to_dict() if report else None,
              "simulation": sim.to_dict() if sim else None}
    timing = {"build_s": t1 - t0 + sol.timing.get("assemble_s", 0.0),
              "solve_s": sol.timing.get("solve_s", 0.0) + sol.timing.get("presolve_s", 0.0),
              "check_s": t3 - t2, "total_s": t3 - t0}
    extra = {}
    if lyap is not None:
        extra["lyapunov_gram"] = {"basis": lyapunov_basis(sets.nz, sets.n, opts.lyapunov_degree)[:, : sets.n].tolist(),
                                  "P": sol.gram(prog.blocks[0]).tolist(),
                                  "P_eigenvalues": np.linalg.eigvalsh(sol.gram(prog.blocks[0])).tolist()}
    return AnalysisResult(verdict, reason, "global", solver, sol.status.value, checks, timing, prog.sizes(),
                          lyapunov=lyap, lyapunov_vars=list(sets.loop.state_names), extra=extra,
                          certificates=[("decrease", prog, sol.x)] if sol.ok else [])
