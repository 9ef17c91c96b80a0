"""Build-time benchmark: one realistic SOS program built with nnsos and with SumOfSquares.py (picos).

Part of ``nnsos bench`` (``make bench``): :func:`run_build` reports each line through ``progress`` and returns
them with ``build_ratio_vs_sumofsquares`` (SumOfSquares build time / nnsos build time). Drake's SOS
construction is compared where ``pydrake`` is installed.

The program is the Lyapunov decrease condition of a small neural-network closed loop in the variables
``z = (x, y)``, ``x`` in R^3 the state and ``y`` in R^3 the outputs of a ReLU layer ``y = relu(W x)``
(lifted, so the dynamics ``x+ = A x + B y`` stay affine in ``z`` and the condition stays quartic)::

    V(x)            = nu(x)^T P nu(x),  nu(x) = monomials of degree 1..2 in x (9),  P PSD
    sigma_i(z)      = z^T S_i z,  S_i PSD (6 x 6),  on g_i(z) >= 0:  y_j >= 0,  y_j - (W x)_j >= 0
    p_j(z)          free quadratic polynomials on h_j(z) = y_j (y_j - (W x)_j) = 0
    V(x) - V(x+) - eps |x|^2 - sum_i sigma_i g_i - sum_j p_j h_j   SOS on monomials of degree 1..2 in z (27)

nnsos time: :class:`~nnsos.sos.program.SOSProgram` construction plus ``to_conic``. SumOfSquares time: sympy
expressions, ``add_sos_constraint`` calls (its idiomatic use: each SOS object is a polynomial with free
coefficients constrained SOS, with Newton-polytope pruning) until the picos problem is complete; picos'
own reformulation for the solver happens inside ``solve`` and is reported separately, not in the ratio.
Both builds are timed after a warm-up of each library on a tiny problem, as the best of several runs
(the sympy cache is cleared before each SumOfSquares run).
"""
from __future__ import annotations

import os
import statistics
import sys
import time
from typing import Callable, TypeVar

import numpy as np

from nnsos.sos.certificate import check_certificate
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.solvers.base import available_backends, backend_names
from nnsos.solvers.standard_form import ConicData
from nnsos.sos.program import SOSProgram

NX, NY = 3, 3
EPS = 0.01
SOLVE_TIME_LIMIT = 60.0
NNSOS_REPEATS = 7
SOS_REPEATS = 2
T = TypeVar("T")


def problem_data(seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A`` (spectral norm 0.5), ``B`` (norm 0.25), ``W`` (norm 1): ``|x+| <= 0.75 |x|``, so a certificate exists."""
    rng = np.random.default_rng(seed)
    a, _ = np.linalg.qr(rng.normal(size=(NX, NX)))
    b = rng.normal(size=(NX, NY))
    w = rng.normal(size=(NY, NX))
    return 0.5 * a, 0.25 * b / np.linalg.norm(b, 2), w / np.linalg.norm(w, 2)


# ---------------------------------------------------------------------------------------------- nnsos
def build_nnsos(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> tuple[SOSProgram, ConicData]:
    """Build the program with nnsos and reduce it to conic form; returns the program and the conic data."""
    n = NX + NY
    z = Polynomial.variables(n)
    x, y = z[:NX], z[NX:]
    xp = [Polynomial.linear(np.concatenate([a[i], b[i]])) for i in range(NX)]
    wx = [Polynomial.linear(np.concatenate([w[j], np.zeros(NY)])) for j in range(NY)]
    g = list(y) + [y[j] - wx[j] for j in range(NY)]
    h = [y[j] * (y[j] - wx[j]) for j in range(NY)]

    prog = SOSProgram(n, [f"x{i}" for i in range(NX)] + [f"y{j}" for j in range(NY)])
    v, _ = prog.sos_poly(monomials(n, 2, 1, variables=range(NX)), "V")
    decrease = v - v.compose(xp + list(y)) - EPS * sum(xi ** 2 for xi in x)
    lin = monomials(n, 1, 1)
    for i, gi in enumerate(g):
        sigma, _ = prog.sos_poly(lin, f"sigma{i}")
        decrease = decrease - sigma * gi
    quad = monomials(n, 2)
    for j, hj in enumerate(h):
        decrease = decrease - prog.free_poly(quad, f"p{j}") * hj
    prog.add_sos(decrease, monomials(n, 2, 1), "decrease")
    data, _ = prog.to_conic()
    return prog, data


# ---------------------------------------------------------------------------------------------- SumOfSquares
def build_sumofsquares(a: np.ndarray, b: np.ndarray, w: np.ndarray):
    """Build the same program with SumOfSquares.py; returns the picos problem (ready to solve)."""
    import sympy as sp
    from SumOfSquares import SOSProblem, poly_variable

    xs = list(sp.symbols(f"x0:{NX}"))
    ys = list(sp.symbols(f"y0:{NY}"))
    zs = xs + ys
    prob = SOSProblem()
    v = sum(poly_variable(f"v{d}", xs, d, hom=True) for d in (2, 3, 4))
    prob.add_sos_constraint(v, xs, name="V", sparse=True)
    xp = [sum(float(a[i, k]) * xs[k] for k in range(NX)) + sum(float(b[i, k]) * ys[k] for k in range(NY))
          for i in range(NX)]
    wx = [sum(float(w[j, k]) * xs[k] for k in range(NX)) for j in range(NY)]
    g = list(ys) + [ys[j] - wx[j] for j in range(NY)]
    h = [ys[j] * (ys[j] - wx[j]) for j in range(NY)]
    decrease = v - v.subs(dict(zip(xs, xp)), simultaneous=True) - EPS * sum(xi ** 2 for xi in xs)
    for i, gi in enumerate(g):
        sigma = poly_variable(f"s{i}", zs, 2, hom=True)
        prob.add_sos_constraint(sigma, zs, name=f"sigma{i}")
        decrease -= sigma * gi
    for j, hj in enumerate(h):
        decrease -= poly_variable(f"p{j}", zs, 2) * hj
    prob.add_sos_constraint(sp.expand(decrease), zs, name="decrease", sparse=True)
    return prob


# ---------------------------------------------------------------------------------------------- harness
def best_time(fn: Callable[[], T], repeats: int, before: Callable[[], None] | None = None) -> tuple[float, list[float], T]:
    """Run ``fn`` ``repeats`` (at least one) times; return the best wall time, all times, and the last result."""
    if repeats < 1:
        raise ValueError(f"best_time needs repeats >= 1, got {repeats}")
    times: list[float] = []
    for _ in range(repeats):
        if before is not None:
            before()
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), times, out


def picos_sizes(prob) -> dict:
    """Block sizes and counts of a picos problem built by SumOfSquares."""
    import picos

    psd = [c.lhs.shape[0] for c in prob.constraints.values() if isinstance(c, picos.constraints.LMIConstraint)]
    n_eq = sum(len(c) for c in prob.constraints.values() if isinstance(c, picos.constraints.AffineConstraint))
    return {"psd_blocks": sorted(psd, reverse=True), "n_eq": n_eq,
            "n_vars": sum(v.dim for v in prob.variables.values())}


def run_build(progress: Callable[[str], None] = print) -> dict:
    """Run the benchmark; reports each line and returns them with the build ratio."""
    lines: list[str] = []

    def say(line: str) -> None:
        lines.append(line)
        progress(line)

    return {"lines": lines, **_run(say)}


def _run(say: Callable[[str], None]) -> dict:
    a, b, w = problem_data()
    say(f"benchmark: quartic Lyapunov decrease, {NX + NY} variables (x in R^{NX}, y = relu(W x) in R^{NY})")
    say(f"python {sys.version.split()[0]}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")

    # warm-up: imports and first-call caches of both libraries
    build_nnsos(a, b, w)
    try:
        import sympy as sp
        from SumOfSquares import SOSProblem

        warm = SOSProblem()
        t = sp.symbols("t")
        warm.add_sos_constraint(t ** 2 + 1, [t])
        sos_ok, sos_err = True, ""
    except Exception as exc:  # noqa: BLE001 - report any failure of the optional peer
        sos_ok, sos_err = False, f"{type(exc).__name__}: {exc}"

    t_nn, nn_times, (prog, data) = best_time(lambda: build_nnsos(a, b, w), NNSOS_REPEATS)
    s = data.summary()
    say(f"nnsos sizes: psd_blocks={s['psd_blocks']} rows={s['n_eq']} vars={s['n_vars']}")
    say(f"nnsos build: best {t_nn * 1e3:.2f} ms, median {statistics.median(nn_times) * 1e3:.2f} ms "
          f"over {NNSOS_REPEATS} runs (SOSProgram construction + to_conic)")

    # ------------------------------------------------------------------ nnsos solves
    registered, available = backend_names(), available_backends()
    runs: list[tuple[str, dict, str]] = [("clarabel", {}, ""), ("scs", {}, ""), ("cvxopt", {}, "")]
    while runs:
        name, extra, label = runs.pop(0)
        tag = name + label
        if name not in registered:
            say(f"nnsos solve [{tag}]: skipped: backend not registered")
            continue
        if name not in available:
            say(f"nnsos solve [{tag}]: skipped: solver not installed")
            continue
        t0 = time.perf_counter()
        sol = prog.solve(name, time_limit=SOLVE_TIME_LIMIT, extra=extra)
        wall = time.perf_counter() - t0
        report = check_certificate(prog, sol.x) if sol.x is not None else None
        sound = bool(report and report.sound)
        why = "" if sound or report is None else f" ({report.reason[:90]})"
        say(f"nnsos solve [{tag}]: status={sol.status.value} solver_s={sol.timing.get('solve_s', 0.0):.3f} "
              f"wall_s={wall:.3f} iterations={sol.result.iterations} certificate_sound={sound}{why}")
        if name == "cvxopt" and not extra and not sound:
            # CVXOPT's default KKT solver needs rank([G; A]) = n; the products h_j h_k make the free
            # multiplier columns dependent (rank 81 of 84 here). The LDL KKT solver copes.
            runs.append(("cvxopt", {"kktsolver": "ldl"}, ", kktsolver=ldl"))

    # ------------------------------------------------------------------ peers: Drake, then SumOfSquares
    t_drake = _drake(say)
    peers = {"nnsos_build_s": t_nn, "drake_build_s": t_drake,
             "build_ratio_vs_drake": t_drake / t_nn if t_drake else None}
    if not sos_ok:
        say(f"SumOfSquares build: skipped: {sos_err}")
        return {**peers, "build_ratio_vs_sumofsquares": None}
    from sympy.core.cache import clear_cache

    t_sos, sos_times, prob = best_time(lambda: build_sumofsquares(a, b, w), SOS_REPEATS, before=clear_cache)
    ps = picos_sizes(prob)
    say(f"SumOfSquares sizes: psd_blocks={ps['psd_blocks']} rows={ps['n_eq']} vars={ps['n_vars']}")
    say(f"SumOfSquares build: best {t_sos:.3f} s over {SOS_REPEATS} runs "
          f"({', '.join(f'{v:.3f}' for v in sos_times)} s; sympy expressions + add_sos_constraint)")
    try:
        t0 = time.perf_counter()
        sol = prob.solve(solver="cvxopt", primals=None, max_iterations=200)
        wall = time.perf_counter() - t0
        search = float(getattr(sol, "searchTime", float("nan")))
        say(f"SumOfSquares solve [picos/cvxopt]: status={sol.claimedStatus} solver_s={search:.3f} "
              f"wall_s={wall:.3f} (picos reformulation and conversion: {wall - search:.3f} s)")
    except Exception as exc:  # noqa: BLE001 - the peer's failure is a result, not a crash
        say(f"SumOfSquares solve [picos/cvxopt]: skipped: {type(exc).__name__}: {exc}")

    say(f"build_ratio_vs_sumofsquares: {t_sos / t_nn:.1f}")
    return {**peers, "sumofsquares_build_s": t_sos, "build_ratio_vs_sumofsquares": t_sos / t_nn}


def _drake(say: Callable[[str], None]) -> float | None:
    """Best build time of the same program in Drake, where ``pydrake`` is installed (``None`` otherwise)."""
    try:
        from pydrake.solvers import MathematicalProgram  # noqa: F401
    except ImportError:
        say("Drake build: skipped: pydrake is not installed (make bench installs the 'peers' extra)")
        return None
    a, b, w = problem_data()
    t, _, prog = best_time(lambda: build_drake(a, b, w), NNSOS_REPEATS)
    psd = sorted((c.evaluator().matrix_rows() for c in prog.positive_semidefinite_constraints()), reverse=True)
    rows = sum(c.evaluator().num_constraints() for c in prog.linear_equality_constraints())
    say(f"Drake sizes: psd_blocks={psd} rows={rows} vars={prog.num_vars()}")
    say(f"Drake build: best {t * 1e3:.2f} ms over {NNSOS_REPEATS} runs (MathematicalProgram: NewSosPolynomial, "
          "AddSosConstraint)")
    return t


def build_drake(a: np.ndarray, b: np.ndarray, w: np.ndarray):
    """The same program with Drake's symbolic SOS interface (same bases for ``V`` and the ``sigma_i``; Drake
    chooses the remainder's basis itself)."""
    from pydrake.solvers import MathematicalProgram
    from pydrake.symbolic import Monomial, Variables
    from pydrake.symbolic import Polynomial as DPoly

    prog = MathematicalProgram()
    x = prog.NewIndeterminates(NX, "x")
    y = prog.NewIndeterminates(NY, "y")
    z = np.concatenate([x, y])
    zvars = Variables(z)
    quad_x = [Monomial(x[i]) * Monomial(x[j]) for i in range(NX) for j in range(i, NX)]
    v, _ = prog.NewSosPolynomial(np.array([Monomial(xi) for xi in x] + quad_x))
    xp = a @ x + b @ y
    wx = w @ x
    env = {x[i]: xp[i] for i in range(NX)}
    decrease = v - DPoly(v.ToExpression().Substitute(env), zvars) - EPS * DPoly(x @ x, zvars)
    lin = np.array([Monomial(zi) for zi in z])
    for gi in list(y) + [y[j] - wx[j] for j in range(NY)]:
        sigma, _ = prog.NewSosPolynomial(lin)
        decrease -= sigma * DPoly(gi, zvars)
    for j in range(NY):
        decrease -= prog.NewFreePolynomial(zvars, 2) * DPoly(y[j] * (y[j] - wx[j]), zvars)
    prog.AddSosConstraint(decrease)
    return prog
