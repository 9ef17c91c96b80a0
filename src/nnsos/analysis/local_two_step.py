"""Local stability, the state-of-the-art two-step procedure (paper section ``sec:OrigLocalStability``).

1. **Local SDP** ``eq:SDPFormulationLocalAsymptoticStability``: ``V = sigma^V`` (SOS in ``x``, constant
   allowed) with the local decrease condition ``eq:LocalLyapunovDecreaseCond`` on ``K_L`` intersected with
   ``Q = {x : q(x) >= 0}``.
2. **Largest sublevel set** ``eq:SDPFormulationLargestSublevelSet`` of ``V`` inside ``Q`` through
   ``eq:SublevelSetCond``: ``sigma_q q - sigma_gamma (gamma - V) - sum sigma_i g_i - sum p h`` is SOS;
   variant ``"fixed"`` fixes ``sigma_gamma = 1`` and maximises ``gamma`` in one SDP, variant ``"bisection"``
   keeps ``sigma_gamma`` free and bisects on ``gamma``.
3. **Check** ``V(zeta(0)) < gamma``: only then is ``L_gamma(V)`` an invariant subset of ``Q`` with the
   origin in its interior, and Theorem ``thm:CustomLyapunovFunctionProof`` gives LAS.

Example ``exmp:CounterexampleLAS`` (``x+ = 2x``) shows why step 1 alone proves nothing; the diagnostic
method ``local-sdp-only`` stops after step 1 and always reports ``not_certified``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from nnsos.analysis.multipliers import accumulate, free_times, identity_degree, remainder_basis, sos_times
from nnsos.analysis.reductions import Reductions
from nnsos.analysis.result import AnalysisResult, decide
from nnsos.sos.certificate import CertificateReport, check_certificate
from nnsos.check.simulation import check_trajectories, sample_region
from nnsos.analysis.reduced import reduced_lyapunov
from nnsos.models.semialgebraic import LoopSets, SuccessorSets, require_unbounded, with_successor
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram
from nnsos.sos.solution import SOSSolution


@dataclass
class LocalOptions:
    """Settings of the two-step analysis.

    Parameters
    ----------
    q
        Polynomials in the state defining ``Q = {x : q_i(x) >= 0}``.
    lyapunov_degree
        Even degree of ``V`` (``nu`` includes the constant monomial, as in the unrestricted ``eq:OrigLyapunovParam``).
    multiplier_degree
        Degree budget of the identities (at least the degree of ``V(x) - V(x+)``).
    sublevel
        ``"fixed"`` or ``"bisection"`` (the two variants named in the paper).
    box
        ``(lo, hi)`` bounding box for sampling the certified region in the simulation check.
    """

    q: list[Polynomial] = field(default_factory=list)
    lyapunov_degree: int = 4
    multiplier_degree: int = 0
    sublevel: str = "fixed"
    box: tuple[np.ndarray, np.ndarray] | None = None
    samples: int = 10_000
    steps: int = 30
    bisection_steps: int = 30
    max_factors: int = 2
    seed: int = 0
    reductions: Reductions = field(default_factory=Reductions)


def _embed_state(p: Polynomial, nz: int) -> Polynomial:
    return p.embed(nz, list(range(p.nvars)))


def _ineq_terms(prog: SOSProgram, g: list[Polynomial], target: int, prefix: str) -> list[AffinePoly | None]:
    return [sos_times(prog, gi, target, no_constant=False, name=f"{prefix}{i}") for i, gi in enumerate(g)]


def _lyapunov(prog: SOSProgram, sets: LoopSets, opts: LocalOptions, succ: SuccessorSets | None
              ) -> tuple[AffinePoly, AffinePoly]:
    """``V`` and ``V(zeta+)`` in the program's space: unrestricted ``sigma^V(x)`` or the reduced form."""
    nv = prog.nvars
    xv = Polynomial.variables(nv)
    if succ is None:
        v, _ = prog.sos_poly(monomials(nv, opts.lyapunov_degree // 2, 0, range(sets.n)), "V")
        return v, v.compose(list(sets.xplus) + xv[sets.n:])
    v, _ = reduced_lyapunov(prog, succ.g, succ.h, sets.I0(), sets.n, sets.nz, opts.lyapunov_degree, opts.max_factors)
    return v, v.compose(list(succ.next_subs) + xv[sets.nz:])


def build_local_sdp(sets: LoopSets, opts: LocalOptions, reduced: bool = False) -> tuple[SOSProgram, AffinePoly]:
    """Step 1: local decrease SDP over ``Q`` (``eq:LocalLyapunovDecreaseCond``); returns the program and ``V``.

    With ``reduced`` the Lyapunov function follows ``eq:ReducedLyapunovParam`` and depends on the lifting
    variables, so the identity lives on ``xi = [x, dlambda, dlambda+]`` with ``g(zeta+)``, ``h(zeta+)``.
    """
    succ = with_successor(sets) if reduced else None
    names = succ.names if succ else list(sets.names)
    nv = len(names)
    prog = SOSProgram(nv, names)
    v, v_next = _lyapunov(prog, sets, opts, succ)
    xv = Polynomial.variables(nv)
    xsq = sum((xv[i] * xv[i] for i in range(sets.n)), Polynomial.zero(nv))
    lhs = v - v_next - xsq
    target = max(identity_degree(lhs), opts.multiplier_degree)
    g = (succ.g + succ.g_plus) if succ else list(sets.g)
    h = (succ.h + succ.h_plus) if succ else list(sets.h)
    qs = [q.embed(nv, list(range(q.nvars))) for q in opts.q]
    terms = [sos_times(prog, gi, target, name=f"sigma_g{i}") for i, gi in enumerate(g)]
    terms += [sos_times(prog, qi, target, name=f"sigma_q{i}") for i, qi in enumerate(qs)]
    terms += [free_times(prog, hk, target, min_degree=2, name=f"p_h{k}") for k, hk in enumerate(h)]
    identity = lhs - accumulate(terms, prog)
    prog.add_sos(identity, remainder_basis(identity, nv, target, 1, opts.reductions.newton), "decrease")
    return prog, v


def build_sublevel_sdp(sets: LoopSets, opts: LocalOptions, vpoly: Polynomial, gamma: float | None = None,
                       free_multiplier: bool = False) -> tuple[SOSProgram, AffinePoly | None]:
    """Step 2, ``eq:SublevelSetCond`` (one identity per ``q_i``, all sharing ``gamma``).

    ``gamma=None``: ``gamma`` is a decision variable to maximise with ``sigma_gamma = 1`` (variant "fixed").
    Otherwise ``gamma`` is a number and the program a feasibility problem, with ``sigma_gamma = 1`` or, with
    ``free_multiplier``, ``sigma_gamma`` SOS (variant "bisection").
    """
    state_only = vpoly.nterms == 0 or not np.any(vpoly.exps[:, sets.n:])
    # V(x) <= gamma => q(x) >= 0 is a statement about x alone when V depends on x alone: then the
    # network's constraints only add directions that must vanish, so leave them out
    nv = sets.n if state_only else sets.nz
    if state_only:
        vpoly = Polynomial(vpoly.exps[:, : sets.n].copy(), vpoly.coefs.copy(), check=False)
    g, h = ([], []) if state_only else (list(sets.g), list(sets.h))
    prog = SOSProgram(nv, list(sets.names[:nv]))
    gam = prog.scalar("gamma") if gamma is None else None
    # degree of the identity from V and q alone: a larger budget only adds multiplier terms whose top-degree
    # part (sigma_top * q_top) must be SOS on its own, which forces them to zero (singular Gram matrices)
    target = max(identity_degree(vpoly), max((q.degree for q in opts.q), default=0) + (max((q.degree for q in opts.q), default=0) % 2), 2)
    for i, q in enumerate(opts.q):
        qz = _embed_state(q, nv)
        sq = sos_times(prog, qz, target, no_constant=False, name=f"sigmaQ_q{i}")
        if gam is not None:
            slack = gam - vpoly
        elif free_multiplier:
            slack = sos_times(prog, Polynomial.constant(nv, gamma) - vpoly, target, no_constant=False,
                              name=f"sigma_gamma{i}")
        else:
            slack = AffinePoly.from_poly(gamma - vpoly, prog.ndec)
        terms = _ineq_terms(prog, g, target, f"sigmaQ_g{i}_")
        terms += [free_times(prog, hk, target, name=f"pQ_h{i}_{k}") for k, hk in enumerate(h)]
        identity = sq - slack - accumulate(terms, prog)
        prog.add_sos(identity, remainder_basis(identity, nv, target, 0, opts.reductions.newton), f"sublevel{i}")
    if gam is not None:
        prog.maximize(gam)
    return prog, gam


def _sublevel(sets: LoopSets, opts: LocalOptions, vpoly: Polynomial, solver: str, sopts: dict
              ) -> tuple[float | None, SOSSolution | None, CertificateReport | None, int]:
    """Largest certified ``gamma`` (``None`` if none), its solution and check, and the number of SDPs."""
    if opts.sublevel == "fixed":
        # the maximiser sits on the boundary (singular Gram matrices, nothing to prove with), so back off
        # from it and certify a feasibility problem at a slightly smaller gamma
        prog, gam = build_sublevel_sdp(sets, opts, vpoly)
        sol = prog.solve(solver, **sopts)
        count = 1
        if not sol.ok:
            return None, sol, None, count
        top = sol.scalar(gam)
        rep = None
        for backoff in (1e-4, 1e-3, 1e-2, 5e-2):
            gamma = top - backoff * max(abs(top), 1e-6)
            prog, _ = build_sublevel_sdp(sets, opts, vpoly, gamma=gamma)
            sol2 = prog.solve(solver, **sopts)
            count += 1
            rep = check_certificate(prog, sol2.x) if sol2.ok else None
            if rep is not None and rep.sound:
                return gamma, sol2, rep, count
        return None, sol, rep, count
    lo, hi = 0.0, max(1.0, float(np.abs(vpoly.coefs).sum()))
    best = (None, None, None)
    count = 0
    for _ in range(opts.bisection_steps):
        mid = 0.5 * (lo + hi)
        prog, _ = build_sublevel_sdp(sets, opts, vpoly, gamma=mid, free_multiplier=True)
        sol = prog.solve(solver, **sopts)
        count += 1
        rep = check_certificate(prog, sol.x) if sol.ok else None
        if rep is not None and rep.sound:
            lo, best = mid, (mid, sol, rep)
        else:
            hi = mid
    return best[0], best[1], best[2], count


def verify_local(sets: LoopSets, opts: LocalOptions, solver: str = "clarabel", solver_options: dict | None = None,
                 sdp_only: bool = False, reduced: bool = False) -> AnalysisResult:
    """Run the two-step analysis (or only step 1 with ``sdp_only``) and decide.

    ``reduced`` uses the explicit candidate Lyapunov functions of ``eq:ReducedLyapunovParam`` (method
    ``reduced``); the sublevel-set step and the ``V(zeta(0)) < gamma`` check are the same.
    """
    require_unbounded(sets)
    sopts = solver_options or {}
    method = "local-sdp-only" if sdp_only else ("reduced" if reduced else "local")
    t0 = time.perf_counter()
    prog, v = build_local_sdp(sets, opts, reduced)
    t1 = time.perf_counter()
    sol = prog.solve(solver, **sopts)
    t2 = time.perf_counter()
    rep = check_certificate(prog, sol.x) if sol.ok else None
    checks = {"residual_max": rep.residual_max if rep else None, "gram_min_eig": rep.gram_min_eig if rep else None,
              "sound": bool(rep and rep.sound), "simulation_violations": None,
              "certificate": rep.to_dict() if rep else None}
    timing = {"build_s": t1 - t0, "solve_s": t2 - t1}
    extra: dict = {}
    verdict, reason = decide(sol, rep, 0, "LAS")
    vpoly = _restrict(sol.value(v), sets.nz) if sol.ok else None
    gamma = None
    if sdp_only:
        if verdict == "LAS":
            verdict, reason = "not_certified", ("the local SDP is feasible (identity proven), but a feasible local SDP "
                                                "alone is no certificate: V may have a local maximum at the origin "
                                                "(paper Example 1); run --method local for the sublevel-set step")
    elif verdict == "LAS":
        gamma, sol2, rep2, n_sdp = _sublevel(sets, opts, vpoly, solver, sopts)
        certs = [("local_sdp", prog, sol.x)] + ([("sublevel", sol2.program, sol2.x)] if sol2 is not None and sol2.ok else [])
        v0 = float(vpoly(np.zeros(sets.nz)))
        extra["sublevel"] = {"variant": opts.sublevel, "gamma": gamma, "V_at_origin": v0, "sdps": n_sdp,
                             "solver_status": sol2.status.value if sol2 else None,
                             "certificate": rep2.to_dict() if rep2 else None}
        if gamma is None:
            verdict, reason = "not_certified", "no sublevel set of V inside Q could be certified"
        elif not v0 < gamma - 1e-9 * max(1.0, abs(gamma)):
            verdict, reason = "not_certified", (f"V(zeta(0)) = {v0:.6g} is not below gamma = {gamma:.6g}: the certified "
                                                "sublevel set does not contain the origin in its interior")
        else:
            verdict, reason, sim = _simulate(sets, opts, vpoly, gamma)
            checks["simulation_violations"] = sim.violations if sim else None
            checks["simulation"] = sim.to_dict() if sim else None
    t3 = time.perf_counter()
    timing.update({"check_s": t3 - t2, "total_s": t3 - t0})
    result = AnalysisResult(verdict, reason, method, solver, sol.status.value, checks, timing, prog.sizes(), extra=extra)
    if not sdp_only and sol.ok and "sublevel" in extra:
        result.certificates = certs
    if result.certified:
        result.lyapunov, result.lyapunov_vars = sets.unshift(vpoly)
        result.region, result.region_level, result.region_vars = result.lyapunov, gamma, result.lyapunov_vars
        if len(result.lyapunov_vars) > sets.n:
            result.lifting = sets.lifting_table()
    return result


def _restrict(p: Polynomial, nvars: int) -> Polynomial:
    """Drop trailing variables that do not occur."""
    if p.nterms and np.any(p.exps[:, nvars:]):
        raise ValueError("polynomial uses successor variables")
    return Polynomial(p.exps[:, :nvars].copy(), p.coefs.copy(), check=False) if p.nterms else Polynomial.zero(nvars)


def _simulate(sets: LoopSets, opts: LocalOptions, vpoly: Polynomial, gamma: float):
    vx = lambda x: vpoly(sets.lift(x))  # noqa: E731 - V(zeta(x)) through the forward pass
    if opts.box is None:
        return "not_certified", "no sampling box given for the simulation check (problem 'box')", None
    lo, hi = (np.asarray(b, dtype=float) for b in opts.box)
    inside = lambda x: vx(x) <= gamma  # noqa: E731
    x0 = sample_region(inside, lo, hi, opts.samples, seed=opts.seed)
    if x0.shape[0] == 0:
        return "not_certified", "no sample of the certified region found inside the box", None
    sim = check_trajectories(sets.loop, vx, x0, opts.steps, inside)
    verdict, reason = ("LAS", "certificates proven (decrease on Q, sublevel set inside Q, V(0) < gamma) and "
                              "simulation clean") if sim.violations == 0 else (
        "not_certified", f"simulation found {sim.violations} violations in the certified region")
    return verdict, reason, sim
