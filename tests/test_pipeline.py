"""The one verdict pipeline: every method's claim is checked, bound, simulated and decided in one place."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nnsos.analysis.claim import Claim
from nnsos.analysis.methods import METHODS as UNITS
from nnsos.check.pipeline import Simulation, conclude
from nnsos.examples import get_example
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.problem import METHODS, run_method

CERTIFIED = [("msd", "global", "GAS"), ("sat1d", "local", "LAS"), ("sat_lqr", "reduced", "LAS"),
             ("sat1d", "sequential", "LAS")]


def _claim(example: str, method: str) -> tuple[Claim, Simulation]:
    """The claim a method's search makes on an example, and the simulation settings of its run."""
    problem = get_example(example)
    opts = problem.settings.for_method(method, problem.region, problem.box)
    if method == "sequential":
        opts = opts.model_copy(update={"workers": 1})
    sets = build_loop_sets(problem.loop)
    claim = UNITS[method].search(sets, opts, "clarabel", {}, None)
    return claim, Simulation(opts.samples, opts.steps, opts.seed, problem.box)


def test_every_method_is_a_registered_unit():
    assert METHODS == tuple(UNITS) == ("global", "local", "local-sdp-only", "reduced", "sequential", "iqc")
    assert {u.proves for u in UNITS.values()} == {"GAS", "LAS", None}


@pytest.mark.parametrize("example,method,verdict", CERTIFIED)
def test_every_method_reports_its_time_and_binding(example, method, verdict):
    problem = get_example(example)
    if method == "sequential":
        problem = dataclasses.replace(problem, settings=problem.settings.model_copy(update={
            "sequential": problem.settings.sequential.model_copy(update={"workers": 1})}))
    res = run_method(problem, method)
    assert res.verdict == verdict, res.reason
    t = res.timing
    assert t["build_s"] > 0 and t["solve_s"] > 0 and t["check_s"] > 0
    assert t["total_s"] >= 0.99 * (t["build_s"] + t["solve_s"] + t["check_s"])
    binding = res.checks["loop_binding"]
    assert binding and all(b["binding"]["ok"] and b["graph"]["ok"] for b in binding.values())
    stated = [label for label, cert in res.certificate.items() if cert["loop"] is not None]
    assert stated and all(binding[label]["graph"]["n_samples"] >= 10_000 for label in stated)
    assert set(res.certificate) == {p.label for p in res.proofs}


def test_failure_condition_and_diagnostic_are_never_certified():
    claim, sim = _claim("sat1d", "local")
    assert conclude(claim, sim, "clarabel").verdict == "LAS"
    failed = dataclasses.replace(claim, failure="the search found nothing")
    assert conclude(failed, sim, "clarabel").reason == "the search found nothing"
    unmet = dataclasses.replace(claim, conditions=[("V(0) < gamma", False)])
    res = conclude(unmet, sim, "clarabel")
    assert res.verdict == "not_certified" and "condition not met: V(0) < gamma" in res.reason
    diag = dataclasses.replace(claim, diagnostic="a diagnostic method")
    assert conclude(diag, sim, "clarabel").reason == "a diagnostic method"


def test_a_proof_at_another_point_is_not_certified():
    claim, sim = _claim("msd", "global")
    proof = claim.proofs[0]
    wrong = dataclasses.replace(proof.solution, x=np.zeros_like(proof.solution.x))
    res = conclude(dataclasses.replace(claim, proofs=[dataclasses.replace(proof, solution=wrong, report=None)]), sim,
                   "clarabel")
    assert res.verdict == "not_certified" and res.reason.startswith("certificate check failed (decrease)")


def test_a_claim_on_another_loop_is_not_certified():
    """The global claim of msd, with its loop data swapped for a loop whose damping is flipped."""
    claim, sim = _claim("msd", "global")
    other = get_example("msd").loop
    other.F = [f * -1.0 if i == 1 else f for i, f in enumerate(other.F)]
    moved = dataclasses.replace(claim, sets=dataclasses.replace(claim.sets, loop=other))
    res = conclude(moved, sim, "clarabel")
    assert res.verdict == "not_certified"
    assert "decrease:" in res.reason
