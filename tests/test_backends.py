"""Every reference problem against every backend, the mock backend's failure modes, and time limits."""
from __future__ import annotations

import numpy as np
import pytest
from problem_library import (LIBRARY, dependent_rows, infeasible, nonneg_feasibility, random_sos, sos_quartic,
                             x_with_grams)

from nnsos.sos.certificate import check_certificate
from nnsos.errors import SolverUnavailableError
from nnsos.solvers.base import SolverOptions, Status, available_backends, backend_names, get_backend
from nnsos.solvers.mock_backend import (MockBackend, delegate, fixed_x, nan_x, negate_gram_diagonal, perturb,
                                        status_only)
from nnsos.solvers.standard_form import presolve, smat, svec
from nnsos.sos.program import SOSProgram

REAL_BACKENDS = [name for name in backend_names() if name != "mock"]


@pytest.fixture(params=REAL_BACKENDS)
def solver(request) -> str:
    """Name of each registered real backend; skipped when its solver is missing or unlicensed."""
    name = request.param
    if name not in available_backends():
        reason = "no MOSEK licence found" if name == "mosek" else f"{name} is not installed"
        pytest.skip(f"backend {name!r} unavailable: {reason}")
    return name


# ------------------------------------------------------------------------------------------ library x backend
@pytest.mark.parametrize("problem", sorted(LIBRARY))
def test_reference_problem(solver: str, problem: str) -> None:
    prog, expected = LIBRARY[problem]()
    sol = prog.solve(solver=solver)
    report = check_certificate(prog, sol.x)
    if not expected.feasible:
        assert sol.status is Status.INFEASIBLE, sol.result
        assert not report.sound
        return
    if expected.unbounded:
        assert sol.status is Status.UNBOUNDED and sol.x is None, sol.result
        return
    assert sol.status.has_solution, sol.result
    if expected.value is not None:
        assert sol.scalar(expected.handles[expected.value_of]) == pytest.approx(expected.value, abs=1e-6)
        minimised = -expected.value if prog.sense == "max" else expected.value
        assert sol.result.objective == pytest.approx(minimised, abs=1e-6)
    if expected.sound:
        assert report.sound, report.reason


def test_dependent_rows_are_removed_for_backends_that_need_it(solver: str) -> None:
    prog, expected = dependent_rows()
    sol = prog.solve(solver=solver)
    want = expected.handles["duplicate_rows"] if get_backend(solver).NEEDS_INDEPENDENT_ROWS else 0
    assert sol.presolve_info["dropped_rows"] == want
    assert check_certificate(prog, sol.x).sound


def test_tiny_time_limit_never_raises(solver: str) -> None:
    prog, _ = random_sos()
    sol = prog.solve(solver=solver, time_limit=1e-4)
    assert isinstance(sol.status, Status)
    if sol.status.has_solution and sol.status is not Status.INACCURATE:
        assert check_certificate(prog, sol.x).sound


def test_objective_only_free_variable_is_unbounded(solver: str) -> None:
    prog = SOSProgram(1, ["x"])
    prog.minimize(prog.scalar("t"))  # no constraint at all: SCS needs rows, CVXOPT a full-rank [G; A]
    assert prog.solve(solver=solver).status is Status.UNBOUNDED


def test_clarabel_time_limit() -> None:
    prog, _ = random_sos()
    sol = prog.solve(solver="clarabel", time_limit=1e-4)
    assert sol.status in (Status.TIME_LIMIT, Status.OPTIMAL)
    assert (sol.x is None) == (sol.status is Status.TIME_LIMIT)


def test_known_gram_is_a_sound_certificate() -> None:
    prog, expected = sos_quartic()
    blk = expected.handles["block"]
    assert check_certificate(prog, x_with_grams(prog, {blk.id: expected.handles["gram"]})).sound
    assert not check_certificate(prog, x_with_grams(prog, {blk.id: -expected.handles["gram"]})).sound


# ------------------------------------------------------------------------------------------ conventions
def test_scs_conventions() -> None:
    from nnsos.solvers.scs_backend import SCSBackend, scs_psd_permutation

    assert scs_psd_permutation(3).tolist() == [0, 1, 3, 2, 4, 5]
    q = np.arange(16.0).reshape(4, 4)
    q = q + q.T
    lower = np.concatenate([q[c:, c] * np.where(np.arange(c, 4) == c, 1.0, np.sqrt(2.0)) for c in range(4)])
    assert np.allclose(svec(q)[scs_psd_permutation(4)], lower)
    s = SCSBackend.settings(SolverOptions(tol=1e-9, max_iter=200, time_limit=2.0, extra={"acceleration_lookback": 5}))
    assert s["eps_abs"] == s["eps_rel"] == 1e-7 and s["max_iters"] == 100_000
    assert s["time_limit_secs"] == 2.0 and s["acceleration_lookback"] == 5


def test_clarabel_solves_2x2_blocks_as_second_order_cones() -> None:
    from nnsos.poly.basis import monomials
    from nnsos.poly.polynomial import Polynomial
    from nnsos.solvers.clarabel_backend import PSD2_TO_SOC, variable_cones
    from nnsos.solvers.standard_form import ConicData
    import scipy.sparse as sp

    rng = np.random.default_rng(3)
    for _ in range(200):  # (a + c, a - c, 2b) in the second-order cone exactly when [[a, b], [b, c]] is PSD
        q = rng.standard_normal((2, 2))
        q = q + q.T
        t = PSD2_TO_SOC @ svec(q)
        if abs(np.linalg.eigvalsh(q).min()) > 1e-9:
            assert (t[0] >= np.linalg.norm(t[1:])) == (np.linalg.eigvalsh(q).min() >= 0)
    data = ConicData(np.zeros(15), 0.0, sp.csr_matrix((0, 15)), np.zeros(0), 1, 2, [2, 3, 2])
    t_op, kinds = variable_cones(data, True)
    assert kinds == [("nonneg", 2), ("soc", 3), ("psd", 3), ("soc", 3)]
    x = rng.standard_normal(15)
    tx = t_op @ x
    assert np.allclose(tx[:2], x[1:3]) and np.allclose(tx[5:11], x[6:12])
    assert np.allclose(tx[2:5], PSD2_TO_SOC @ x[3:6]) and np.allclose(tx[11:], PSD2_TO_SOC @ x[12:])
    assert np.allclose(variable_cones(data, False)[0].toarray(), np.eye(15)[1:])

    def largest_t(second_order: bool) -> float:  # x^2 + 2 t x + 1 is SOS on [1, x] iff |t| <= 1
        prog = SOSProgram(1, ["x"])
        t = prog.scalar("t")
        prog.add_sos(t * Polynomial.from_terms([[1]], [2.0]) + Polynomial.from_terms([[2], [0]], [1.0, 1.0]),
                     monomials(1, 1), name="pair")
        prog.maximize(t)
        sol = prog.solve("clarabel", second_order=second_order)
        assert sol.status is Status.OPTIMAL and check_certificate(prog, sol.x).gram_min_eig >= -1e-7
        return float(sol.value(t).coefs[0])

    assert largest_t(True) == pytest.approx(1.0, abs=1e-6) and largest_t(False) == pytest.approx(1.0, abs=1e-6)


def test_cvxopt_cone_matrix_and_options_untouched() -> None:
    import cvxopt.solvers

    from nnsos.solvers.cvxopt_backend import cone_matrix

    prog, _ = nonneg_feasibility()
    data, _ = prog.to_conic()
    x = np.random.default_rng(1).standard_normal(data.n)
    sx = -(cone_matrix(data) @ x)
    assert np.allclose(sx[: data.n_nonneg], x[data.n_free: data.n_free + data.n_nonneg])
    (sl,), (k,) = data.psd_slices(), data.psd_sizes
    assert np.allclose(sx[data.n_nonneg:].reshape(k, k, order="F"), smat(x[sl], k))
    before = dict(cvxopt.solvers.options)
    prog.solve(solver="cvxopt", verbose=False, max_iter=50)
    assert cvxopt.solvers.options == before


def test_mosek_task_matches_conic_data() -> None:
    pytest.importorskip("mosek")
    from nnsos.solvers.mosek_backend import MosekBackend, lower_to_svec

    prog, _ = LIBRARY["nonneg_optimum"]()
    data, _ = prog.to_conic()
    x = np.random.default_rng(2).standard_normal(data.n)
    n_scal = data.n_free + data.n_nonneg
    mats = [smat(x[sl], k) for sl, k in zip(data.psd_slices(), data.psd_sizes)]
    with MosekBackend().build_task(data, SolverOptions(time_limit=3.0)) as task:
        rows = np.zeros(data.m)
        for i in range(data.m):
            _, sub, val = task.getarow(i)
            rows[i] = np.dot(np.asarray(val), x[np.asarray(sub, dtype=int)])
        _, si, sj, sk, sl_, v = task.getbarablocktriplet()
        for i, j, k, l, w in zip(si, sj, sk, sl_, v):
            rows[i] += w * mats[j][k, l] * (1.0 if k == l else 2.0)
        assert np.allclose(rows, data.A @ x)
        obj = float(np.dot(np.asarray(task.getc()), x[:n_scal])) + task.getcfix()
        _, cj, ck, cl, cv = task.getbarcblocktriplet()
        obj += sum(w * mats[j][k, l] * (1.0 if k == l else 2.0) for j, k, l, w in zip(cj, ck, cl, cv))
        assert obj == pytest.approx(float(data.c @ x) + data.c0)
    q = mats[0]
    pos, scale = lower_to_svec(q.shape[0])
    packed = np.concatenate([q[c:, c] for c in range(q.shape[0])])
    back = np.zeros(pos.size)
    back[pos] = packed * scale
    assert np.allclose(back, svec(q))


def test_mosek_licence_detection(tmp_path, monkeypatch) -> None:
    from nnsos.solvers.mosek_backend import licence_found

    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("MOSEKLM_LICENSE_FILE", raising=False)
    assert not licence_found()
    lic = tmp_path / "lic.txt"
    lic.write_text("FEATURE")
    monkeypatch.setenv("MOSEKLM_LICENSE_FILE", str(lic))
    assert licence_found()
    monkeypatch.setenv("MOSEKLM_LICENSE_FILE", "27007@licence-server")
    assert licence_found()


def test_mosek_without_licence_is_a_status_not_a_crash(tmp_path, monkeypatch) -> None:
    mosek = pytest.importorskip("mosek")  # noqa: F841
    from nnsos.solvers.mosek_backend import MosekBackend, licence_found

    if licence_found():
        pytest.skip("a MOSEK licence is configured")
    prog, _ = infeasible()
    data, _ = prog.to_conic()
    with pytest.raises(SolverUnavailableError):
        MosekBackend().solve(data, SolverOptions())
    assert MosekBackend()._solve(data, SolverOptions()).status is Status.SOLVER_ERROR


# ------------------------------------------------------------------------------------------ mock backend
NON_OPTIMAL = [s for s in Status if s is not Status.OPTIMAL]


@pytest.mark.parametrize("status", NON_OPTIMAL, ids=lambda s: s.value)
def test_mock_non_optimal_status_gives_no_certificate(status: Status) -> None:
    prog, _ = sos_quartic()
    with MockBackend.preset(status_only(status)):
        sol = prog.solve(solver="mock")
    assert sol.status is status and sol.x is None
    assert not check_certificate(prog, sol.x).sound


def test_mock_nan_solution_is_not_sound() -> None:
    prog, _ = sos_quartic()
    with MockBackend.preset(nan_x()):
        sol = prog.solve(solver="mock")
    report = check_certificate(prog, sol.x)
    assert not report.sound and "finite" in report.reason


def test_mock_constraint_violation_is_not_sound() -> None:
    prog, _ = sos_quartic()
    with MockBackend.preset(delegate("clarabel", perturb(0, 10.0))):  # Gram (0,0) entry off by 10
        sol = prog.solve(solver="mock")
    assert sol.status is Status.OPTIMAL
    assert not check_certificate(prog, sol.x).sound
    prog, handles = nonneg_feasibility()
    data, cmap = prog.to_conic()
    t_pos = int(np.flatnonzero(cmap.perm == int(handles.handles["t"].decision_indices()[0]))[0])
    assert presolve(data)[1].pinned_free == 0

    def violate(d, x):
        x = x.copy()
        x[t_pos] = 0.4  # t >= 0.5 is required
        return x
    with MockBackend.preset(delegate("clarabel", violate)):
        sol = prog.solve(solver="mock")
    report = check_certificate(prog, sol.x)
    assert not report.sound and "t_lower" in report.reason


def test_mock_wrong_sign_gram_is_not_sound() -> None:
    prog, _ = sos_quartic()
    with MockBackend.preset(delegate("clarabel", negate_gram_diagonal(0, 2))):
        sol = prog.solve(solver="mock")
    assert sol.gram(0)[2, 2] < 0
    assert not check_certificate(prog, sol.x).sound


def test_mock_status_does_not_decide_soundness() -> None:
    prog, _ = sos_quartic()
    with MockBackend.preset(delegate("clarabel", status=Status.INACCURATE)):
        sol = prog.solve(solver="mock")
    assert sol.status is Status.INACCURATE and check_certificate(prog, sol.x).sound


def test_mock_fixed_point_and_availability() -> None:
    prog, _ = infeasible()
    data, _ = prog.to_conic()
    assert "mock" in backend_names() and "mock" not in available_backends()
    with pytest.raises(SolverUnavailableError):
        get_backend("mock").solve(data, SolverOptions())
    assert MockBackend(fixed_x(np.zeros(data.n + 1))).solve(data, SolverOptions()).status is Status.SOLVER_ERROR
    res = MockBackend(fixed_x(np.ones(data.n))).solve(data, SolverOptions())
    assert res.status is Status.OPTIMAL and np.array_equal(res.x, np.ones(data.n))
    with MockBackend.preset(fixed_x(np.ones(data.n))):
        assert "mock" in available_backends()
        sol = prog.solve(solver="mock", facial_reduction=False)  # the preset point has the unreduced size
    assert MockBackend.responder is None
    assert sol.x is not None and not check_certificate(prog, sol.x).sound


class _FakeSolvedTask:
    """Stands in for a solved ``mosek.Task`` (no licence needed) to test reading the answer back."""

    def __init__(self, data, x, solsta):
        self.data, self.x, self.solsta = data, x, solsta

    def solutiondef(self, soltype):
        return True

    def getsolsta(self, soltype):
        return self.solsta

    def getintinf(self, item):
        return 7

    def getxx(self, soltype):
        return list(self.x[: self.data.n_free + self.data.n_nonneg])

    def getbarxj(self, soltype, j):
        sl, k = self.data.psd_slices()[j], self.data.psd_sizes[j]
        q = smat(self.x[sl], k)
        return list(np.concatenate([q[c:, c] for c in range(k)]))

    def getprimalobj(self, soltype):
        return float(self.data.c @ self.x + self.data.c0)


def test_mosek_reads_solution_back() -> None:
    mosek = pytest.importorskip("mosek")
    from nnsos.solvers.mosek_backend import MosekBackend

    prog, _ = sos_quartic()
    data, _ = prog.to_conic()
    x = get_backend("clarabel").solve(data, SolverOptions()).x
    res = MosekBackend()._read(_FakeSolvedTask(data, x, mosek.solsta.optimal), data, mosek.rescode.ok, 0.1)
    assert res.status is Status.OPTIMAL and res.iterations == 7 and np.allclose(res.x, x)
    res = MosekBackend()._read(_FakeSolvedTask(data, x, mosek.solsta.unknown), data, mosek.rescode.trm_max_time, 0.1)
    assert res.status is Status.TIME_LIMIT and res.x is None
    res = MosekBackend()._read(_FakeSolvedTask(data, x, mosek.solsta.prim_infeas_cer), data, mosek.rescode.ok, 0.1)
    assert res.status is Status.INFEASIBLE and res.raw_status == "prim_infeas_cer"
