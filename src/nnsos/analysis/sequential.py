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

from nnsos.analysis.initial import initial_sigma_q, iqc_start
from nnsos.errors import InputError
from nnsos.analysis.line_search import Evaluator, bisection
from nnsos.analysis.options import SequentialOptions
from nnsos.analysis.claim import Claim, Proof, SearchClock
from nnsos.analysis.progress import Emitter, ProgressFn
from nnsos.analysis.sequential_sdp import FixedMultipliers, GrowObjective, Previous, SDPShape, SequentialSDP, box_moments
from nnsos.analysis.sequential_specs import ProblemA, ProblemB, Spec, prepared
from nnsos.sos.certificate import CertificateReport, check_certificate, proven_point
from nnsos.models.activations import Activation
from nnsos.models.semialgebraic import LoopSets
from nnsos.poly.affine import AffinePoly
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.solution import SOSSolution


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

    def frozen(self, expr: AffinePoly) -> AffinePoly:
        """A multiplier fixed at the proven point with its structure kept (Gram matrices as fixed leaves), so
        that problem B's checks prove it non-negative again instead of trusting its value."""
        blocks = self.sdp.program.blocks
        return expr.freeze(self.point, lambda k: blocks[k].gram(self.point), {b.id: b.name for b in blocks})

    @cached_property
    def point(self) -> np.ndarray:
        """The decision vector the check proved (:func:`~nnsos.sos.certificate.proven_point`)."""
        x = self.solution.x
        if x is None:  # attempt() makes a Step only from a solution whose certificate was proven at x
            raise ValueError(f"problem {self.problem} at alpha {self.alpha:.5g}: a certified step needs its solution x")
        return proven_point(self.sdp.program, x)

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


RESOLUTION = 1.0
"""Adaptive line search: the halving stops once its interval is below this fraction of the gain found, i.e. (at 1)
at the first feasible level of ``lo + w, lo + w/2, lo + w/4, ...``: a backtracking search. Measured on the
scaling networks and the public benchmarks, moderate steps that let problem B reshape ``sigma_q`` often certify
more area than levels pushed to the limit of each ``sigma_q``, with far fewer SDPs."""
FLOOR = 4.0
"""Adaptive line search: the step never falls below ``FLOOR`` times the tolerance (relative to the level), so
that a search after one that found no gain still probes a step its tolerance can resolve."""

Attempt = tuple[Step | None, str, dict]
"""What :func:`attempt` returns: the certified step (or ``None``), the status key and the seconds spent."""


@dataclass
class Trace:
    """History for reports and plots."""

    iterations: list[dict] = field(default_factory=list)
    sdps: int = 0
    statuses: dict = field(default_factory=dict)
    timing: dict = field(default_factory=lambda: {"build_s": 0.0, "solve_s": 0.0, "check_s": 0.0})
    """Seconds summed over every SDP of the run, wherever it ran (worker processes included)."""

    def count(self, key: str, timing: dict) -> None:
        """One more SDP, with its status key and its seconds."""
        self.sdps += 1
        self.statuses[key] = self.statuses.get(key, 0) + 1
        for name, seconds in timing.items():
            self.timing[name] += seconds


def attempt(sets: LoopSets, opts: SequentialOptions, solver: str, sopts: dict, spec: ProblemA | ProblemB,
             alpha: float) -> Attempt:
    """Build and solve one SDP (runs in workers): a :class:`Step` only if the certificate check proves it, the
    status key for the statistics and the seconds spent building, solving and checking."""
    clock = SearchClock()
    sdp = spec.build(sets, alpha, SDPShape.from_options(opts))
    clock.built()
    sol = clock.solved(sdp.program.solve(solver, **sopts))
    key = sol.status.value
    rep = check_certificate(sdp.program, sol.x) if sol.ok else None
    clock.checked()
    if rep is not None and not rep.sound:
        key += "/unsound"
    return (Step(spec.kind, alpha, sdp, sol, rep) if rep is not None and rep.sound else None), key, clock.timing()


class Runner:
    """Feasibility oracle of problem A or B for the line search, counting SDPs and statuses and reporting each
    level it tries (events ``try`` and ``alpha`` of iteration :attr:`iteration`)."""

    def __init__(self, sets: LoopSets, opts: SequentialOptions, solver: str, sopts: dict, trace: Trace,
                 pool: Evaluator[Attempt], progress: ProgressFn | None) -> None:
        self.sets, self.opts, self.solver, self.sopts = sets, opts, solver, sopts
        self.trace, self.pool, self.say = trace, pool, Emitter(progress, method="sequential")
        self.iteration = 1
        self.widths: dict[str, float] = {}
        """The first step of each problem's next adaptive line search: the last step it accepted."""
        budget = opts.time_budget_s
        self.deadline = None if budget is None else time.perf_counter() + budget
        self._oracle: tuple[ProblemA | ProblemB, Callable[[float], Attempt]] | None = None

    def expired(self) -> bool:
        """The time budget is spent (never, without one)."""
        return self.deadline is not None and time.perf_counter() > self.deadline

    def event(self, stage: str, kind: str, text: str, **fields) -> None:
        """Report a level of problem ``kind`` of the current iteration, with the SDPs solved so far."""
        self.say(stage, f"iter {self.iteration} {kind}: {text}", iteration=self.iteration, step=kind,
                 sdps=self.trace.sdps, **fields)

    def prepare(self, spec: Spec) -> Spec:
        """``spec`` with its level-free part built here once (:func:`~nnsos.analysis.sequential_specs.prepared`;
        its seconds count as build time), so that the levels of its line search, wherever they run, build only
        what depends on the level."""
        t0 = time.perf_counter()
        out = prepared(spec, self.sets, SDPShape.from_options(self.opts))
        self.trace.timing["build_s"] += time.perf_counter() - t0
        return out

    def oracle(self, spec: ProblemA | ProblemB) -> Callable[[float], Attempt]:
        """:func:`attempt` on ``spec`` as one function shared with the workers: the problem's data (its level-free
        part the largest) reach each worker once per problem, not with every level; the previous problem's file
        is deleted (Algorithm 1 never returns to a problem once it has moved to the next)."""
        if self._oracle is None or self._oracle[0] is not spec:
            if self._oracle is not None:
                self.pool.release(self._oracle[1])
            self._oracle = (spec, self.pool.share(partial(attempt, self.sets, self.opts, self.solver, self.sopts,
                                                          spec)))
        return self._oracle[1]

    def many(self, spec: ProblemA | ProblemB, alphas: list[float]) -> list[Step | None]:
        self.event("try", spec.kind, f"solving alpha {', '.join(f'{a:.5g}' for a in alphas)}", alphas=list(alphas))
        out = self.pool.map(self.oracle(spec), alphas)
        for _, key, timing in out:
            self.trace.count(key, timing)
        return [step for step, _, _ in out]

    def one(self, spec: ProblemA | ProblemB, alpha: float) -> Step | None:
        return self.many(spec, [alpha])[0]

    def grow(self, spec: ProblemB, step: Step, box: tuple[np.ndarray, np.ndarray]) -> Step:
        """Re-solve B at its level choosing the ``sigma_q`` of least integral over ``box`` (the set grows).

        The minimiser sits on the boundary of the feasible set (singular Gram matrices prove nothing), so B is
        solved again with the integral bounded 5 % of the gain above the minimum, an interior point.
        """
        box = (np.asarray(box[0], dtype=float), np.asarray(box[1], dtype=float))
        lo, hi = box
        n = self.sets.n
        current = step.sigma_q()
        j_now = float(box_moments(current.exps, lo, hi, n) @ current.coefs)
        self.event("try", "B", f"least-integral sigma_q at alpha {step.alpha:.5g}", alphas=[step.alpha])
        clock = SearchClock()
        sdp = replace(spec, grow=GrowObjective(box)).build(self.sets, step.alpha, SDPShape.from_options(self.opts))
        clock.built()
        sol = clock.solved(sdp.program.solve(self.solver, **self.sopts))
        self.trace.count("grow-objective:" + sol.status.value, clock.timing())
        if not sol.ok:
            return step
        sq = sdp.sigma_q
        if not isinstance(sq, AffinePoly):
            raise TypeError(f"problem B's sigma_q must be a decision polynomial, got {type(sq).__name__}")
        j_min = sol.scalar(sq.functional(sq.exps, box_moments(sq.exps, lo, hi, n)))
        if not j_min < j_now:
            return step
        better, key, timing = attempt(self.sets, self.opts, self.solver, self.sopts,
                                       replace(spec, grow=GrowObjective(box, j_min + 0.05 * (j_now - j_min))), step.alpha)
        self.trace.count("grow:" + key, timing)
        return better or step

    def search(self, spec: ProblemA | ProblemB, lo: float, best: Step | None,
               known: dict[float, Step | None] | None = None) -> Step | None:
        """The line search of ``spec`` from the feasible level ``lo`` (result ``best``)."""
        def report(alpha: float, ok: bool) -> None:
            self.event("alpha", spec.kind, f"alpha {alpha:.5g} {'feasible' if ok else 'infeasible'}", alpha=alpha,
                       feasible=ok)

        tol = self.opts.rel_tol if self.opts.ls_tol is None else self.opts.ls_tol
        adaptive = self.opts.line_search == "adaptive"
        width = self.widths.get(spec.kind, self.opts.delta_alpha) if adaptive else self.opts.delta_alpha
        found = bisection(partial(self.many, spec), lo, width, tol, best, self.pool.workers, report, self.expired,
                          known, resolution=RESOLUTION if adaptive else None)
        if adaptive:
            gain = (found.alpha - lo) if found is not None else 0.0
            self.widths[spec.kind] = max(min(gain, width), FLOOR * tol * lo)
        return found


def algorithm1(sets: LoopSets, opts: SequentialOptions, solver: str = "clarabel", sopts: dict | None = None,
               progress: ProgressFn | None = None) -> tuple[Step | None, Trace, str]:
    """Run Algorithm 1; returns the last certified step (or ``None``), the trace and a message."""
    trace = Trace()
    if opts.start == "iqc":
        p, msg = iqc_start(sets, solver, sopts, progress, opts.iqc_pairs)
        if p is None:
            return None, trace, msg
        try:
            sq, msg = initial_sigma_q(sets, p, solver)
        except InputError as exc:  # the found P, not the user's: a reason, not an input error
            return None, trace, f"start 'iqc': the ellipse's P is no start ({exc})"
    else:
        sq, msg = initial_sigma_q(sets, opts.initial_P, solver)
    if sq is None:
        return None, trace, msg
    Emitter(progress, method="sequential")("step", f"sequential: first sigma_q = x^T P x: {msg}", start=opts.start)
    with Evaluator[Attempt](opts.workers) as pool:
        run = Runner(sets, opts, solver, sopts or {}, trace, pool, progress)
        return iterate(run, sq, opts, trace, progress)


def iterate(run: Runner, sq: Polynomial, opts: SequentialOptions, trace: Trace, progress: ProgressFn | None
            ) -> tuple[Step | None, Trace, str]:
    """Algorithm 1's iterations from the initial ``sigma_q`` on a feasibility oracle ``run`` (problems A and B
    alternating, each by a line search on ``alpha``); the last certified step, the trace and a message.
    ``progress`` receives an ``iteration`` event per iteration."""
    say = Emitter(progress, method="sequential")
    t0 = time.perf_counter()
    spec_a = run.prepare(ProblemA(sq))
    alpha = opts.alpha0
    # the ENSURE check at alpha_0 runs beside the first point of iteration 1's line search, alpha_0 + Delta
    first, top = run.many(spec_a, [alpha, alpha + opts.delta_alpha])
    known = {alpha + opts.delta_alpha: top}
    for _ in range(7):  # back off alpha_0 until problem A is feasible (the Algorithm's ENSURE clause)
        if first is not None or top is not None:
            break
        alpha *= 0.25
        first, known = run.one(spec_a, alpha), {}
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
        say("iteration", f"iter {it}: alpha_A {step_a.alpha:.5g}, alpha_B "
            f"{f'{step_b.alpha:.5g}' if step_b else note}, {trace.sdps} SDPs, {rec['elapsed_s']:.1f}s",
            iteration=it, alpha_A=step_a.alpha, alpha_B=rec["alpha_B"], best_alpha=(step_b or step_a).alpha,
            sdps=trace.sdps, elapsed_s=rec["elapsed_s"], note=note or None)

    for it in range(1, opts.max_iter + 1):
        run.iteration = it
        if it > 1:
            spec_a, known = run.prepare(ProblemA(best.sigma_q(), best.active_pairs(opts.pairs_keep))), {}
        # the line search starts from the certified level alpha_b: it returns best when nothing above is feasible
        step_a = run.search(spec_a, alpha_b, best, known) or best
        out_of_time = run.expired()
        if step_a is best and best.problem == "B" and not out_of_time:
            # no level above alpha^B_{k-1}: B would fix the multipliers B_{k-1} already fixed (those of A_{k-1}),
            # i.e. solve B_{k-1} again with the stronger containment Q^B_{k-1} in Q instead of Q^A_{k-1}: converged
            record(it, step_a, None, "B skipped (A found no larger level)")
            break
        fixed = FixedMultipliers(step_a.frozen(step_a.sdp.m_V), step_a.frozen(step_a.sdp.m_Q),
                                 tuple(step_a.value(c) for c in step_a.sdp.m_box))
        spec_b = ProblemB(fixed, Previous(step_a.sigma_q(), step_a.alpha), step_a.active_pairs(opts.pairs_keep))
        spec_b = spec_b if out_of_time else run.prepare(spec_b)
        step_b = None if out_of_time else run.search(spec_b, step_a.alpha, None)
        out_of_time = run.expired()
        if step_b is None and not out_of_time:  # B at exactly alpha^A is feasible in exact arithmetic (sigma_q = sigma_q^A)
            step_b = run.one(spec_b, step_a.alpha)
        if step_b is not None and opts.grow and opts.box is not None:
            step_b = run.grow(spec_b, step_b, opts.box)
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


def _box_hint(sets: LoopSets) -> str:
    """What to try when Algorithm 1 failed without cuts although the loop has neurons whose box cuts exist."""
    if sets.valid_box is not None:
        return ""
    names = sorted({a.name for a in sets.loop.activations if type(a).cuts is not Activation.cuts})
    return (f"; without analysis.sequential.bounds_box the {', '.join(names)} neurons have only their global "
            "enclosures: set bounds_box (e.g. to analysis.box) to use their enclosures over that box") if names else ""


def search_sequential(sets: LoopSets, opts: SequentialOptions, solver: str = "clarabel", sopts: dict | None = None,
                      progress: ProgressFn | None = None) -> Claim:
    """Algorithm 1; the claim: the last certified ``Q = {x : sigma_q(x) <= alpha}`` is an invariant region of
    attraction (proof ``sequential``: decrease on ``Q``, invariance of ``Q`` and, with box cuts, ``Q`` inside
    their box; ``V`` is block ``V``)."""
    best, trace, msg = algorithm1(sets, opts, solver, sopts, progress)
    extra = {"sequential": {"message": msg, "sdps": trace.sdps, "statuses": trace.statuses,
                            "iterations": [{k: (v if not isinstance(v, Polynomial) else None) for k, v in rec.items()
                                            if not k.startswith("sigma_q")} for rec in trace.iterations]}}
    if sets.valid_box is not None:
        extra["sequential"]["bounds_box"] = {"lo": sets.valid_box[0].tolist(), "hi": sets.valid_box[1].tolist(),
                                             "cuts": sum(":cut" in t for t in sets.g_tags)}
    claim = Claim("sequential", "LAS", sets, extra=extra, lyapunov_block=("sequential", "V"))
    claim.timing = dict(trace.timing)
    if best is None:
        claim.failure = msg + _box_hint(sets)
        return claim
    # the certificate is written at the point the check proved (multiplier blocks lifted, as the region and V
    # handed on are), so that its sigma_q is the claimed region's; the pipeline checks it again there
    claim.proofs.append(Proof("sequential", replace(best.solution, x=best.point), sets))
    claim.solver_status, claim.sizes = best.solution.status.value, best.sdp.program.sizes()
    claim.lyapunov, claim.region, claim.region_level = best.value(best.sdp.V), best.sigma_q(), best.alpha
    if opts.box is not None:
        extra["sequential"]["regions_shrunk_points"] = regions_nested(sets, trace, opts.box)
    extra["sequential"]["regions"] = [
        {"iteration": rec["iteration"], "alpha_A": rec["alpha_A"], "alpha_B": rec["alpha_B"],
         "sigma_q_A": sets.unshift(rec["sigma_q_A"])[0].to_dict(list(sets.loop.state_names)),
         "sigma_q_B": sets.unshift(rec["sigma_q_B"])[0].to_dict(list(sets.loop.state_names))
         if rec["sigma_q_B"] is not None else None} for rec in trace.iterations]
    claim.summary = f"Algorithm 1 ({msg})"
    return claim
