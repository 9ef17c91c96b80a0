"""Problem-file validation: every malformed entry gives an InputError naming it."""
from __future__ import annotations

import pytest

from nnsos.analysis.reductions import Reductions
from nnsos.errors import InputError
from nnsos.io.problem_file import load_problem, parse_polynomial, problem_from_dict
from problem_docs import DELETE, EXPLICIT, MSD, with_entry

CASES = [
    (["plant", "A"], [[0, 1, 2], [0, 1, 2]], r"plant\.A: expected shape \(2, 2\), got \(2, 3\)"),
    (["controller", "layers", 0, "W"], [[1.0, 2.0, 3.0]], r"controller\.layers\[0\]\.W: expected shape"),
    (["controller", "layers", 0, "W"], [[float("nan"), 1.0], [1.0, 1.0]], r"controller\.layers\[0\]\.W: contains NaN"),
    (["controller", "layers", 0, "b"], [1.0], r"controller\.layers\[0\]\.b: expected shape \(2,\), got \(1,\)"),
    (["controller", "layers", 0, "activation"], "swish", r"unknown name 'swish'"),
    (["plant", "ts"], -1, r"plant\.ts: expected a positive number"),
    (["plant", "type"], "continuous", r"plant\.type: expected"),
    (["analysis", "method"], "magic", r"analysis\.method: expected one of"),
    (["analysis", "lyapunov_degree"], 3, r"even degree"),
    (["analysis", "box"], [[1, -1], [0, 1]], r"analysis\.box: each row"),
    (["states"], "q", r"states: expected a non-empty list"),
    (["bogus"], 1, r"problem: unknown entry bogus"),
    (["plant", "colour"], "red", r"plant: unknown entry colour"),
    (["controller", "layers", 1, "activation"], "relu", r"last layer is the affine output layer"),
    (["name"], DELETE, r"missing required entry 'name'"),
    (["analysis", "reductions"], {"newtn": False}, r"analysis\.reductions: unknown entry newtn; allowed: eliminate"),
    (["analysis", "reductions"], {"facial": 0}, r"analysis\.reductions\.facial: expected true or false, got 0"),
    (["analysis", "reductions"], ["newton"], r"analysis\.reductions: expected a mapping"),
    (["analysis", "sequential"], {"time_budget_s": -5}, r"analysis\.sequential\.time_budget_s: expected a positive"),
    (["analysis", "sequential"], {"bounds_box": [[-1, 1]]}, r"analysis\.sequential\.bounds_box: expected shape \(2, 2\)"),
    (["analysis", "sequential"], {"bounds_box": [[1, -1], [-1, 1]]}, r"bounds_box: each row must be \[lo, hi\]"),
    (["analysis", "sequential"], {"initial_P": [1, 0]}, r"analysis\.sequential\.initial_P: expected shape \(2, 2\)"),
    (["analysis", "sequential"], {"pairs_keep": 0}, r"analysis\.sequential\.pairs_keep: expected an integer >= 1, got 0"),
    (["analysis", "sequential"], {"ls_tol": -0.1}, r"analysis\.sequential\.ls_tol: expected a positive number, got -0.1"),
]


@pytest.mark.parametrize("path,value,pattern", CASES)
def test_malformed_entries(path, value, pattern):
    with pytest.raises(InputError, match=pattern):
        problem_from_dict(with_entry(MSD, path, value))


def test_explicit_plant_and_region():
    prob = problem_from_dict(EXPLICIT)
    assert prob.loop.n == 2 and len(prob.region) == 1 and prob.method == "local"


def test_reductions_and_time_budget_are_read():
    data = with_entry(with_entry(MSD, ["analysis", "reductions"], {"newton": False}), ["analysis", "sequential"],
                  {"time_budget_s": 30, "bounds_box": [[-2, 2], [-1, 1.5]], "initial_P": [[2, 0.5], [0.5, 1]],
                   "pairs_keep": 20, "ls_tol": 0.01})
    prob = problem_from_dict(data)
    seq = prob.settings.sequential
    assert seq.initial_P.tolist() == [[2.0, 0.5], [0.5, 1.0]]
    assert seq.pairs_keep == 20 and seq.ls_tol == 0.01
    assert prob.settings.reductions.to_dict() == {**Reductions().to_dict(), "newton": False}
    assert seq.time_budget_s == 30.0 and isinstance(seq.time_budget_s, float)
    lo, hi = seq.bounds_box
    assert lo.tolist() == [-2.0, -1.0] and hi.tolist() == [2.0, 1.5]


@pytest.mark.parametrize("path,value,pattern", [
    (["plant", "dynamics"], ["x1"], r"plant\.dynamics: expected a list of 2"),
    (["plant", "dynamics", 0], "x1 + y", r"unknown variable\(s\) y"),
    (["plant", "dynamics", 0], "log(x1)", r"unknown variable\(s\) log"),
    (["plant", "dynamics", 0], "__import__('os')", r"expected a polynomial expression"),
    (["analysis", "region", 0], "1/x1", r"cannot parse"),
])
def test_malformed_expressions(path, value, pattern):
    with pytest.raises(InputError, match=pattern):
        problem_from_dict(with_entry(EXPLICIT, path, value))


def test_not_an_equilibrium():
    from nnsos.errors import EquilibriumError
    from nnsos.models.semialgebraic import build_loop_sets

    bad = with_entry(EXPLICIT, ["controller", "layers", 0, "b"], [0.5])
    with pytest.raises(EquilibriumError, match="not an equilibrium"):
        build_loop_sets(problem_from_dict(bad).loop)


def test_ill_posed_implicit_network():
    from nnsos.errors import WellPosednessError

    with pytest.raises(WellPosednessError, match="well posed"):
        problem_from_dict(with_entry(MSD, ["plant", "ts"], 5.0))


@pytest.mark.parametrize("text", ["", "[unclosed", "just a string"])
def test_empty_or_invalid_yaml(tmp_path, text):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    with pytest.raises(InputError):
        load_problem(f)


def test_parse_polynomial_values():
    p = parse_polynomial("2*x^2 - 3*x*y + 1", ["x", "y"], "e")
    assert p.coefficient([2, 0]) == 2 and p.coefficient([1, 1]) == -3 and p.coefficient([0, 0]) == 1
