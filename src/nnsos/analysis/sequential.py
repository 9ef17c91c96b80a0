"""Algorithm 1 (``alg:AlternatingLocalStability``): sequential local stability analysis.

Initialise from the linearisation: ``P - A_lin^T P A_lin = I`` (or a given ``initial_P``, see
:mod:`nnsos.analysis.initial`), ``sigma_q = x^T P x``, small ``alpha_0``. Then
alternate the line searches of problem A (``sigma_q`` fixed, grow ``alpha``) and problem B (A's
``q``-multipliers fixed, ``sigma_q`` free, grow ``alpha``) until the relative change of ``alpha^B`` falls below
``rel_tol``, problem A finds no level above the last ``alpha^B`` (B is then skipped: it would repeat the last B
with a stronger containment constraint), or ``max_iter`` iterations. A step counts as feasible only when the
solver returned a point **and** the independent certificate check proved every identity of it, so each recorded
region is certified on its own (Theorem ``thm:ValidityOptimProblemInvariantLocalAsymptoticStability``), and by
construction the regions never shrink (checked on samples as well).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import cached_property, partial
from typing import Callable

import numpy as np

from nnsos.analysis.initial import initial_sigma_q
from nnsos.analysis.line_search import Evaluator, bisection
from nnsos.analysis.reductions import Reductions
from nnsos.analysis.result import AnalysisResult, decide
from nnsos.analysis.sequential_sdp import FAMILIES, SequentialSDP, box_moments, build_sequential_sdp
from nnsos.sos.certificate import CertificateReport, check_certificate, proven_point
from nnsos.check.simulation import check_trajectories, sample_region
from nnsos.models.semialgebraic import LoopSets
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.solution import SOSSolution


@dataclass
class SequentialOptions:
    """Settings of Algorithm 1 (paper defaults: ``alpha_0 = 0.1``, ``Delta alpha_LS = 1``, 0.1 %, 15 iterations).

    ``ls_tol`` is the relative width at which a line search stops (``None``: ``rel_tol``). ``pairs_keep`` (with
    the ``g_pairs`` family) keeps, in each line search, only that many products ``g_i g_j``: those whose
    multipliers carried the largest trace in the step the search starts from (a sub-family of multipliers, so
    every certificate stays valid; the first search of problem A keeps all of them). ``initial_P`` replaces the
    paper's initial ``P`` (``P - A_lin^T P A_lin = I``) by any ``P`` meeting the Algorithm's ENSURE clause
    ``P - A_lin^T P A_lin > 0``, to start from a better-shaped ellipse.
    """

    alpha0: float = 0.1
    delta_alpha: float = 1.0
    rel_tol: float = 1e-3
    max_iter: int = 15
    time_budget_s: float | None = None
    lyapunov_degree: int = 2
    sigma_q: str = "quadratic"
    eq_degree: int = 0
    workers: int = 2
    grow: bool = False
    families: tuple[str, ...] = FAMILIES
    pairs_keep: int | None = None
    ls_tol: float | None = None
    initial_P: np.ndarray | None = None
    box: tuple[np.ndarray, np.ndarray] | None = None
    reductions: Reductions = field(default_factory=Reductions)
    samples: int = 10_000
    steps: int = 30
    seed: int = 0


@dataclass
class Step:
    """One certified SDP of the sequence."""

    problem: str
    alpha: float
    sdp: SequentialSDP
    solution: SOSSolution
    report: CertificateReport

    def value(self, expr) -> Polynomial:
        """A handle's value: fixed polynomials pass through, affine ones are evaluated at the proven point
        (non-negative scalars clipped, multiplier Gram blocks lifted: what the check proved, so the multipliers
        problem B fixes are provably non-negative)."""
        return expr if isinstance(expr, Polynomial) else expr.value(self.point)

    @cached_property
    def point(self) -> np.ndarray:
        """The decision vector the check proved (:func:`~nnsos.sos.certificate.proven_point`)."""
        return proven_point(self.sdp.program, self.solution.x)

    def sigma_q(self) -> Polynomial:
        """``sigma_q`` of this step as a polynomial."""
        return self.value(self.sdp.sigma_q)

    def active_pairs(self, keep: int | None) -> frozenset[tuple[int, int]] | None:
        """The ``keep`` products ``g_i g_j`` whose multipliers have the largest Gram trace here (``None``: all)."""
        if keep is None or not self.sdp.pair_blocks:
            return None
        blocks = self.sdp.program.blocks
        score = {ij: max(float(np.trace(blocks[k].gram(self.point))) for k in ids)
                 for ij, ids in self.sdp.pair_blocks.items()}
        return frozenset(sorted(score, key=score.__getitem__, reverse=True)[:keep])


@dataclass
class Trace:
    """History for reports and plots."""

    iterations: list[dict] = field(default_factory=list)
    sdps: int = 0
    statuses: dict = field(default_factory=dict)


ProgressFn = Callable[[str], None]


def _attempt(sets: LoopSets, opts: SequentialOptions, kind: str, solver: str, sopts: dict, kw: dict,
             alpha: float) -> tuple[Step | None, str]:
    """Build and solve one SDP; a :class:`Step` only if the certificate check proves it (runs in workers)."""
    sdp = build_sequential_sdp(sets, alpha, opts.lyapunov_degree, sigma_q_kind=opts.sigma_q, eq_degree=opts.eq_degree,
                               families=frozenset(opts.families), reductions=opts.reductions, **kw)
    sol = sdp.program.solve(solver, **sopts)
    key = sol.status.value
    rep = check_certificate(sdp.program, sol.x) if sol.ok else None
    if rep is not None and not rep.sound:
        key += "/unsound"
    return (Step(kind, alpha, sdp, sol, rep) if rep is not None and rep.sound else None), key


class _Runner:
    """Feasibility oracle of problem A or B for the line search, counting SDPs and statuses."""

    def __init__(self, sets: LoopSets, opts: SequentialOptions, solver: str, sopts: dict, trace: Trace,
                 pool: Evaluator, progress: ProgressFn) -> None:
        self.sets, self.opts, self.solver, self.sopts = sets, opts, solver, sopts
        self.trace, self.pool, self.progress = trace, pool, progress
        budget = opts.time_budget_s
        self.deadline = None if budget is None else time.perf_counter() + budget

    def expired(self) -> bool:
        """The time budget is spent (never, without one)."""
        return self.deadline is not None and time.perf_counter() > self.deadline

    def many(self, kind: str, kw: dict, alphas: list[float]) -> list[Step | None]:
        out = self.pool.map(partial(_attempt, self.sets, self.opts, kind, self.solver, self.sopts, kw), alphas)
        for _, key in out:
            self.trace.sdps += 1
            self.trace.statuses[key] = self.trace.statuses.get(key, 0) + 1
        return [step for step, _ in out]

    def one(self, kind: str, kw: dict, alpha: float) -> Step | None:
        return self.many(kind, kw, [alpha])[0]

    def grow(self, kw: dict, step: Step) -> Step:
        """Re-solve B at its level choosing the ``sigma_q`` of least integral over the box (the set grows).

        The minimiser sits on the boundary of the feasible set (singular Gram matrices prove nothing), so B is
        solved again with the integral bounded 5 % of the gain above the minimum, an interior point.
        """
        box = (np.asarray(self.opts.box[0], dtype=float), np.asarray(self.opts.box[1], dtype=float))
        lo, hi = box
        n = self.sets.n
        current = step.sigma_q()
        j_now = float(box_moments(current.exps, lo, hi, n) @ current.coefs)
        sdp = build_sequential_sdp(self.sets, step.alpha, self.opts.lyapunov_degree, sigma_q_kind=self.opts.sigma_q,
                                   eq_degree=self.opts.eq_degree, grow=(box, None), families=frozenset(self.opts.families),
                                   reductions=self.opts.reductions, **kw)
        sol = sdp.program.solve(self.solver, **self.sopts)
        self.trace.sdps += 1
        if not sol.ok:
            return step
        j_min = sol.scalar(sdp.sigma_q.functional(sdp.sigma_q.exps, box_moments(sdp.sigma_q.exps, lo, hi, n)))
        if not j_min < j_now:
            return step
        better, key = _attempt(self.sets, replace(self.opts, grow=False), "B", self.solver, self.sopts,
                               {**kw, "grow": (box, j_min + 0.05 * (j_now - j_min))}, step.alpha)
        self.trace.statuses["grow:" + key] = self.trace.statuses.get("grow:" + key, 0) + 1
        self.trace.sdps += 1
        return better or step

    def search(self, kind: str, kw: dict, lo: float, best: Step | None, label: str,
               known: dict[float, Step | None] | None = None) -> Step | None:
        report = lambda a, ok: self.progress(f"{label}: alpha {a:.5g} {'feasible' if ok else 'infeasible'}")  # noqa: E731
        tol = self.opts.rel_tol if self.opts.ls_tol is None else self.opts.ls_tol
        return bisection(partial(self.many, kind, kw), lo, self.opts.delta_alpha, tol, best,
                         self.pool.workers, report, self.expired, known)


def algorithm1(sets: LoopSets, opts: SequentialOptions, solver: str = "clarabel", sopts: dict | None = None,
               progress: ProgressFn = lambda s: None) -> tuple[Step | None, Trace, str]:
    """Run Algorithm 1; returns the last certified step (or ``None``), the trace and a message."""
    trace = Trace()
    sq, msg = initial_sigma_q(sets, opts.initial_P)
    if sq is None:
        return None, trace, msg
    with Evaluator(opts.workers) as pool:
        run = _Runner(sets, opts, solver, sopts or {}, trace, pool, progress)
        return _iterate(run, sq, opts, trace, progress)


def _iterate(run: _Runner, sq: Polynomial, opts: SequentialOptions, trace: Trace, progress: ProgressFn
             ) -> tuple[Step | None, Trace, str]:
    t0 = time.perf_counter()
    kw_a = {"sigma_q": sq, "pairs": None}
    alpha = opts.alpha0
    # the ENSURE check at alpha_0 runs beside the first point of iteration 1's line search, alpha_0 + Delta
    first, top = run.many("A", kw_a, [alpha, alpha + opts.delta_alpha])
    known = {alpha + opts.delta_alpha: top}
    for _ in range(7):  # back off alpha_0 until problem A is feasible (the Algorithm's ENSURE clause)
        if first is not None or top is not None:
            break
        alpha *= 0.25
        first, known = run.one("A", kw_a, alpha), {}
    best = first or top
    if best is None:
        return None, trace, f"problem A infeasible for sigma_q = x^T P x down to alpha = {alpha:.3g}"
    alpha_b = alpha

    def record(it: int, step_a: Step, step_b: Step | None, note: str) -> None:
        rec = {"iteration": it, "alpha_A": step_a.alpha, "alpha_B": step_b.alpha if step_b else None,
               "sigma_q_A": step_a.sigma_q(), "sigma_q_B": step_b.sigma_q() if step_b else None,
               "sdps_so_far": trace.sdps, "elapsed_s": time.perf_counter() - t0,
               "sdp_sizes": (step_b or step_a).sdp.program.sizes()}
        trace.iterations.append(rec | ({"note": note} if note else {}))
        progress(f"iter {it}: alpha_A {step_a.alpha:.5g}, alpha_B {step_b.alpha if step_b else note}, "
                 f"{trace.sdps} SDPs, {rec['elapsed_s']:.1f}s")

    for it in range(1, opts.max_iter + 1):
        if it > 1:
            kw_a, known = {"sigma_q": best.sigma_q(), "pairs": best.active_pairs(opts.pairs_keep)}, {}
        step_a = run.search("A", kw_a, alpha_b, best, f"iter {it} A", known)
        out_of_time = run.expired()
        if step_a is best and best.problem == "B" and not out_of_time:
            # no level above alpha^B_{k-1}: B would fix the multipliers B_{k-1} already fixed (those of A_{k-1}),
            # i.e. solve B_{k-1} again with the stronger containment Q^B_{k-1} in Q instead of Q^A_{k-1}: converged
            record(it, step_a, None, "B skipped (A found no larger level)")
            break
        kw_b = {"fixed": (step_a.value(step_a.sdp.m_V), step_a.value(step_a.sdp.m_Q),
                          [step_a.value(c) for c in step_a.sdp.m_box]),
                "previous": (step_a.sigma_q(), step_a.alpha), "pairs": step_a.active_pairs(opts.pairs_keep)}
        step_b = None if out_of_time else run.search("B", kw_b, step_a.alpha, None, f"iter {it} B")
        out_of_time = run.expired()
        if step_b is None and not out_of_time:  # B at exactly alpha^A is feasible in exact arithmetic (sigma_q = sigma_q^A)
            step_b = run.one("B", kw_b, step_a.alpha)
        if step_b is not None and opts.grow and opts.box is not None:
            step_b = run.grow(kw_b, step_b)
        record(it, step_a, step_b, "" if step_b else "failed")
        new = step_b or step_a
        change = (new.alpha - alpha_b) / max(alpha_b, 1e-12)
        best, alpha_b = new, new.alpha
        if out_of_time:
            return best, trace, (f"{len(trace.iterations)} iterations, {trace.sdps} SDPs; stopped by the time budget "
                                 f"({opts.time_budget_s:g} s) before convergence")
        if step_b is None or change < opts.rel_tol:
            break
    return best, trace, f"{len(trace.iterations)} iterations, {trace.sdps} SDPs"


def regions_nested(sets: LoopSets, trace: Trace, box: tuple[np.ndarray, np.ndarray], count: int = 20_000,
                   seed: int = 0) -> int:
    """Number of sample points in an earlier region that a later region misses (0: non-decreasing)."""
    rng = np.random.default_rng(seed)
    lo, hi = (np.asarray(b, dtype=float) for b in box)
    pts = np.hstack([rng.uniform(lo, hi, size=(count, sets.n)), np.zeros((count, sets.nz - sets.n))])
    regions = []
    for rec in trace.iterations:
        regions.append((rec["sigma_q_A"], rec["alpha_A"]))
        if rec["sigma_q_B"] is not None:
            regions.append((rec["sigma_q_B"], rec["alpha_B"]))
    bad = 0
    for (s1, a1), (s2, a2) in zip(regions, regions[1:]):
        in1 = s1(pts) <= a1 * (1 - 1e-9)
        bad += int(np.sum(in1 & (s2(pts) > a2)))
    return bad


def verify_sequential(sets: LoopSets, opts: SequentialOptions, solver: str = "clarabel", sopts: dict | None = None,
                      progress: ProgressFn = lambda s: None) -> AnalysisResult:
    """Algorithm 1 end to end: the last certified region ``{x : sigma_q(x) <= alpha}``, checked and simulated."""
    t0 = time.perf_counter()
    best, trace, msg = algorithm1(sets, opts, solver, sopts, progress)
    t1 = time.perf_counter()
    extra = {"sequential": {"message": msg, "sdps": trace.sdps, "statuses": trace.statuses,
                            "iterations": [{k: (v if not isinstance(v, Polynomial) else None) for k, v in rec.items()
                                            if not k.startswith("sigma_q")} for rec in trace.iterations]}}
    if sets.valid_box is not None:
        extra["sequential"]["bounds_box"] = {"lo": sets.valid_box[0].tolist(), "hi": sets.valid_box[1].tolist(),
                                             "cuts": sum(":cut" in t for t in sets.g_tags)}
    if best is None:
        return AnalysisResult("not_certified", msg, "sequential", solver, "none", {"sound": False,
                              "residual_max": None, "gram_min_eig": None, "simulation_violations": None},
                              {"build_s": 0.0, "solve_s": t1 - t0, "check_s": 0.0, "total_s": t1 - t0}, {}, extra=extra)
    sq, alpha = best.sigma_q(), best.alpha
    vpoly = best.value(best.sdp.V)
    sim, reason = None, ""
    if opts.box is None:
        reason = "no sampling box given for the simulation check (problem 'box')"
    else:
        lo, hi = (np.asarray(b, dtype=float) for b in opts.box)
        sq_x, _ = sets.unshift(sq)
        v_x, _ = sets.unshift(vpoly)
        inside = lambda x: sq_x(x) <= alpha  # noqa: E731
        x0 = sample_region(inside, lo, hi, opts.samples, seed=opts.seed)
        sim = check_trajectories(sets.loop, v_x, x0, opts.steps, inside) if x0.shape[0] else None
        if sim is None:
            reason = "no sample of the certified region found inside the box"
        extra["sequential"]["regions_shrunk_points"] = regions_nested(sets, trace, (lo, hi))
    t2 = time.perf_counter()
    verdict, why = decide(best.solution, best.report, sim.violations if sim else None, "LAS", reason)
    checks = {"residual_max": best.report.residual_max, "gram_min_eig": best.report.gram_min_eig,
              "sound": best.report.sound, "simulation_violations": sim.violations if sim else None,
              "certificate": best.report.to_dict(), "simulation": sim.to_dict() if sim else None}
    result = AnalysisResult(verdict, why if verdict != "LAS" else f"Algorithm 1 ({msg}): " + why, "sequential", solver,
                            best.solution.status.value, checks,
                            {"build_s": 0.0, "solve_s": t1 - t0, "check_s": t2 - t1, "total_s": t2 - t0},
                            best.sdp.program.sizes(), extra=extra,
                            certificates=[("sequential", best.sdp.program, best.solution.x)])
    if result.certified:
        result.lyapunov, result.lyapunov_vars = sets.unshift(vpoly)
        result.region, result.region_vars = sets.unshift(sq)
        result.region_level = alpha
        extra["sequential"]["regions"] = [
            {"iteration": rec["iteration"], "alpha_A": rec["alpha_A"], "alpha_B": rec["alpha_B"],
             "sigma_q_A": sets.unshift(rec["sigma_q_A"])[0].to_dict(list(sets.loop.state_names)),
             "sigma_q_B": sets.unshift(rec["sigma_q_B"])[0].to_dict(list(sets.loop.state_names))
             if rec["sigma_q_B"] is not None else None} for rec in trace.iterations]
    return result
