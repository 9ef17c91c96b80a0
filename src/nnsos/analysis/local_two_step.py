"""Local stability, the state-of-the-art two-step procedure (paper section ``sec:OrigLocalStability``).

1. **Local SDP** ``eq:SDPFormulationLocalAsymptoticStability``: ``V = sigma^V`` (SOS in ``x``, constant
   allowed) with the local decrease condition ``eq:LocalLyapunovDecreaseCond`` on ``K_L`` intersected with
   ``Q = {x : q(x) >= 0}``.
2. **Largest sublevel set** ``eq:SDPFormulationLargestSublevelSet`` of ``V`` inside ``Q`` through
   ``eq:SublevelSetCond``: ``sigma_q q - sigma_gamma (gamma - V) - sum sigma_i g_i - sum p h`` is SOS;
   variant ``"fixed"`` fixes ``sigma_gamma = 1`` and maximises ``gamma`` in one SDP, variant ``"bisection"``
   keeps ``sigma_gamma`` free and bisects on ``gamma``.
   With a ``bounds_box`` (constraints valid only on a box of states, e.g. the smooth functions' local sectors),
   step 1 also proves ``Q`` inside that box (identities ``in_box_<state>``).
3. **Check** ``V(zeta(0)) < gamma``: only then is ``L_gamma(V)`` an invariant subset of ``Q`` with the
   origin in its interior, and Theorem ``thm:CustomLyapunovFunctionProof`` gives LAS.

Example ``exmp:CounterexampleLAS`` (``x+ = 2x``) shows why step 1 alone proves nothing; the diagnostic
method ``local-sdp-only`` stops after step 1 and always reports ``not_certified``.
"""
from __future__ import annotations

import numpy as np

from nnsos.analysis.multipliers import (accumulate, free_times_all, identity_degree, remainder_basis, sos_times,
                                        sos_times_all)
from nnsos.analysis.options import LocalOptions
from nnsos.analysis.progress import Emitter, ProgressFn
from nnsos.analysis.claim import Claim, Proof, SearchClock
from nnsos.analysis.reduced import reduced_lyapunov
from nnsos.sos.certificate import CertificateReport, check_certificate
from nnsos.models.semialgebraic import LoopSets, SuccessorSets, with_successor
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram
from nnsos.sos.solution import SOSSolution


def _embed_state(p: Polynomial, nz: int) -> Polynomial:
    return p.embed(nz, list(range(p.nvars)))


def _ineq_terms(prog: SOSProgram, g: list[Polynomial], target: int, prefix: str) -> list[AffinePoly | None]:
    return list(sos_times_all(prog, g, target, [f"{prefix}{i}" for i in range(len(g))], no_constant=False))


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
    terms: list[AffinePoly | None] = list(sos_times_all(prog, g, target, [f"sigma_g{i}" for i in range(len(g))]))
    terms += [sos_times(prog, qi, target, name=f"sigma_q{i}") for i, qi in enumerate(qs)]
    terms += free_times_all(prog, h, [target] * len(h), [f"p_h{k}" for k in range(len(h))], min_degree=2)
    identity = lhs - accumulate(terms, prog)
    prog.add_sos(identity, remainder_basis(identity, nv, target, 1, opts.reductions.newton), "decrease")
    if sets.valid_box is not None:
        _q_in_box(prog, sets, qs)
    return prog, v


def _q_in_box(prog: SOSProgram, sets: LoopSets, qs: list[Polynomial]) -> None:
    """``Q`` inside the cuts' box: ``(x_k - lo_k)(hi_k - x_k) - sum_i s_ki q_i`` SOS in ``x`` for every state, so
    that the constraints valid only on the box (``bounds_box``) hold wherever the decrease identity is used."""
    assert sets.valid_box is not None
    lo, hi = sets.valid_box
    xv = Polynomial.variables(prog.nvars)
    for k in range(sets.n):
        face = (xv[k] - float(lo[k])) * (float(hi[k]) - xv[k])
        target = identity_degree(face, *qs)
        terms = [sos_times(prog, q, target, range(sets.n), no_constant=False, name=f"s_{k}_q{i}")
                 for i, q in enumerate(qs)]
        identity = face - accumulate(terms, prog)
        prog.add_sos(identity, monomials(prog.nvars, target // 2, 0, range(sets.n)), f"in_box_{sets.names[k]}")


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
    level = prog.scalar("gamma") if gamma is None else gamma  # the decision variable gamma, or the given number
    # degree of the identity from V and q alone: a larger budget only adds multiplier terms whose top-degree
    # part (sigma_top * q_top) must be SOS on its own, which forces them to zero (singular Gram matrices)
    target = max(identity_degree(vpoly), max((q.degree for q in opts.q), default=0) + (max((q.degree for q in opts.q), default=0) % 2), 2)
    for i, q in enumerate(opts.q):
        qz = _embed_state(q, nv)
        sq = sos_times(prog, qz, target, no_constant=False, name=f"sigmaQ_q{i}")
        assert sq is not None  # target >= deg q: at least the constant multiplier fits
        if isinstance(level, AffinePoly):
            slack = level - vpoly
        elif free_multiplier:
            times = sos_times(prog, Polynomial.constant(nv, level) - vpoly, target, no_constant=False,
                              name=f"sigma_gamma{i}")
            assert times is not None  # target >= deg V: at least the constant multiplier fits
            slack = times
        else:
            slack = AffinePoly.from_poly(level - vpoly, prog.ndec)
        terms = _ineq_terms(prog, g, target, f"sigmaQ_g{i}_")
        terms += free_times_all(prog, h, [target] * len(h), [f"pQ_h{i}_{k}" for k in range(len(h))])
        identity = sq - slack - accumulate(terms, prog)
        prog.add_sos(identity, remainder_basis(identity, nv, target, 0, opts.reductions.newton), f"sublevel{i}")
    if isinstance(level, AffinePoly):
        prog.maximize(level)
        return prog, level
    return prog, None


def _sublevel(sets: LoopSets, opts: LocalOptions, vpoly: Polynomial, solver: str, sopts: dict, clock: SearchClock,
              say: Emitter) -> tuple[float | None, SOSSolution | None, CertificateReport | None, int]:
    """Largest certified ``gamma`` (``None`` if none), its solution and check, and the number of SDPs."""
    count = 0

    def attempt(gamma: float, free_multiplier: bool) -> tuple[SOSSolution, CertificateReport | None]:
        nonlocal count
        say.trying(f"sublevel set gamma {gamma:.5g}", gamma=gamma)
        prog, _ = build_sublevel_sdp(sets, opts, vpoly, gamma=gamma, free_multiplier=free_multiplier)
        clock.built()
        sol = clock.solved(prog.solve(solver, **sopts))
        count += 1
        rep = check_certificate(prog, sol.x) if sol.ok else None
        clock.checked()
        return sol, rep

    if opts.sublevel == "fixed":
        # the maximiser sits on the boundary (singular Gram matrices, nothing to prove with), so back off
        # from it and certify a feasibility problem at a slightly smaller gamma
        say.building("largest sublevel")
        prog, gam = build_sublevel_sdp(sets, opts, vpoly)
        assert gam is not None  # gamma=None makes gamma the program's decision variable
        clock.built()
        say.solving("largest sublevel", prog)
        top_sol = clock.solved(prog.solve(solver, **sopts))
        count += 1
        if not top_sol.ok:
            return None, top_sol, None, count
        top = top_sol.scalar(gam)
        rep = None
        for backoff in (1e-4, 1e-3, 1e-2, 5e-2):
            gamma = top - backoff * max(abs(top), 1e-6)
            sol, rep = attempt(gamma, False)
            if rep is not None and rep.sound:
                return gamma, sol, rep, count
        return None, top_sol, rep, count
    lo, hi = 0.0, max(1.0, float(np.abs(vpoly.coefs).sum()))
    best: tuple[float | None, SOSSolution | None, CertificateReport | None] = (None, None, None)
    for _ in range(opts.bisection_steps):
        mid = 0.5 * (lo + hi)
        sol, rep = attempt(mid, True)
        if rep is not None and rep.sound:
            lo, best = mid, (mid, sol, rep)
        else:
            hi = mid
    return best[0], best[1], best[2], count


def search_local(sets: LoopSets, opts: LocalOptions, solver: str = "clarabel", solver_options: dict | None = None,
                 progress: ProgressFn | None = None, *, sdp_only: bool = False, reduced: bool = False) -> Claim:
    """The two-step search (or only step 1 with ``sdp_only``); the claim: ``L_gamma(V)`` is a region of attraction.

    Theorem ``thm:CustomLyapunovFunctionProof`` needs three things, each a part of the claim: ``V`` decreases on
    ``K_L`` over ``Q`` (proof ``local_sdp``, block ``V``), ``L_gamma(V)`` lies in ``Q`` (proof ``sublevel``) and
    ``V(zeta(0)) < gamma`` (a condition). ``reduced`` uses the explicit candidates of ``eq:ReducedLyapunovParam``
    (method ``reduced``). ``local-sdp-only`` claims step 1 alone, which by paper Example 1 proves nothing: its
    claim carries that diagnostic and is never certified.
    """
    sopts = solver_options or {}
    method = "local-sdp-only" if sdp_only else ("reduced" if reduced else "local")
    say = Emitter(progress, method=method)
    clock = SearchClock()
    say.building("local decrease")
    prog, v = build_local_sdp(sets, opts, reduced)
    clock.built()
    say.solving("local decrease", prog)
    sol = clock.solved(prog.solve(solver, **sopts))
    step1 = Proof("local_sdp", sol, with_successor(sets) if reduced else sets)
    claim = Claim(method, "LAS", sets, [step1], lyapunov_block=("local_sdp", "V"), stated_region=list(opts.q),
                  solver_status=sol.status.value, sizes=prog.sizes())
    report = step1.checked()
    clock.checked()
    if report is None or not report.sound:
        claim.timing = clock.timing()
        return claim  # the pipeline reports the solver status or the failed check
    vpoly = _restrict(sol.value(v), sets.nz)
    claim.lyapunov = vpoly
    if sdp_only:
        claim.diagnostic = ("the local SDP is feasible (identity proven), but a feasible local SDP alone is no "
                            "certificate: V may have a local maximum at the origin (paper Example 1); run --method "
                            "local for the sublevel-set step")
        claim.timing = clock.timing()
        return claim
    say("step", f"{method}: decrease proven; largest sublevel set of V inside Q ({opts.sublevel})",
        sublevel=opts.sublevel)
    gamma, sol2, rep2, n_sdp = _sublevel(sets, opts, vpoly, solver, sopts, clock, say)
    v0 = float(vpoly(np.zeros(sets.nz)))
    claim.extra["sublevel"] = {"variant": opts.sublevel, "gamma": gamma, "V_at_origin": v0, "sdps": n_sdp,
                               "solver_status": sol2.status.value if sol2 else None,
                               "certificate": rep2.to_dict() if rep2 else None}
    claim.timing = clock.timing()
    if gamma is None or sol2 is None:
        claim.failure = "no sublevel set of V inside Q could be certified"
        return claim
    # a sublevel program in the state alone (V depends on x only) uses no loop data at all
    claim.proofs.append(Proof("sublevel", sol2, sets if sol2.program.nvars == sets.nz else None, rep2))
    claim.region, claim.region_level = vpoly, gamma
    claim.conditions.append((f"V(zeta(0)) = {v0:.6g} < gamma = {gamma:.6g} (the origin is inside the certified "
                             "sublevel set)", v0 < gamma - 1e-9 * max(1.0, abs(gamma))))
    return claim


def _restrict(p: Polynomial, nvars: int) -> Polynomial:
    """Drop trailing variables that do not occur."""
    if p.nterms and np.any(p.exps[:, nvars:]):
        raise ValueError("polynomial uses successor variables")
    return Polynomial(p.exps[:, :nvars].copy(), p.coefs.copy(), check=False) if p.nterms else Polynomial.zero(nvars)
