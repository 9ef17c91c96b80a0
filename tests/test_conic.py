"""Tests of :mod:`nnsos.sos.conic` (assembly), :mod:`nnsos.solvers.standard_form` (presolve) and SDPA export."""
from __future__ import annotations

import numpy as np
import pytest
from problem_library import _poly, dependent_rows, nonneg_optimum, sos_quartic

from nnsos.poly.affine import AffinePoly
from nnsos.poly.basis import monomials
from nnsos.solvers.base import Status
from nnsos.solvers.sdpa import write_sdpa
from nnsos.solvers.standard_form import PresolveInfeasible, presolve, smat
from nnsos.sos.conic import assemble
from nnsos.sos.program import SOSProgram


# ------------------------------------------------------------------------------------------ assemble
def test_assemble_orders_cones_and_inverts() -> None:
    prog, _ = nonneg_optimum()  # free t, non-negative s and two slacks, one 2x2 Gram block
    data, cmap = assemble(prog)
    assert (data.n_free, data.n_nonneg, data.psd_sizes) == (1, 3, [2])
    assert data.n == prog.ndec == 4 + 3 and data.m == prog.sizes()["n_eq"]
    kinds = {v.name: v.kind for v in prog.variables}
    order = [next(v.name for v in prog.variables if v.start <= i < v.start + v.length) for i in cmap.perm]
    assert [kinds[n] for n in order] == ["free", "nonneg", "nonneg", "nonneg", "psd", "psd", "psd"]
    x_conic = np.arange(data.n, dtype=float)
    x_prog = cmap.to_program(x_conic)
    a, b, _ = prog.equality_rows()
    assert np.allclose(a @ x_prog, data.A @ x_conic) and np.array_equal(b, data.b)
    c, c0 = prog.objective_vector()
    assert c @ x_prog + c0 == pytest.approx(data.c @ x_conic + data.c0)
    assert [sl.stop - sl.start for sl in data.psd_slices()] == [3]


# ------------------------------------------------------------------------------------------ presolve
def test_presolve_removes_dependent_rows_only_when_asked() -> None:
    prog, expected = dependent_rows()
    data, _ = assemble(prog)
    kept, pmap = presolve(data, remove_dependent=False)
    assert kept.m == data.m and pmap.dropped_rows == 0
    reduced, pmap = presolve(data)
    dup = expected.handles["duplicate_rows"]
    assert pmap.dropped_rows == dup and reduced.m == data.m - dup
    assert np.linalg.matrix_rank(reduced.A.toarray()) == reduced.m == np.linalg.matrix_rank(data.A.toarray())
    # the reduced system has the same solutions: a point of it satisfies the full system
    x = np.linalg.lstsq(reduced.A.toarray(), reduced.b, rcond=None)[0]
    assert np.allclose(data.A @ pmap.to_full(x), data.b)


def test_presolve_detects_inconsistent_dependent_rows() -> None:
    prog = SOSProgram(1, ["x"])
    q = prog.free_poly(monomials(1, 2))
    prog.add_zero(q - _poly(1, {(2,): 1.0}), name="a")
    prog.add_zero(q - _poly(1, {(2,): 2.0}), name="b")
    data, _ = assemble(prog)
    presolve(data, remove_dependent=False)  # rows are non-empty: only the rank test sees the conflict
    with pytest.raises(PresolveInfeasible):
        presolve(data)


def test_presolve_pins_unused_free_variables() -> None:
    prog, _ = sos_quartic()
    prog.scalar("unused")
    used = prog.scalar("in_objective")
    prog.minimize(used)
    data, cmap = assemble(prog)
    reduced, pmap = presolve(data)
    assert pmap.pinned_free == 1 and reduced.n_free == data.n_free - 1 == 1
    assert reduced.n == data.n - 1
    x = pmap.to_full(np.full(reduced.n, 7.0))
    unused_pos = int(np.flatnonzero(cmap.perm == prog.variables[-2].start)[0])
    assert x[unused_pos] == 0.0 and np.count_nonzero(x == 7.0) == reduced.n


def test_presolve_detects_unmatchable_monomial() -> None:
    prog = SOSProgram(1, ["x"])
    prog.add_sos(AffinePoly.from_poly(_poly(1, {(3,): 1.0, (2,): 1.0})), monomials(1, 1), name="odd")
    data, _ = assemble(prog)  # x^3 lies outside the Gram support of [1, x]: an empty row with b != 0
    assert np.any((np.diff(data.A.tocsr().indptr) == 0) & (data.b != 0))
    with pytest.raises(PresolveInfeasible):
        presolve(data, remove_dependent=False)
    sol = prog.solve(solver="clarabel")
    assert sol.status is Status.INFEASIBLE and sol.result.raw_status == "presolve" and sol.x is None


# ------------------------------------------------------------------------------------------ SDPA export
def _read_sdpa(path) -> tuple[int, int, list[int], np.ndarray, list[tuple[int, int, int, int, float]]]:
    lines = [ln for ln in path.read_text().splitlines() if ln and ln[0] not in "*\""]
    m, nblocks = int(lines[0]), int(lines[1])
    struct = [int(v) for v in lines[2].split()]
    c = np.array([float(v) for v in lines[3].split()])
    entries = []
    for ln in lines[4:]:
        k, blk, i, j, v = ln.split()
        entries.append((int(k), int(blk), int(i), int(j), float(v)))
    return m, nblocks, struct, c, entries


def _sdpa_blocks(data, x: np.ndarray) -> list[np.ndarray]:
    """SDPA's ``Y`` for a point ``x``: free variables split into positive and negative parts."""
    blocks = []
    if data.n_free:
        f = x[: data.n_free]
        blocks.append(np.diag(np.concatenate([np.maximum(f, 0), np.maximum(-f, 0)])))
    if data.n_nonneg:
        blocks.append(np.diag(x[data.n_free: data.n_free + data.n_nonneg]))
    blocks += [smat(x[sl], k) for sl, k in zip(data.psd_slices(), data.psd_sizes)]
    return blocks


def test_write_sdpa_header_and_entries(tmp_path) -> None:
    prog, _ = nonneg_optimum()
    data, _ = assemble(prog)
    path = tmp_path / "prob.dat-s"
    write_sdpa(data, str(path))
    m, nblocks, struct, c, entries = _read_sdpa(path)
    assert m == data.m and nblocks == 3 and struct == [-2 * data.n_free, -data.n_nonneg, 2]
    assert np.allclose(c, data.b)
    assert all(1 <= blk <= nblocks and i <= j for _, blk, i, j, _ in entries)
    # F_i . Y == (A x)_i and F_0 . Y == -c x at an arbitrary point of the cone
    rng = np.random.default_rng(3)
    x = rng.standard_normal(data.n)
    x[data.n_free: data.n_free + data.n_nonneg] = np.abs(x[data.n_free: data.n_free + data.n_nonneg])
    ys = _sdpa_blocks(data, x)
    vals = np.zeros(m + 1)
    for k, blk, i, j, v in entries:
        vals[k] += v * ys[blk - 1][i - 1, j - 1] * (1.0 if i == j else 2.0)
    assert np.allclose(vals[1:], data.A @ x)
    assert vals[0] == pytest.approx(-(data.c @ x))


def test_write_sdpa_psd_only(tmp_path) -> None:
    prog, _ = sos_quartic()
    data, _ = assemble(prog)
    path = tmp_path / "quartic.dat-s"
    write_sdpa(data, str(path))
    m, nblocks, struct, c, entries = _read_sdpa(path)
    assert (m, nblocks, struct) == (data.m, 1, [6])
    assert len(entries) == data.A.nnz and all(k >= 1 for k, *_ in entries)  # zero objective: no F_0 entries
