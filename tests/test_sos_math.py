"""Mathematical tests of the SOS engine: known Gram matrices, a non-SOS polynomial, the paper's Example 1
(with its explicit SOS decomposition, checked and then tampered with), and exact lower bounds.

A note on tampering: the certificate check (:mod:`nnsos.sos.certificate`) absorbs an identity's residual
in the remainder Gram matrix whenever ``lambda_min(Q) > ||R||_F``; a perturbation smaller than that margin
still *proves* the identity (``Q + R`` is PSD), so it is correctly accepted. A tampered certificate must
be rejected when the perturbation exceeds the margin, breaks positive semidefiniteness, or leaves a
residual on a monomial outside the remainder's Gram support.
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from nnsos.sos.certificate import check_certificate
from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import gram_support, monomials, newton_prune
from nnsos.poly.polynomial import Polynomial
from nnsos.solvers.base import Status
from nnsos.solvers.standard_form import SQRT2, smat, svec
from nnsos.sos.program import GramBlock, SOSProgram


def put(x: np.ndarray, block: GramBlock, q: np.ndarray) -> None:
    """Write Gram matrix ``q`` of ``block`` into decision vector ``x``."""
    x[block.offset: block.offset + block.nsvec] = svec(q)


def gram_form(basis: np.ndarray, q: np.ndarray) -> Polynomial:
    """``nu^T Q nu``."""
    s, n = basis.shape
    return Polynomial.from_terms((basis[:, None, :] + basis[None, :, :]).reshape(s * s, n), q.ravel(), nvars=n)


def test_svec_smat_round_trip() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 5))
    q = a + a.T
    assert np.allclose(smat(svec(q), 5), q)
    b = rng.normal(size=(5, 5))
    b = b + b.T
    assert np.isclose(svec(q) @ svec(b), np.sum(q * b))  # <Q, Q'> = svec(Q) . svec(Q')


# ---------------------------------------------------------------------------------------------- (a) known Grams
def test_unique_gram_recovered_after_newton_pruning() -> None:
    """On the pruned basis {1, xy, x^2 y, x y^2} all ten pairwise products differ, so the Gram is unique."""
    basis = newton_prune(monomials(2, 3), np.array([[0, 0], [4, 2], [2, 4]]))
    assert gram_support(basis).shape[0] == basis.shape[0] * (basis.shape[0] + 1) // 2
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 4))
    q_true = a @ a.T + 0.5 * np.eye(4)
    p = gram_form(basis, q_true)
    prog = SOSProgram(2, ["x", "y"])
    blk = prog.add_sos(AffinePoly.from_poly(p), newton_prune(monomials(2, 3), p.exps))
    assert blk.size == 4
    sol = prog.solve("clarabel")
    assert sol.status == Status.OPTIMAL
    assert np.max(np.abs(sol.gram(blk) - q_true)) < 1e-6
    report = check_certificate(prog, sol.x)
    assert report.sound, report.reason
    assert report.gram_min_eig == pytest.approx(np.linalg.eigvalsh(q_true)[0], abs=1e-6)


def test_unique_gram_of_quadratic() -> None:
    """A quadratic on [1, x, y, z] has a unique Gram matrix (every product monomial occurs once)."""
    q_true = np.array([[2.0, 0.3, -0.2, 0.1], [0.3, 1.5, 0.4, 0.0], [-0.2, 0.4, 1.0, -0.3], [0.1, 0.0, -0.3, 0.8]])
    basis = monomials(3, 1)
    p = gram_form(basis, q_true)
    prog = SOSProgram(3)
    blk = prog.add_sos(AffinePoly.from_poly(p), basis)
    sol = prog.solve("clarabel")
    assert sol.status == Status.OPTIMAL
    assert np.max(np.abs(sol.gram(blk) - q_true)) < 1e-6
    assert check_certificate(prog, sol.x).sound


def test_unique_singular_gram() -> None:
    """(x^2 - 1)^2 on [1, x, x^2]: PSD forces Q = v v^T with v = (-1, 0, 1), a singular Gram matrix.

    Free entry a = Q[0, 2] gives Q[1, 1] = -2 - 2a >= 0 and |a| <= 1, hence a = -1 and Q[1, 1] = 0. The
    check cannot prove an identity with zero margin, so only the Gram matrix is compared.
    """
    z = Polynomial.variable(1, 0)
    prog = SOSProgram(1)
    blk = prog.add_sos(AffinePoly.from_poly((z ** 2 - 1) ** 2), monomials(1, 2))
    sol = prog.solve("clarabel")
    assert sol.status in (Status.OPTIMAL, Status.INACCURATE)
    q_true = np.array([[1.0, 0.0, -1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 1.0]])
    assert np.max(np.abs(sol.gram(blk) - q_true)) < 1e-6


# ---------------------------------------------------------------------------------------------- (b) Motzkin
MOTZKIN_EXPS = np.array([[0, 0], [4, 2], [2, 4], [2, 2]])


@pytest.mark.parametrize("pruned", [False, True])
def test_motzkin_not_sos(pruned: bool) -> None:
    """The Motzkin polynomial is non-negative but not SOS: infeasible, and nothing sound comes back."""
    x, y = Polynomial.variables(2)
    motzkin = x ** 4 * y ** 2 + x ** 2 * y ** 4 - 3 * x ** 2 * y ** 2 + 1
    assert np.array_equal(np.sort(motzkin.exps, axis=0), np.sort(MOTZKIN_EXPS, axis=0))
    pts = np.random.default_rng(0).uniform(-2, 2, size=(2000, 2))
    assert motzkin(pts).min() >= -1e-12  # AM-GM: non-negative everywhere
    basis = monomials(2, 3)
    if pruned:
        basis = newton_prune(basis, motzkin.exps)
        # the unique candidate Gram has Q[xy, xy] = -3 < 0
        assert basis.shape[0] == 4
    prog = SOSProgram(2)
    prog.add_sos(AffinePoly.from_poly(motzkin), basis)
    sol = prog.solve("clarabel")
    assert sol.status == Status.INFEASIBLE
    assert not check_certificate(prog, sol.x).sound


# ---------------------------------------------------------------------------------------------- (c) Example 1
X = Polynomial.variable(1, 0)
V_PAPER = (1 / 5) * (X - 2) ** 2 * (X + 2) ** 2
P_PAPER = np.array([[16.0, 0.0, -4.0], [0.0, 0.0, 0.0], [-4.0, 0.0, 1.0]]) / 5  # V on [1, x, x^2]
# remainder on [x, x^2, x^3], from the three squares of the paper's decomposition
L_PAPER = np.array([[np.sqrt(95 / 25), 0.0, -np.sqrt(4655 / 5776)],
                    [0.0, 0.5, 0.0],
                    [0.0, 0.0, np.sqrt(1121 / 5776)]])
Q_PAPER = L_PAPER.T @ L_PAPER
SIGMA_PAPER = np.array([[0.0, 0.0], [0.0, 1.0]])  # sigma_ineq = x^4 on [1, x^2]


def test_example1_decomposition_identity() -> None:
    """V(x) - V(2x) - x^2 - x^4 (1/4 - x^2) equals the paper's three squares."""
    lhs = V_PAPER - V_PAPER.compose([2 * X]) - X ** 2 - X ** 4 * (0.25 - X ** 2)
    rhs = ((np.sqrt(95 / 25) * X - np.sqrt(4655 / 5776) * X ** 3) ** 2 + (X ** 2 / 2) ** 2
           + (np.sqrt(1121 / 5776) * X ** 3) ** 2)
    assert (lhs - rhs).max_abs_coef() < 1e-12
    # exact rational arithmetic: lhs = 19/5 x^2 - 13/4 x^4 + x^6, and the cross term is 2 sqrt(19/5 * 4655/5776)
    assert Fraction(19, 5) * Fraction(4655, 5776) == Fraction(133, 76) ** 2
    assert Fraction(4655 + 1121, 5776) == 1
    assert np.allclose(lhs.coefs, [3.8, -3.25, 1.0]) and lhs.exps.ravel().tolist() == [2, 4, 6]
    # the Gram matrix of the decomposition on [x, x^2, x^3]
    assert np.allclose(Q_PAPER, [[3.8, 0.0, -1.75], [0.0, 0.25, 0.0], [-1.75, 0.0, 1.0]], atol=1e-14)
    assert (gram_form(monomials(1, 3, 1), Q_PAPER) - lhs).max_abs_coef() < 1e-12
    assert np.linalg.eigvalsh(Q_PAPER)[0] > 0.15
    assert (gram_form(monomials(1, 2), P_PAPER) - V_PAPER).max_abs_coef() < 1e-14


def example1_program() -> tuple[SOSProgram, dict[str, GramBlock]]:
    """Decrease condition of Example 1 with V, the inequality multiplier and the remainder as Gram blocks."""
    prog = SOSProgram(1, ["x"])
    v, pblk = prog.sos_poly(monomials(1, 2), "V")
    sigma, sblk = prog.sos_poly(np.array([[0], [2]]), "sigma_ineq")
    decrease = v - v.compose([2 * X]) - X ** 2 - sigma * (0.25 - X ** 2)
    rblk = prog.add_sos(decrease, monomials(1, 3, min_degree=1), "decrease")
    return prog, {"V": pblk, "sigma": sblk, "R": rblk}


def example1_vector(prog: SOSProgram, blocks: dict[str, GramBlock], p: np.ndarray = P_PAPER,
                    sigma: np.ndarray = SIGMA_PAPER, q: np.ndarray = Q_PAPER) -> np.ndarray:
    """Hand-built decision vector holding the paper's certificate (or a tampered one)."""
    x = np.zeros(prog.ndec)
    put(x, blocks["V"], p)
    put(x, blocks["sigma"], sigma)
    put(x, blocks["R"], q)
    return x


def test_example1_paper_certificate_is_sound() -> None:
    prog, blocks = example1_program()
    x = example1_vector(prog, blocks)
    assert (prog.constraints[0].solver_expr(prog.gram_polys).value(x)).max_abs_coef() < 1e-12
    report = check_certificate(prog, x)
    assert report.sound, report.reason
    assert report.residual_max < 1e-12
    # V and sigma are singular: both are lifted by a rounding-level amount, and that is all
    assert set(report.lifts) <= {"V", "sigma_ineq"} and max(report.lifts.values(), default=0.0) < 1e-13


def test_example1_small_remainder_tamper_is_absorbed() -> None:
    """+1e-3 on an off-diagonal remainder entry leaves a residual 2e-3 x^3 far below the margin ~0.16."""
    prog, blocks = example1_program()
    q = Q_PAPER.copy()
    q[0, 1] += 1e-3
    q[1, 0] += 1e-3
    report = check_certificate(prog, example1_vector(prog, blocks, q=q))
    assert report.sound, report.reason
    assert report.residual_max == pytest.approx(2e-3, rel=1e-6)
    # R places 1e-3 on (x, x^2) and (x^2, x): ||R||_F = sqrt(2) * 1e-3 is what the margin must cover
    assert report.identities[0].margin_needed >= SQRT2 * 1e-3


@pytest.mark.parametrize("i, j, delta", [(0, 2, 0.3), (1, 1, -0.25), (0, 0, -3.0)])
def test_example1_large_remainder_tamper_rejected(i: int, j: int, delta: float) -> None:
    """Tampers beyond the PSD margin (or making Q indefinite) are rejected."""
    prog, blocks = example1_program()
    q = Q_PAPER.copy()
    q[i, j] += delta
    if i != j:
        q[j, i] += delta
    report = check_certificate(prog, example1_vector(prog, blocks, q=q))
    assert not report.sound
    assert "decrease" in report.reason


def test_example1_lyapunov_gram_tamper_rejected() -> None:
    """+1e-3 on V's (1, x) entry adds 2e-3 x to V, so V(x) - V(2x) gets -2e-3 x: outside the support."""
    prog, blocks = example1_program()
    p = P_PAPER.copy()
    p[0, 1] += 1e-3
    p[1, 0] += 1e-3
    report = check_certificate(prog, example1_vector(prog, blocks, p=p))
    assert not report.sound
    assert "outside the Gram support" in report.reason
    assert report.identities[0].outside_support_max == pytest.approx(2e-3, rel=1e-6)


def test_example1_multiplier_tamper_rejected() -> None:
    """A multiplier with a constant term c leaves -c/4 on the constant monomial, outside the support."""
    prog, blocks = example1_program()
    sigma = SIGMA_PAPER.copy()
    sigma[0, 0] = 1e-3
    report = check_certificate(prog, example1_vector(prog, blocks, sigma=sigma))
    assert not report.sound
    assert report.identities[0].outside_support_max == pytest.approx(2.5e-4, rel=1e-6)


def test_example1_negative_multiplier_rejected() -> None:
    """sigma = -x^4 is not SOS: it is lifted to PSD, and the lifted identity misses x^4 (1/4 - x^2)."""
    prog, blocks = example1_program()
    sigma = SIGMA_PAPER.copy()
    sigma[1, 1] = -1.0
    report = check_certificate(prog, example1_vector(prog, blocks, sigma=sigma))
    assert not report.sound
    assert report.multiplier_min_eig == pytest.approx(-1.0)
    assert report.lifts["sigma_ineq"] >= 1.0


def test_example1_sdp_feasible_although_unstable() -> None:
    """The paper's point: the local SDP has a sound solution for the unstable x+ = 2x; V peaks at 0."""
    prog = SOSProgram(1, ["x"])
    v, _ = prog.sos_poly(monomials(1, 2), "V")
    sigma, _ = prog.sos_poly(monomials(1, 2, min_degree=1), "sigma_ineq")
    prog.add_sos(v - v.compose([2 * X]) - X ** 2 - sigma * (0.25 - X ** 2), monomials(1, 3, min_degree=1))
    sol = prog.solve("clarabel")
    assert sol.status == Status.OPTIMAL
    assert check_certificate(prog, sol.x).sound
    vval = sol.value(v)
    assert vval.coefficient([2]) < 0  # a local maximum of V at the equilibrium


# ---------------------------------------------------------------------------------------------- (d) lower bounds
@pytest.mark.parametrize("which", ["univariate", "bivariate"])
def test_lower_bound_is_exact(which: str) -> None:
    """max t s.t. p - t SOS: exact for univariate p and for x^4 + y^4 - 4xy + 1 (minimum -1 at (1, 1)).

    x^4 + y^4 - 4xy + 2 = (x^2 - 1)^2 + (y^2 - 1)^2 + 2 (x - y)^2, so the SOS bound is the true minimum.
    """
    if which == "univariate":
        z = Polynomial.variable(1, 0)
        p, minimum, basis = z ** 4 - 3 * z ** 2 + 2, -0.25, monomials(1, 2)  # minimum at z^2 = 3/2
    else:
        x, y = Polynomial.variables(2)
        p, minimum, basis = x ** 4 + y ** 4 - 4 * x * y + 1, -1.0, monomials(2, 2)
    prog = SOSProgram(p.nvars)
    t = prog.scalar("t")
    prog.add_sos(p - t, basis)
    prog.maximize(t)
    sol = prog.solve("clarabel")
    assert sol.status == Status.OPTIMAL
    assert sol.scalar(t) == pytest.approx(minimum, abs=1e-6)
    # the bound is attained: p - t* has a root, so no larger t can be certified; slightly below is sound
    below = SOSProgram(p.nvars)
    below.add_sos(AffinePoly.from_poly(p - (minimum - 1e-4)), basis)
    sol2 = below.solve("clarabel")
    assert sol2.status == Status.OPTIMAL
    assert check_certificate(below, sol2.x).sound
    above = SOSProgram(p.nvars)
    above.add_sos(AffinePoly.from_poly(p - (minimum + 1e-3)), basis)
    sol3 = above.solve("clarabel")
    assert not (sol3.ok and check_certificate(above, sol3.x).sound)


def test_refinement_cancels_small_rows_to_their_own_scale() -> None:
    """Out-of-support rows of very different magnitudes sharing variables: ``1000 (a + b - 1.3)`` and
    ``1e-13 (a - b - 0.7)`` (coefficients of 1 and x; the remainder basis ``[x]`` supports only x^2). Unscaled,
    least squares treats the small row's direction as numerically zero (below its singular-value cut-off) and
    leaves it unsolved, which its own rounding bound cannot cover; scaled by their own magnitudes both rows
    cancel to rounding level and the check proves the identity."""
    from nnsos.sos.refine import refine_free

    prog = SOSProgram(1, ["x"])
    (x,) = Polynomial.variables(1)
    a, b = prog.scalar("a"), prog.scalar("b")
    prog.add_sos((a + b) * 1000.0 - 1300.0 + (a - b) * x * 1e-13 - x * 0.7e-13 + x * x, np.array([[1]]), "r")
    point = np.array([1.0 + 3e-9, 0.3 - 2e-9, 1.0])  # a solver's answer: both rows off by ~1e-9 relative
    assert not check_certificate(prog, point).sound
    refined, info = refine_free(prog, point)
    assert info["after"] <= 1e-15 < info["before"]
    assert refined[2] == 1.0  # the remainder's Gram entry is never moved
    rep = check_certificate(prog, refined)
    assert rep.sound, rep.reason


def test_proven_point_clips_scalars_and_lifts_multiplier_grams() -> None:
    """What Algorithm 1 hands from problem A to problem B must be what the check proved: a non-negative scalar
    at -1e-14 becomes 0, and a multiplier Gram matrix with eigenvalue -1e-13 is shifted until it is provably PSD;
    remainder blocks are left as they are."""
    from nnsos.sos.certificate import proven_point

    prog = SOSProgram(1, ["x"])
    (x,) = Polynomial.variables(1)
    sigma, blk = prog.sos_poly(monomials(1, 1, 0), "sigma")
    t = prog.scalar("t", nonneg=True)
    rem = prog.add_sos(sigma + t + x * x, monomials(1, 1, 0), "r")
    point = np.zeros(prog.ndec)
    point[blk.offset: blk.offset + 3] = [1.0, np.sqrt(2.0), 1.0 - 1e-13]  # [[1, 1], [1, 1 - 1e-13]]: eigenvalue < 0
    point[rem.offset: rem.offset + 3] = [1.0, 0.0, 1.0 - 1e-13]
    point[[v.start for v in prog.variables if v.name == "t"][0]] = -1e-14
    proven = proven_point(prog, point)
    assert np.linalg.eigvalsh(smat(point[blk.offset: blk.offset + 3], 2))[0] < 0
    assert np.linalg.eigvalsh(smat(proven[blk.offset: blk.offset + 3], 2))[0] > 0
    assert proven[[v.start for v in prog.variables if v.name == "t"][0]] == 0.0
    assert np.array_equal(proven[rem.offset: rem.offset + 3], point[rem.offset: rem.offset + 3])
    assert proven[blk.offset + 1] == point[blk.offset + 1]  # only the diagonal moves
