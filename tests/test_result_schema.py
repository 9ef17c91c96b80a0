"""``result.json`` against its JSON Schema (``nnsos/report/result.schema.json``, shipped in the package).

Every built-in example's output is validated: the fast examples run for real (with their default method, and the
other methods on the small ones), the slow ones (``-m slow``) too, and in the default suite every example also runs
under a 1-byte memory budget (``NNSOS_MAX_MEMORY``), where the size guard refuses the first program (``too_large``)
and the example still writes its ``result.json``. The schema must also reject what it promises to reject: a bad
verdict, a missing key, a certificate on a refused result, a stability verdict its checks do not support.
"""
from __future__ import annotations

import copy
import functools
import json
from importlib import resources
from pathlib import Path

import pytest
from jsonschema import Draft202012Validator
from jsonschema.exceptions import best_match

from nnsos.analysis.options import file_fields, options_model
from nnsos.analysis.reductions import Reductions
from nnsos.examples import EXAMPLES, get_example, mpc_problem
from nnsos.examples.benchmarks import BenchmarkAreas
from nnsos.io.problem_file import load_problem
from nnsos.problem import METHODS, Problem, run_problem
from nnsos.report.writer import write_json
from nnsos.solvers.base import Status
from nnsos.sos import size

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = json.loads(resources.files("nnsos.report").joinpath("result.schema.json").read_text(encoding="utf-8"))
VALIDATOR = Draft202012Validator(SCHEMA)
SLOW = ("mpc", "pendulum_yin", "pendulum_yin_relu32", "pendulum_yin_leaky_relu32", "pendulum_lsnc",
        "path_tracking_lsnc")  # 1 to 15 minutes each (leaky_relu32 the longest)
FAST = tuple(name for name in EXAMPLES if name not in SLOW)
RUNS = [(name, None) for name in FAST] + [  # every method's own records on the small examples
    ("sat_lqr", "local"), ("sat_lqr", "reduced"), ("sat_lqr", "iqc"), ("sat1d", "global"),
    ("counterexample", "local-sdp-only")]


def validated(doc: dict) -> dict:
    """``doc`` after asserting that it satisfies the schema and records its method's options, all of them."""
    errors = sorted(VALIDATOR.iter_errors(doc), key=lambda e: list(e.absolute_path))
    assert not errors, "\n".join(f"{list(e.absolute_path)}: {e.message[:300]}" for e in errors[:10])
    assert set(doc["options"]) == set(file_fields(options_model(doc["method"])))
    return doc


def written(problem: Problem, method: str | None, out: Path) -> dict:
    """Run the problem as ``nnsos example`` does and read back the ``result.json`` it writes."""
    write_json(run_problem(problem, method), problem, out / "result.json")
    return json.loads((out / "result.json").read_text(encoding="utf-8"))


# ------------------------------------------------------------------ the schema itself
def test_schema_is_valid_draft_2020_12_and_matches_the_code():
    Draft202012Validator.check_schema(SCHEMA)
    defs = SCHEMA["$defs"]
    assert defs["method"]["enum"] == list(METHODS)
    assert defs["solver_status"]["enum"] == [s.value for s in Status] + ["too_large", "none"]
    assert list(defs["reductions"]["properties"]) == list(Reductions.names()) == defs["reductions"]["required"]
    assert set(FAST) | set(SLOW) == set(EXAMPLES) and len(EXAMPLES) == len(FAST) + len(SLOW)


# ------------------------------------------------------------------ real runs
@pytest.mark.parametrize("name,method", RUNS)
def test_fast_examples_write_valid_results(name, method, tmp_path):
    doc = validated(written(get_example(name), method, tmp_path))
    assert doc["source"] == {"example": name} and doc["method"] == (method or get_example(name).method)
    if doc["verdict"] != "not_certified":  # the schema requires what a verdict stands on; spot-check it here
        assert doc["checks"]["sound"] and doc["checks"]["simulation_violations"] == 0 and doc["certificate"]


@pytest.mark.parametrize("path,verdict", [("problems/msd.yaml", "GAS"), ("problems/ren_demo.yaml", "not_certified")])
def test_problem_files_write_valid_results(path, verdict, tmp_path):
    doc = validated(written(load_problem(ROOT / path), None, tmp_path))
    assert doc["verdict"] == verdict and doc["source"] == {"file": str((ROOT / path).resolve())}


def test_a_loop_built_in_python_writes_a_valid_result():
    import nnsos
    import sympy as sp

    x, u = sp.symbols("x u")
    loop = nnsos.Loop(nnsos.Plant.from_sympy([0.5 * x - 0.2 * sp.tanh(x) + 0.1 * u], [x], [u]),
                      nnsos.Controller.from_arrays([[[-1.0]], [[1.0]]], [[0.0], [0.0]], "tanh"), name="api_loop")
    doc = validated(json.loads(json.dumps(nnsos.verify(loop, "global").json)))
    assert doc["verdict"] == "GAS" and set(doc["source"]) == {"document"}


@pytest.mark.slow
@pytest.mark.parametrize("name", SLOW)
def test_slow_examples_write_valid_results(name, tmp_path):
    validated(written(get_example(name), None, tmp_path))


# ------------------------------------------------------------------ every example, refused by the size guard
def small_mpc(epochs: int = 300) -> functools.partial:
    """The MPC example on little data and training (the full training takes about a minute); with 300 epochs the
    linearisation has real eigenvalues, with 200 complex ones."""
    return functools.partial(mpc_problem, epochs=epochs, samples_grid=50, roa_grid=20)


@pytest.fixture
def one_byte(monkeypatch, tmp_path):
    """A 1-byte memory budget; the MPC example small (its stages cached in ``tmp_path``)."""
    monkeypatch.setenv(size.ENV_VAR, "1")
    monkeypatch.setenv("NNSOS_MPC_CACHE", str(tmp_path / "mpc-cache"))
    monkeypatch.setitem(EXAMPLES, "mpc", (EXAMPLES["mpc"][0], small_mpc()))


def refusal(name: str, out: Path) -> dict:
    """``result.json`` of an example whose first program the size guard refuses."""
    problem = get_example(name)
    if isinstance(problem.postprocess, BenchmarkAreas):  # the empirical region on a coarse lattice
        problem.postprocess.grid, problem.postprocess.steps = 12, 20
    doc = validated(written(problem, None, out))
    assert doc["verdict"] == "not_certified" and doc["solver_status"] == "too_large"
    assert doc["size"]["limit_bytes"] == 1 and doc["size"]["memory_bytes"] > 1
    assert all(other["verdict"] == "not_certified" for other in doc.get("comparison", {}).values())
    return doc


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_every_example_writes_a_valid_refusal(name, one_byte, tmp_path):
    refusal(name, tmp_path)


def test_mpc_with_complex_eigenvalues_writes_a_valid_refusal(one_byte, monkeypatch, tmp_path):
    monkeypatch.setitem(EXAMPLES, "mpc", (EXAMPLES["mpc"][0], small_mpc(epochs=200)))
    refusal("mpc", tmp_path)


# ------------------------------------------------------------------ the schema can fail
@pytest.fixture(scope="module")
def certified(tmp_path_factory) -> dict:
    return validated(written(get_example("msd"), None, tmp_path_factory.mktemp("msd")))


DROP = object()
NODE = ("certificate", "decrease", "constraints", 0, "expr")  # the root of msd's decrease identity (a sum)
BROKEN = {  # case: (changes {path: new value or DROP}, where the schema's best error must point)
    "unknown verdict": ({("verdict",): "probably_stable"}, ["verdict"]),
    "missing reason": ({("reason",): DROP}, []),
    "missing timing entry": ({("timing", "total_s"): DROP}, ["timing"]),
    "unknown method": ({("method",): "magic"}, ["method"]),
    "unknown solver status": ({("solver_status",): "fine"}, ["solver_status"]),
    "unknown top-level key": ({("verdict_reason",): "x"}, []),
    "not_certified with a certificate": ({("verdict",): "not_certified"}, []),
    "GAS from a local method": ({("method",): "local"}, ["method"]),
    "GAS with an unsound check": ({("checks", "sound"): False}, ["checks", "sound"]),
    "GAS with simulation violations": ({("checks", "simulation_violations"): 3}, ["checks", "simulation_violations"]),
    "GAS without its Lyapunov function": ({("lyapunov",): DROP}, []),
    "LAS without a region": ({("verdict",): "LAS", ("claim", "proves"): "LAS"}, []),
    "LAS claimed as GAS": ({("verdict",): "LAS", ("region",): {"vars": ["q", "qdot"], "exponents": [[2, 0]],
                                                              "coefficients": [1.0], "level": 1.0,
                                                              "set": "{x : p(x) <= level}"}}, ["claim", "proves"]),
    "too_large without its size": ({("solver_status",): "too_large"}, []),
    "coefficient as text": ({("lyapunov", "coefficients", 0): "1.5"}, ["lyapunov", "coefficients", 0]),
    "negative exponent": ({("lyapunov", "exponents", 0, 0): -1}, ["lyapunov", "exponents", 0, 0]),
    "unknown certificate format": ({("certificate", "decrease", "format"): "v0"}, ["certificate", "decrease"]),
    "unknown tree node": ({NODE + ("op",): "magic"}, ["certificate", "decrease"]),
    "tree node with a stray key": ({NODE + ("poly",): {}}, ["certificate", "decrease"]),
    "certificate without its loop": ({("certificate", "decrease", "loop"): DROP}, ["certificate", "decrease"]),
    "non-finite number as other text": ({("checks", "residual_max"): "huge"}, ["checks", "residual_max"]),
    "unknown source": ({("source",): {"url": "http://x"}}, ["source"]),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_schema_rejects(case, certified):
    changes, where = BROKEN[case]
    doc = copy.deepcopy(certified)
    for path, value in changes.items():
        node = doc
        for key in path[:-1]:
            node = node[key]
        if value is DROP:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    error = best_match(VALIDATOR.iter_errors(doc))
    assert error is not None, f"{case}: accepted"
    assert list(error.absolute_path)[: len(where)] == where, (case, list(error.absolute_path), error.message)


def test_refusals_may_carry_no_certificate(certified):
    refused = {k: v for k, v in certified.items() if k not in ("lyapunov", "certificate")}
    refused.update(verdict="not_certified", reason="refused", solver_status="too_large",
                   size={"monomials": 10 ** 9, "max_monomials": 10 ** 6})
    validated(refused)
    assert not VALIDATOR.is_valid({**refused, "lyapunov": certified["lyapunov"]})
    assert not VALIDATOR.is_valid({**refused, "size": {"monomials": 10 ** 9}})
