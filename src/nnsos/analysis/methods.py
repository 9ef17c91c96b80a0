"""The analysis methods as typed units: a name, what a certificate of it proves, and its search.

Every method's search takes the loop sets and its options and returns a :class:`~nnsos.analysis.claim.Claim`;
the options schema of each method is :func:`nnsos.analysis.options.options_model`; one pipeline
(:func:`nnsos.check.pipeline.conclude`) checks and decides every claim.

================  =====  =============================================================================================
method            proves  claim
================  =====  =============================================================================================
global            GAS    ``V`` decreases on all of ``K_L`` (``eq:SDPFormulationGlobalAsymptoticStability``)
local             LAS    decrease on ``K_L`` over ``Q``, ``L_gamma(V)`` inside ``Q``, ``V(zeta(0)) < gamma``
                         (``eq:SDPFormulationLocalAsymptoticStability``, ``eq:SDPFormulationLargestSublevelSet``)
reduced           LAS    the same with ``V`` of ``eq:ReducedLyapunovParam`` (in the lifting variables)
local-sdp-only    --     the decrease SDP alone: a diagnostic, never a certificate (paper Example 1)
sequential        LAS    Algorithm 1: ``Q = {sigma_q <= alpha}`` invariant with ``V`` decreasing on it, inside the
                         box of the cuts it uses (``eq:OptimProblemFormulationInvariantLocalAsymptoticStability``)
iqc               LAS    baseline of Yin et al. 2021: ``{x^T P x <= 1}`` inside the cuts' box with ``V = x^T P x``
                         decreasing wherever the loop's quadratic constraints hold (:mod:`nnsos.analysis.iqc`)
================  =====  =============================================================================================
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any, Callable

from nnsos.analysis.claim import Claim
from nnsos.analysis.global_stability import search_global
from nnsos.analysis.iqc import search_iqc
from nnsos.analysis.local_two_step import search_local
from nnsos.analysis.progress import ProgressFn
from nnsos.analysis.sequential import search_sequential
from nnsos.models.semialgebraic import LoopSets

Search = Callable[[LoopSets, Any, str, dict, ProgressFn | None], Claim]


@dataclass(frozen=True)
class Method:
    """One analysis method.

    Attributes
    ----------
    name
        As on the command line.
    proves
        The verdict a checked claim of this method gives (``GAS``, ``LAS``; ``None``: never a certificate).
    needs_region
        The method needs the problem's region ``Q`` (``analysis.region``).
    bounded_cuts
        The method proves that its region lies in a box, so it may use constraints valid only there.
    search
        ``(sets, options, solver, solver_options, progress) -> Claim``.
    """

    name: str
    proves: str | None
    needs_region: bool
    bounded_cuts: bool
    search: Search


METHODS: dict[str, Method] = {
    "global": Method("global", "GAS", False, False, search_global),
    "local": Method("local", "LAS", True, True, search_local),
    "local-sdp-only": Method("local-sdp-only", None, True, True, partial(search_local, sdp_only=True)),
    "reduced": Method("reduced", "LAS", True, True, partial(search_local, reduced=True)),
    "sequential": Method("sequential", "LAS", False, True, search_sequential),
    "iqc": Method("iqc", "LAS", False, True, search_iqc),
}
"""Every method, by name (the order of ``--method``'s help)."""
