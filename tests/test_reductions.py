"""Reductions (issue "Scale", item 1): each can be switched off and the verdict does not change."""
from __future__ import annotations

import numpy as np
import pytest
from problem_library import LIBRARY

from nnsos.analysis.reductions import Reductions
from nnsos.bench.common import fit_exponent, first_problem_a, markdown_table, with_settings
from nnsos.bench.reductions import run_reductions
from nnsos.sos.certificate import check_certificate
from nnsos.errors import InputError
from nnsos.examples import get_example
from nnsos.problem import run_method
from nnsos.solvers.clarabel_backend import pinned_psd_entries
from nnsos.sos.conic import assemble
from nnsos.solvers.standard_form import svec_indices


@pytest.mark.parametrize("problem", sorted(LIBRARY))
def test_term_sparsity_and_facial_reduction_keep_the_library_verdicts(problem):
    results = {}
    for term in (True, False):
        for facial in (True, False):
            prog, expected = LIBRARY[problem]()
            sol = prog.solve("clarabel", term_sparsity=term, facial_reduction=facial)
            rep = check_certificate(prog, sol.x)
            results[term, facial] = (sol.status, rep.sound)
            if expected.sound:
                assert rep.sound, (problem, term, facial, rep.reason)
            if expected.feasible is False:
                assert not rep.sound
    assert len({status for status, _ in results.values()}) == 1, results


@pytest.mark.parametrize("problem", sorted(LIBRARY))
def test_pinned_entries_are_off_diagonal_single_entry_zero_rows(problem):
    prog, _ = LIBRARY[problem]()
    data, _ = assemble(prog)
    rows, cols = pinned_psd_entries(data)
    a = data.A.tocsr()
    for r in rows:
        assert a.indptr[r + 1] - a.indptr[r] == 1 and data.b[r] == 0
        assert a.indices[a.indptr[r]] in cols
    assert np.all(cols >= data.n_free + data.n_nonneg)
    for blk, size in zip(data.psd_slices(), data.psd_sizes):
        r, c = svec_indices(size)
        assert not np.isin(blk.start + np.flatnonzero(r == c), cols).any()


@pytest.fixture(scope="module")
def sat_lqr():
    return with_settings(get_example("sat_lqr"), sequential={"workers": 1, "max_iter": 2})


@pytest.mark.parametrize("name", Reductions.names())
def test_sequential_verdict_does_not_depend_on_a_reduction(sat_lqr, name):
    on = run_method(sat_lqr, "sequential")
    off = run_method(with_settings(sat_lqr, reductions={name: False}), "sequential")
    assert on.verdict == off.verdict == "LAS", (name, off.reason)
    assert off.extra["reductions"][name] is False


@pytest.mark.parametrize("method", ["local", "global"])
def test_other_methods_with_every_reduction_off(method):
    problem = get_example("sat_lqr" if method == "local" else "msd")
    on = run_method(problem, method)
    off = run_method(with_settings(problem, reductions=Reductions.none().to_dict()), method)
    assert on.verdict == off.verdict, (on.reason, off.reason)
    assert on.certified


def test_each_reduction_off_keeps_the_first_sdp_verdict_and_grows_it(sat_lqr):
    res = run_reductions(sat_lqr, algorithm1=False)
    rows = {r["variant"]: r for r in res["first_sdp"]}
    for name in Reductions.names():
        assert rows[f"{name} off"]["certified"], (name, rows[f"{name} off"]["status"])
        assert rows[f"{name} off"]["psd_scalars"] >= rows["all on"]["psd_scalars"]
    assert rows["newton off"]["psd_scalars"] > rows["all on"]["psd_scalars"]
    # everything off at once: the constant monomial stays in the remainder basis with a zero diagonal (no
    # Newton pruning, no facial reduction), so the SDP is not strictly feasible; only its size is asserted
    assert rows["all off (unreduced)"]["psd_scalars"] > rows["newton off"]["psd_scalars"]
    table = markdown_table(res["first_sdp"], [("variant", "reductions"), ("psd_scalars", "PSD scalars")])
    assert f"| all on | {rows['all on']['psd_scalars']} |" in table


def test_reductions_settings_are_validated():
    with pytest.raises(InputError, match="unknown reductions"):
        Reductions.from_settings({"newtn": False})
    with pytest.raises(InputError, match="true or false"):
        Reductions.from_settings({"newton": "no"})
    assert Reductions.from_settings(None) == Reductions()
    assert not any(Reductions.none().to_dict().values())
    assert Reductions(facial=False).solver_kwargs() == {"facial_reduction": False, "term_sparsity": True}


def test_growth_exponent_of_a_power_law():
    n = [12, 22, 34, 66]
    assert fit_exponent(n, [3.0 * k ** 2.5 for k in n]) == pytest.approx(2.5)
    assert fit_exponent([5], [1.0]) is None


def test_time_budget_stops_algorithm1_with_a_sound_region(sat_lqr):
    res = run_method(with_settings(sat_lqr, sequential={"time_budget_s": 1e-6, "max_iter": 5}), "sequential")
    assert res.verdict == "LAS"
    assert len(res.extra["sequential"]["iterations"]) == 1
    assert "time budget" in res.extra["sequential"]["message"]


def test_first_problem_a_reports_sizes(sat_lqr):
    row = first_problem_a(sat_lqr)
    assert row["certified"] and row["psd_scalars"] > 0 and row["largest_block"] >= 2
