"""Re-simulation and falsification of a claimed Lyapunov function, for ``nnsos check`` (:mod:`nnsos.check.recheck`).

The loop is rebuilt from the result's ``source`` by the caller (:func:`nnsos.sources.rebuild` for
``nnsos check``) and the claimed polynomials are turned into functions of the state (:func:`state_function`,
through the forward pass when they use lifting variables). :func:`resimulate` then draws fresh samples (:func:`initial_states`: global multi-scale samples
and, with a box, uniform ones; for a local claim, samples of the claimed region ``{region <= level}`` inside
the problem's box), re-runs the trajectory check of :mod:`nnsos.check.simulation` and calls :func:`falsify`,
which searches for violations of ``V(x) - V(x+) - |x|^2 >= 0`` (and of invariance of the region for local
results) by dense sampling plus Nelder-Mead from the worst samples of the scale-free margin.

A claim that cannot be evaluated or sampled raises :class:`Uncheckable`; :func:`~nnsos.check.recheck.recheck`
rejects it with that reason.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Callable, Protocol

import numpy as np
from scipy.optimize import minimize

from nnsos.errors import NNSOSError
from nnsos.poly.polynomial import Polynomial

if TYPE_CHECKING:
    from nnsos.analysis.options import Settings
    from nnsos.models.loop import NeuralLoop

REL_TOL = 1e-7  # relative tolerance of the decrease/invariance margins, as in the simulation check


class RebuiltProblem(Protocol):
    """What ``nnsos check`` reads of the rebuilt problem (:class:`nnsos.problem.Problem` satisfies it).

    A protocol, so that :mod:`nnsos.check` needs no import of the problem layer above it.
    """

    @property
    def loop(self) -> NeuralLoop: ...

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray] | None: ...

    @property
    def region(self) -> list[Polynomial]: ...

    @property
    def settings(self) -> Settings: ...


class Uncheckable(Exception):
    """The claim cannot be re-simulated (polynomials not in the problem's states, region without samples).

    Not an input error: :func:`~nnsos.check.recheck.recheck` rejects the claim with this reason.
    """


# ------------------------------------------------------------------------------------------- falsification
def margins(loop, v: Callable, x: np.ndarray, inside: Callable | None, region: Callable | None,
             level: float) -> tuple[np.ndarray, np.ndarray]:
    """Decrease margin (min with the invariance margin for regions), two normalisations; ``+inf`` outside.

    Parameters
    ----------
    loop, v
        The numeric closed loop and the claimed Lyapunov function of the state (batched).
    x
        States, shape ``(N, n)``.
    inside, region, level
        For local claims: membership test and the region ``{region <= level}``; ``None`` for global ones.

    Returns
    -------
    tuple of ndarray
        The two normalised margins per state. The first is the simulation check's ``m / (1 + |V(x)|)`` (violation when below ``-REL_TOL``); the second,
    ``m / (|x|^2 + |V(x)|)``, is scale free, so minimising it does not collapse onto the origin.
    """
    xp = loop.step(x)
    vx = v(x)
    raw = vx - v(xp) - np.sum(x * x, axis=1)
    m1 = raw / (1.0 + np.abs(vx))
    m2 = raw / np.maximum(np.sum(x * x, axis=1) + np.abs(vx), 1e-300)
    if inside is not None:
        if region is None:
            raise ValueError("margins: a local claim's membership test needs its region (both or neither)")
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
    m1, m2 = margins(loop, v, points, inside, region, level)
    radius = 2.0 * float(np.abs(points).max(initial=1.0))  # stay in the sampled domain

    def objective(z: np.ndarray) -> float:
        if not np.all(np.isfinite(z)) or np.abs(z).max() > radius:
            return 1e10
        try:
            val = float(margins(loop, v, z[None, :], inside, region, level)[1][0])
        except (NNSOSError, FloatingPointError, np.linalg.LinAlgError):
            return 1e10
        return min(val, 1e10)

    n = points.shape[1]
    ends = [minimize(objective, points[i], method="Nelder-Mead", options={
        "maxiter": 200 * n, "maxfev": 300 * n, "xatol": 1e-12, "fatol": 1e-15}).x
        for i in np.argsort(m2)[:starts] if np.isfinite(m2[i])]
    pts = np.vstack([points, np.reshape(ends, (-1, n))])
    all1, all2 = margins(loop, v, pts, inside, region, level)
    w = int(np.argmin(all1))
    return {"samples": int(points.shape[0]), "starts": len(ends), "worst_margin": float(all1[w]),
            "worst_point": pts[w].tolist(), "worst_relative_margin": float(all2.min()),
            "violations": int(np.sum(all1 < -REL_TOL))}


# ------------------------------------------------------------------------------------------- re-simulation
def state_function(p: Polynomial, names: list, loop) -> Callable:
    """``x -> p(x)``, or ``x -> p(x, lambda(x))`` through the forward pass when ``p`` uses lifting variables.

    Parameters
    ----------
    p, names
        A claimed polynomial and its variable names (the loop's states, or states and lifting variables).
    loop
        The rebuilt closed loop.

    Raises
    ------
    Uncheckable
        The names are neither.
    """
    if list(names) == list(loop.state_names):
        return p
    from nnsos.models.semialgebraic import build_loop_sets

    sets = build_loop_sets(loop)
    if list(names) != list(loop.state_names) + sets.lifting_names():
        raise Uncheckable(f"polynomial variables {list(names)} are not the problem's states (and lifting variables)")
    return sets.evaluator(p, list(names))


def initial_states(problem: RebuiltProblem, region: Callable | None, level: float, samples: int, seed: int):
    """Simulation starts, falsification samples and membership test of the claim (global or region).

    Parameters
    ----------
    problem
        The rebuilt problem (its ``loop`` and ``box``).
    region, level
        The claimed region ``{region <= level}`` as a function of the state, or ``None`` for a global claim.
    samples, seed
        How many states to draw, and the seed.

    Returns
    -------
    tuple
        ``(x0, dense, inside)``: simulation starts, falsification samples and the membership test (``None``
        for a global claim).

    Raises
    ------
    Uncheckable
        A local claim without a box, or no sample of the region in it.
    """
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
        raise Uncheckable("the problem has no box to sample the claimed region in")
    lo, hi = (np.asarray(b, dtype=float) for b in problem.box)
    inside = lambda x: region(x) <= level  # noqa: E731
    x0, dense = (sample_region(inside, lo, hi, samples, seed=s) for s in (seed, seed + 1))
    if x0.shape[0] == 0:
        raise Uncheckable("no sample of the claimed region found in the problem's box")
    return x0, dense, inside


def resimulate(problem: RebuiltProblem, v: Callable, region: Callable | None, level: float, steps: int, samples: int,
               seed: int, starts: int) -> tuple[dict, dict, list[str]]:
    """Re-simulate the rebuilt loop from fresh samples and search it for violations of the claim.

    Parameters
    ----------
    problem
        The rebuilt problem: its ``loop`` and ``box``.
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
    Uncheckable
        When the claimed region cannot be sampled.
    """
    from nnsos.check.simulation import check_trajectories

    x0, dense, inside = initial_states(problem, region, level, samples, seed)
    sim = check_trajectories(problem.loop, v, x0, steps, inside).to_dict()
    fal = falsify(problem.loop, v, dense, starts, inside, region, level)
    reasons = []
    if sim["violations"]:
        reasons.append(f"simulation found {sim['violations']} violations")
    if fal["violations"]:
        reasons.append(f"falsification found {fal['violations']} violations (worst margin {fal['worst_margin']:.3g} "
                       f"at {np.round(fal['worst_point'], 6).tolist()})")
    return {**sim, "seed": seed}, fal, reasons
