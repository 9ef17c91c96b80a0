"""The one verdict pipeline: every method's :class:`~nnsos.analysis.claim.Claim` is checked and decided here.

:func:`conclude` is the only place a verdict of stability is made. For every method alike it

1. takes the search's failure, if any, as the reason;
2. proves every identity of every program behind the claim (:func:`~nnsos.sos.certificate.check_certificate`:
   residual with its rounding bound covered by the PSD margin, multipliers proven PSD);
3. binds each certificate to the loop (:mod:`nnsos.check.binding`): its constraint polynomials and successor map
   are those of the loop rebuilt from scratch, every multiplied polynomial and substitution in the identities is
   one of them, and at least 10,000 true evaluations of the loop lie in the set the identities were proven on;
4. requires the theorem's further hypotheses (``conditions``) and no diagnostic;
5. simulates the real closed loop from many states (of the claimed region, for local claims) and counts
   violations of decrease, non-negativity and invariance (:mod:`nnsos.check.simulation`);

and only when all of that passes returns the claim's ``GAS`` or ``LAS``. Everything else is ``not_certified``
with the first failing reason. Timing (``build_s``, ``solve_s``, ``check_s``, ``total_s``) is reported the same
way for every method.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from nnsos.analysis.claim import Claim
from nnsos.analysis.result import AnalysisResult
from nnsos.check.binding import binding_failures, bind_to_loop
from nnsos.check.serialize import certificate_to_dict
from nnsos.check.simulation import SimulationReport, check_trajectories, sample_global, sample_region
from nnsos.models.semialgebraic import LoopSets
from nnsos.poly.polynomial import Polynomial


@dataclass(frozen=True)
class Simulation:
    """How the pipeline simulates a claim: initial states, steps per trajectory, seed, sampling box."""

    samples: int
    steps: int
    seed: int = 0
    box: tuple[np.ndarray, np.ndarray] | None = None


def _in_dz(p: Polynomial, sets: LoopSets) -> Polynomial:
    """``p`` as a polynomial in all ``nz`` variables of ``sets`` (state-only polynomials are embedded)."""
    return p if p.nvars == sets.nz else p.embed(sets.nz, list(range(p.nvars)))


def _of_state(p: Polynomial, sets: LoopSets) -> Callable[[np.ndarray], np.ndarray]:
    """``x -> p(zeta(x))`` for ``p`` in the coordinates of ``sets``: directly when ``p`` depends on the state
    alone (the state is not shifted), else through the networks' forward passes."""
    p = _in_dz(p, sets)
    if p.nterms == 0 or not np.any(p.exps[:, sets.n:]):
        return Polynomial(p.exps[:, : sets.n].copy(), p.coefs.copy(), check=False)
    return lambda x: p(sets.lift(x))


def simulate(claim: Claim, sim: Simulation) -> tuple[SimulationReport | None, str]:
    """Simulate the real loop from initial states of the claim's domain; the report, or ``None`` and why not."""
    sets = claim.sets
    if claim.lyapunov is None:
        return None, "the claim names no Lyapunov function"
    v_x = _of_state(claim.lyapunov, sets)
    if not claim.local:
        x0 = sample_global(sets.n, sim.samples, seed=sim.seed)
        return check_trajectories(sets.loop, v_x, x0, sim.steps), ""
    if claim.region is None or claim.region_level is None:
        return None, "a local claim without a region"
    if sim.box is None:
        return None, "no sampling box given for the simulation check (problem 'box')"
    region, level = _of_state(claim.region, sets), float(claim.region_level)
    inside = lambda x: region(x) <= level  # noqa: E731
    lo, hi = (np.asarray(b, dtype=float) for b in sim.box)
    x0 = sample_region(inside, lo, hi, sim.samples, seed=sim.seed)
    if x0.shape[0] == 0:
        return None, "no sample of the certified region found inside the box"
    return check_trajectories(sets.loop, v_x, x0, sim.steps, inside), ""


def _proofs_reason(claim: Claim) -> str:
    """Why the programs behind the claim do not prove its identities ('' when they do)."""
    if not claim.proofs:
        return "no SDP was solved"
    for proof in claim.proofs:
        sol = proof.solution
        if not sol.ok:
            msg = f": {sol.result.message}" if sol.result.message else ""
            return f"solver status {sol.status.value} ({proof.label}){msg}"
        report = proof.checked()
        if report is None or not report.sound:
            why = report.reason if report is not None else "certificate not checked"
            return f"certificate check failed ({proof.label}): {why}"
    return ""


def _bind(claim: Claim, certificates: dict, sim: Simulation) -> tuple[dict, str]:
    """Bind every certificate to the loop rebuilt from scratch and sample the true graph into its sets."""
    claimed = [p for p in (claim.lyapunov, claim.region) if p is not None]
    reports = {proof.label: bind_to_loop(certificates[proof.label], claim.sets.loop, claim.stated_region, claimed,
                                         proof.label, sim.samples, sim.seed, sim.box) for proof in claim.proofs}
    return reports, "; ".join(binding_failures(reports))


def _checks(claim: Claim, sim_report: SimulationReport | None, bound: dict | None) -> dict:
    """The ``checks`` entry of ``result.json``: the main proof's numbers, every proof's report, binding, simulation."""
    main = claim.proofs[0].report if claim.proofs else None
    sound = bool(claim.proofs) and all(p.report is not None and p.report.sound for p in claim.proofs)
    return {"residual_max": main.residual_max if main else None,
            "gram_min_eig": main.gram_min_eig if main else None,
            "sound": sound,
            "simulation_violations": sim_report.violations if sim_report else None,
            "certificate": main.to_dict() if main else None,
            "certificates": {p.label: p.report.to_dict() for p in claim.proofs if p.report is not None},
            "loop_binding": bound,
            "simulation": sim_report.to_dict() if sim_report else None}


def _solves(claim: Claim) -> list[dict]:
    """Per program behind the claim: the solver's status and iteration count, the seconds of assembly, presolve,
    solve and refinement, the size the solver saw and what facial reduction removed (``result.json`` ``solves``)."""
    out = []
    for p in claim.proofs:
        info = p.solution.presolve_info
        out.append({"certificate": p.label, "status": p.solution.status.value,
                    "iterations": int(p.solution.result.iterations),
                    "timing": {k: float(v) for k, v in p.solution.timing.items()},
                    "sizes": {k: info[k] for k in ("psd_blocks", "n_eq", "n_vars") if k in info},
                    "facial_reduction": info.get("facial_reduction")})
    return out


def conclude(claim: Claim, sim: Simulation, solver: str, started: float | None = None) -> AnalysisResult:
    """Check, bind, simulate and decide a claim (see the module docstring); the one source of GAS and LAS.

    Parameters
    ----------
    claim
        What the method's search produced.
    sim
        Simulation settings (from the method's options and the problem's box).
    solver
        Solver name, for the report.
    started
        ``time.perf_counter()`` when the run began (default: now), for ``total_s``.
    """
    t0 = time.perf_counter()
    started = t0 if started is None else started
    reason = claim.failure or _proofs_reason(claim)
    certificates: dict = {}
    bound = sim_report = None
    if not reason:
        certificates = {p.label: certificate_to_dict(p.program, p.solution.point, loop=p.sets) for p in claim.proofs}
        bound, reason = _bind(claim, certificates, sim)
    if not reason:
        reason = next((f"condition not met: {text}" for text, holds in claim.conditions if not holds), "")
    if not reason and claim.diagnostic:
        reason = claim.diagnostic
    if not reason:
        sim_report, reason = simulate(claim, sim)
        if sim_report is not None and sim_report.violations:
            reason = f"simulation found {sim_report.violations} violations of the certified conditions"
    verdict = claim.verdict if not reason else "not_certified"
    if not reason:
        held = "; ".join(text for text, _ in claim.conditions)
        reason = ("certificate proven (identity residual covered by PSD margin), bound to the loop"
                  + (f", {held}" if held else "") + ", simulation clean")
    if claim.summary:
        reason = f"{claim.summary}: {reason}"
    timing = dict(claim.timing)
    timing["check_s"] = timing.get("check_s", 0.0) + time.perf_counter() - t0
    timing["total_s"] = time.perf_counter() - started
    stated = {"proves": claim.verdict, "certificates": [p.label for p in claim.proofs],
              "lyapunov_block": list(claim.lyapunov_block) if claim.lyapunov_block else None,
              "region_level": claim.region_level,
              "conditions": [{"statement": text, "holds": bool(holds)} for text, holds in claim.conditions]}
    result = AnalysisResult(verdict, reason, claim.method, solver, claim.solver_status,
                            _checks(claim, sim_report, bound), timing, claim.sizes,
                            extra={"claim": stated, "solves": _solves(claim), **claim.extra}, proofs=list(claim.proofs))
    if result.certified and claim.lyapunov is not None:
        result.certificate = certificates
        result.lyapunov, result.lyapunov_vars = claim.sets.unshift(_in_dz(claim.lyapunov, claim.sets))
        if claim.region is not None:
            result.region, result.region_vars = claim.sets.unshift(_in_dz(claim.region, claim.sets))
            result.region_level = claim.region_level
        if max(len(result.lyapunov_vars), len(result.region_vars)) > claim.sets.n:
            result.lifting = claim.sets.lifting_table()
    return result
