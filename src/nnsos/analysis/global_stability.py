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

import numpy as np

from nnsos.analysis.multipliers import (accumulate, free_times_all, identity_degree, lyapunov_basis, pair_batch,
                                        sos_times_all)
from nnsos.analysis.options import GlobalOptions
from nnsos.analysis.claim import Claim, Proof, SearchClock
from nnsos.analysis.progress import Emitter, ProgressFn
from nnsos.models.semialgebraic import LoopSets, require_unbounded
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomial_count, monomials
from nnsos.poly.batch import PolyBatch
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram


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
    prog.reserve_block(monomial_count(sets.nz, target // 2, 1), "decrease")  # size guard, before the identity
    pairs, products = pair_batch(sets.g, sets.nz, opts.products)
    names = [f"sigma_g{i}" for i in range(len(sets.g))] + [f"sigma_g{i}g{j}" for i, j in pairs]
    factors = [(i,) for i in range(len(sets.g))] + pairs
    terms: list[AffinePoly | None] = list(sos_times_all(prog, PolyBatch.of(list(sets.g), sets.nz).concat(products),
                                                        target, names, factors=factors))
    terms += free_times_all(prog, sets.h, [target] * len(sets.h), [f"p_h{k}" for k in range(len(sets.h))],
                            min_degree=2)
    identity = lhs - accumulate(terms, prog)
    prog.add_sos(identity, monomials(sets.nz, target // 2, 1), "decrease")
    return prog, v


def search_global(sets: LoopSets, opts: GlobalOptions, solver: str = "clarabel",
                  solver_options: dict | None = None, progress: ProgressFn | None = None) -> Claim:
    """Build and solve the global SDP; the claim: ``V`` (block ``P``) decreases on all of ``K_L``, so GAS.

    Parameters
    ----------
    sets
        Loop sets without box-bounded cuts (global claims cannot use them).
    opts
        Global options.
    solver, solver_options
        Backend name and options.
    progress
        Receives the events of the build and the solve (:mod:`nnsos.analysis.progress`).
    """
    require_unbounded(sets)
    say = Emitter(progress, method="global")
    clock = SearchClock()
    say.building("decrease")
    prog, v = build_global_program(sets, opts)
    clock.built()
    say.solving("decrease", prog)
    sol = clock.solved(prog.solve(solver, **(solver_options or {})))
    claim = Claim("global", "GAS", sets, [Proof("decrease", sol, sets)], lyapunov_block=("decrease", "P"),
                  solver_status=sol.status.value, sizes=prog.sizes())
    if sol.ok:
        claim.lyapunov = sol.value(v)
        gram = sol.gram(prog.blocks[0])
        claim.extra["lyapunov_gram"] = {"basis": lyapunov_basis(sets.nz, sets.n, opts.lyapunov_degree)[:, : sets.n].tolist(),
                                        "P": gram.tolist(), "P_eigenvalues": np.linalg.eigvalsh(gram).tolist()}
    claim.timing = clock.timing()
    return claim
