"""Re-simulation and falsification of a claimed Lyapunov function, for ``nnsos check`` (:mod:`nnsos.check.recheck`).

The loop is rebuilt from the result's ``source`` (:func:`_rebuild`) and the claimed polynomials are turned
into functions of the state (:func:`_state_function`, through the forward pass when they use lifting
variables). :func:`resimulate` then draws fresh samples (:func:`_initial_states`: global multi-scale samples
and, with a box, uniform ones; for a local claim, samples of the claimed region ``{region <= level}`` inside
the problem's box), re-runs the trajectory check of :mod:`nnsos.check.simulation` and calls :func:`falsify`,
which searches for violations of ``V(x) - V(x+) - |x|^2 >= 0`` (and of invariance of the region for local
results) by dense sampling plus Nelder-Mead from the worst samples of the scale-free margin.

A claim that cannot be evaluated or sampled raises :class:`_Uncheckable`; :func:`~nnsos.check.recheck.recheck`
rejects it with that reason.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.optimize import minimize

from nnsos.errors import InputError, NNSOSError
from nnsos.poly.polynomial import Polynomial

REL_TOL = 1e-7  # relative tolerance of the decrease/invariance margins, as in the simulation check


class _Uncheckable(Exception):
    """The claim cannot be re-simulated (polynomials not in the problem's states, region without samples)."""


# ------------------------------------------------------------------------------------------- falsification
def _margins(loop, v: Callable, x: np.ndarray, inside: Callable | None, region: Callable | None,
             level: float) -> tuple[np.ndarray, np.ndarray]:
    """Decrease margin (min with the invariance margin for regions), two normalisations; ``+inf`` outside.

    The first is the simulation check's ``m / (1 + |V(x)|)`` (violation when below ``-REL_TOL``); the second,
    ``m / (|x|^2 + |V(x)|)``, is scale free, so minimising it does not collapse onto the origin.
    """
    xp = loop.step(x)
    vx = v(x)
    raw = vx - v(xp) - np.sum(x * x, axis=1)
    m1 = raw / (1.0 + np.abs(vx))
    m2 = raw / np.maximum(np.sum(x * x, axis=1) + np.abs(vx), 1e-300)
    if inside is not None:
        inv = (level - region(xp)) / (1.0 + abs(level))
        keep = inside(x)
        m1 = np.where(keep, np.minimum(m1, inv), np.inf)
        m2 = np.where(keep, np.minimum(m2, inv), np.inf)
    # not evaluable (overflow): no evidence either way
    return np.where(np.isnan(m1), np.inf, m1), np.where(np.isnan(m2), np.inf, m2)


def falsify(loop, v: Callable, points: np.ndarray, starts: int = 20, inside: Callable | None = None,
            region: Callable | None = None, level: float = 0.0) -> dict:
    """Search for violations of the decrease (and invariance) condition: samples, then Nelder-Mead.

    Parameters
    ----------
    loop, v
        The numeric closed loop (``loop.step``) and the claimed Lyapunov function of the state (batched).
    points, starts
        Dense samples of the claimed region; how many of the worst (by the scale-free margin) start a
        local minimisation.
    inside, region, level
        For local results: membership test and the region ``{region <= level}`` (must be invariant).

    Returns
    -------
    dict
        ``worst_margin`` (normalised by ``1 + |V(x)|``, as in the simulation check), ``worst_relative_margin``
        (scale free), ``worst_point``, ``violations`` (points with margin below ``-REL_TOL``), counts.
    """
    m1, m2 = _margins(loop, v, points, inside, region, level)
    radius = 2.0 * float(np.abs(points).max(initial=1.0))  # stay in the sampled domain

    def objective(z: np.ndarray) -> float:
        if not np.all(np.isfinite(z)) or np.abs(z).max() > radius:
            return 1e10
        try:
            val = float(_margins(loop, v, z[None, :], inside, region, level)[1][0])
        except (NNSOSError, FloatingPointError, np.linalg.LinAlgError):
            return 1e10
        return min(val, 1e10)

    n = points.shape[1]
    ends = [minimize(objective, points[i], method="Nelder-Mead", options={
        "maxiter": 200 * n, "maxfev": 300 * n, "xatol": 1e-12, "fatol": 1e-15}).x
        for i in np.argsort(m2)[:starts] if np.isfinite(m2[i])]
    pts = np.vstack([points, np.reshape(ends, (-1, n))])
    all1, all2 = _margins(loop, v, pts, inside, region, level)
    w = int(np.argmin(all1))
    return {"samples": int(points.shape[0]), "starts": len(ends), "worst_margin": float(all1[w]),
            "worst_point": pts[w].tolist(), "worst_relative_margin": float(all2.min()),
            "violations": int(np.sum(all1 < -REL_TOL))}


# ------------------------------------------------------------------------------------------- re-simulation
def _rebuild(source):
    """The problem a result was computed for, from ``{"example": name}`` or ``{"file": path}``."""
    if isinstance(source, dict) and isinstance(source.get("example"), str):
        from nnsos.examples import get_example

        return get_example(source["example"])
    if isinstance(source, dict) and isinstance(source.get("file"), str):
        from nnsos.io.problem_file import load_problem

        return load_problem(source["file"])
    raise InputError(f"result.json: source: expected {{'example': name}} or {{'file': path}}, got {source!r:.80}")


def _state_function(p: Polynomial, names: list, loop) -> Callable:
    """``x -> p(x)``, or ``x -> p(x, lambda(x))`` through the forward pass when ``p`` uses lifting variables."""
    if list(names) == list(loop.state_names):
        return p
    from nnsos.models.semialgebraic import build_loop_sets

    sets = build_loop_sets(loop)
    if list(names) != list(loop.state_names) + sets.lifting_names():
        raise _Uncheckable(f"polynomial variables {list(names)} are not the problem's states (and lifting variables)")
    return sets.evaluator(p, list(names))


def _initial_states(problem, region: Callable | None, level: float, samples: int, seed: int):
    """Simulation starts, falsification samples and membership test of the claim (global or region)."""
    from nnsos.check.simulation import sample_global, sample_region

    n = problem.loop.n
    if region is None:
        dense = sample_global(n, samples // 2, seed=seed + 1)
        if problem.box is not None:
            lo, hi = (np.asarray(b, dtype=float) for b in problem.box)
            rng = np.random.default_rng(seed + 2)
            dense = np.vstack([dense, rng.uniform(lo, hi, size=(samples - dense.shape[0], n))])
        return sample_global(n, samples, seed=seed), dense, None
    if problem.box is None:
        raise _Uncheckable("the problem has no box to sample the claimed region in")
    lo, hi = (np.asarray(b, dtype=float) for b in problem.box)
    inside = lambda x: region(x) <= level  # noqa: E731
    x0, dense = (sample_region(inside, lo, hi, samples, seed=s) for s in (seed, seed + 1))
    if x0.shape[0] == 0:
        raise _Uncheckable("no sample of the claimed region found in the problem's box")
    return x0, dense, inside


def resimulate(problem, v: Callable, region: Callable | None, level: float, steps: int, samples: int,
               seed: int, starts: int) -> tuple[dict, dict, list[str]]:
    """Re-simulate the rebuilt loop from fresh samples and search it for violations of the claim.

    Parameters
    ----------
    problem
        The rebuilt problem (:func:`_rebuild`): its ``loop`` and ``box``.
    v, region, level
        The claimed Lyapunov function of the state and, for local results, the region ``{region <= level}``
        (``region`` ``None`` for global results).
    steps
        Trajectory length of the re-simulation.
    samples, seed, starts
        As in :func:`~nnsos.check.recheck.recheck`.

    Returns
    -------
    tuple
        The simulation check's summary (with ``seed`` added), the :func:`falsify` summary, and the rejection
        reasons for the violations either found (an empty list when both are clean).

    Raises
    ------
    _Uncheckable
        When the claimed region cannot be sampled.
    """
    from nnsos.check.simulation import check_trajectories

    x0, dense, inside = _initial_states(problem, region, level, samples, seed)
    sim = check_trajectories(problem.loop, v, x0, steps, inside).to_dict()
    fal = falsify(problem.loop, v, dense, starts, inside, region, level)
    reasons = []
    if sim["violations"]:
        reasons.append(f"simulation found {sim['violations']} violations")
    if fal["violations"]:
        reasons.append(f"falsification found {fal['violations']} violations (worst margin {fal['worst_margin']:.3g} "
                       f"at {np.round(fal['worst_point'], 6).tolist()})")
    return {**sim, "seed": seed}, fal, reasons
