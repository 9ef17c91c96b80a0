"""One settings schema (issue 14, item 1): every key of a problem file is applied or rejected, and the README's
settings table, the loader, ``nnsos check`` and the methods all read the models of :mod:`nnsos.analysis.options`."""
from __future__ import annotations

import copy
import inspect
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from nnsos.analysis.multipliers import pair_batch
from nnsos.analysis.options import (GlobalOptions, IQCOptions, LocalOptions, ModelOptions, SequentialOptions, Settings,
                                    file_fields, options_model, settings_table_markdown)
from nnsos.analysis.reduced import sg_terms
from nnsos.analysis.reductions import Reductions
from nnsos.analysis.sequential_sdp import FAMILIES
from nnsos.errors import InputError
from nnsos.io.problem_file import ANALYSIS_KEYS, SECTION_MODELS, problem_from_dict
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import METHODS
from problem_docs import DELETE, EXPLICIT, MSD, REN, ROOT, with_entry

GHOST = [{"activation": "no_such_function", "input": [1.0, 0.0], "gain": [5.0, 5.0]}]  # the dropped key


INAPPLICABLE = [  # (base, path, value, message): entries the plant or controller type does not read
    (EXPLICIT, ("plant", "nonlinearities"), GHOST,
     r"^plant\.nonlinearities: applies only to plant\.type backward_euler; .*write the function into plant\.dynamics"),
    (EXPLICIT, ("plant", "ts"), 0.1, r"^plant\.ts: applies only to plant\.type backward_euler"),
    (EXPLICIT, ("plant", "A"), [[1, 0], [0, 1]], r"^plant\.A: applies only to plant\.type backward_euler"),
    (EXPLICIT, ("plant", "B"), [[0], [1]], r"^plant\.B: applies only to plant\.type backward_euler"),
    (MSD, ("plant", "dynamics"), ["q", "qdot"], r"^plant\.dynamics: applies only to plant\.type explicit; "
                                                r"a backward_euler plant is given by ts, A, B"),
    (MSD, ("plant", "input_saturation"), [-1, 1], r"^plant\.input_saturation: applies only to plant\.type explicit"),
    (MSD, ("plant", "saturation_form"), "relu_pair", r"^plant\.saturation_form: applies only to plant\.type explicit"),
    (MSD, ("inputs",), ["u"], r"^inputs: applies only to plant\.type explicit"),
    (with_entry(EXPLICIT, ("plant", "input_saturation"), DELETE), ("plant", "saturation_form"), "relu_pair",
     r"^plant\.saturation_form: applies only with plant\.input_saturation"),
    (EXPLICIT, ("controller", "activation"), "relu",
     r"^controller\.activation: applies only to controller\.file or controller\.csv_dir; with inline layers"),
    (EXPLICIT, ("controller", "architecture"), ["relu"], r"^controller\.architecture: applies only to "
                                                         r"controller\.state_dict"),
    (EXPLICIT, ("controller", "matrices"), {"A": [[0.5]]}, r"^controller\.matrices: applies only to controller\.type ren"),
    (EXPLICIT, ("controller", "activations"), ["relu"], r"^controller\.activations: applies only to controller\.type ren"),
    (EXPLICIT, ("controller", "type"), "feedforward", r"^controller\.type: expected 'ren' \(omit it"),
    (REN, ("controller", "activation"), "relu", r"^controller\.activation: applies only to controller\.file .*a REN"),
    (REN, ("controller", "layers"), EXPLICIT["controller"]["layers"], r"^controller: expected exactly one of layers"),
    (REN, ("plant", "input_saturation"), [-1, 1], r"^plant\.input_saturation: applies only with a feedforward controller"),
    (MSD, ("controller",), REN["controller"], r"^controller\.type: a REN controller needs plant\.type 'explicit'"),
]
UNKNOWN_NAMES = [
    (MSD, ("controller", "layers", 0, "activation"), "swish",
     r"^controller\.layers\[0\]\.activation: unknown name 'swish'; known: .*relu"),
    (MSD, ("plant", "nonlinearities", 0, "activation"), "sine",
     r"^plant\.nonlinearities\[0\]\.activation: unknown name 'sine'; known: .*tanh_approx"),
    (REN, ("controller", "activations"), ["tanh_approx", "gelu"], r"^controller\.activations\[1\]: unknown name 'gelu'"),
    (EXPLICIT, ("analysis", "sequential", "alphazero"), 0.1,
     r"^analysis\.sequential: unknown entry alphazero; allowed: .*alpha0"),
    (EXPLICIT, ("analysis", "lyapunov"), 4, r"^analysis: unknown entry lyapunov; allowed: .*lyapunov_degree"),
    (EXPLICIT, ("analysis", "reductions", "newtn"), False, r"^analysis\.reductions: unknown entry newtn"),
    (EXPLICIT, ("plant", "saturation_form"), "clip", r"^plant\.saturation_form: expected 'neuron' or 'relu_pair'"),
]
BAD_VALUES = [  # wrong types and out-of-bound values: (entry below analysis, value, message)
    (("sequential", "alpha0"), -1, r"^analysis\.sequential\.alpha0: expected a positive number, got -1$"),
    (("sequential", "max_iter"), 2.5, r"^analysis\.sequential\.max_iter: expected an integer, got 2\.5$"),
    (("sequential", "max_iter"), 0, r"^analysis\.sequential\.max_iter: expected an integer >= 1, got 0$"),
    (("sequential", "grow"), "yes", r"^analysis\.sequential\.grow: expected true or false, got 'yes'$"),
    (("sequential", "sigma_q"), "cubic", r"^analysis\.sequential\.sigma_q: expected one of 'quadratic', 'quartic'"),
    (("sequential", "families"), ["g_pairs", "nope"], r"^analysis\.sequential\.families: expected a list of g_times_q"),
    (("sequential", "families"), "g_pairs", r"^analysis\.sequential\.families: expected a list"),
    (("sequential", "lyapunov_degree"), 3, r"^analysis\.sequential\.lyapunov_degree: expected an even degree, got 3$"),
    (("sequential", "rel_tol"), "0.1", r"^analysis\.sequential\.rel_tol: expected a number, got '0\.1'$"),
    (("sequential", "time_budget_s"), float("inf"), r"^analysis\.sequential\.time_budget_s: expected a finite number"),
    (("sequential", "workers"), True, r"^analysis\.sequential\.workers: expected an integer, got True$"),
    (("sequential", "eq_degree"), -2, r"^analysis\.sequential\.eq_degree: expected a non-negative integer, got -2$"),
    (("sequential", "initial_P"), [[1, 0]], r"^analysis\.sequential\.initial_P: expected shape \(2, 2\)"),
    (("sequential",), False, r"^analysis\.sequential: expected a mapping, got bool"),
    (("steps",), 0, r"^analysis\.steps: expected an integer >= 1, got 0$"),
    (("samples",), True, r"^analysis\.samples: expected an integer, got True$"),
    (("seed",), -1, r"^analysis\.seed: expected a non-negative integer, got -1$"),
    (("lyapunov_degree",), 200, r"^analysis\.lyapunov_degree: expected an integer <= 100, got 200$"),
    (("lyapunov_degree",), 5, r"^analysis\.lyapunov_degree: expected an even degree, got 5$"),
    (("products",), "some", r"^analysis\.products: expected one of 'none', 'linear' or 'all', got 'some'$"),
    (("sublevel",), "golden", r"^analysis\.sublevel: expected one of 'fixed' or 'bisection'"),
    (("max_factors",), 0, r"^analysis\.max_factors: expected an integer >= 1, got 0$"),
    (("reductions", "newton"), "no", r"^analysis\.reductions\.newton: expected true or false, got 'no'$"),
    (("reductions",), ["newton"], r"^analysis\.reductions: expected a mapping"),
]


@pytest.mark.parametrize("base,path,value,message", INAPPLICABLE + UNKNOWN_NAMES)
def test_inapplicable_or_unknown_entries_are_rejected(base, path, value, message):
    problem_from_dict(copy.deepcopy(base))  # the base itself loads
    with pytest.raises(InputError, match=message):
        problem_from_dict(with_entry(base, path, value))


@pytest.mark.parametrize("path,value,message", BAD_VALUES)
def test_wrong_types_and_bounds_are_rejected(path, value, message):
    with pytest.raises(InputError, match=message):
        problem_from_dict(with_entry(EXPLICIT, ("analysis",) + path, value))


def test_description_must_be_text():
    with pytest.raises(InputError, match=r"^description: expected a string, got 5$"):
        problem_from_dict(with_entry(EXPLICIT, ("description",), 5))


def _cli_verify(tmp_path: Path, doc: dict) -> subprocess.CompletedProcess:
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(doc))
    return subprocess.run([sys.executable, "-m", "nnsos.cli", "verify", str(path), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("path,value,entry", [
    (("plant", "nonlinearities"), GHOST, "plant.nonlinearities"),  # the case: loaded without it, then GAS
    (("analysis", "sequential", "alpha_0"), 0.1, "analysis.sequential"),
    (("analysis", "sequential", "alpha0"), -1, "analysis.sequential.alpha0"),
])
def test_cli_exits_2_with_one_line_naming_the_entry(tmp_path, path, value, entry):
    res = _cli_verify(tmp_path, with_entry(with_entry(EXPLICIT, ("analysis", "method"), "global"), path, value))
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"nnsos: error: {entry}: "), res.stderr
    assert not (tmp_path / "out" / "result.json").exists()


def test_every_setting_of_a_file_is_applied():
    """Each key the loader accepts reaches the options the method runs with (non-default values, read back)."""
    flat = {"lyapunov_degree": 2, "products": "all", "samples": 500, "steps": 7, "seed": 3, "multiplier_degree": 6,
            "sublevel": "bisection", "bisection_steps": 11, "max_factors": 1, "bounds_box": [[-1.5, 1.5], [-1, 1]]}
    seq = {"alpha0": 0.05, "delta_alpha": 0.5, "rel_tol": 0.01, "max_iter": 4, "time_budget_s": 60, "lyapunov_degree": 4,
           "sigma_q": "quartic", "eq_degree": 2, "workers": 1, "grow": True, "families": list(FAMILIES + ("g_pairs",)),
           "pairs_keep": 5, "ls_tol": 0.02, "line_search": "paper", "pair_degree": 2, "cut_multipliers": "constant",
           "start": "iqc", "iqc_pairs": True, "bounds_box": [[-1, 1], [-0.5, 0.5]], "samples": 300, "steps": 9,
           "seed": 4}
    given_p = {"initial_P": [[2.0, 0.5], [0.5, 1.0]], "start": "linearisation", "iqc_pairs": False}  # the other start
    iqc = {"bounds_box": [[-2, 2], [-1, 1]], "logdet_steps": 2, "pairs": True, "samples": 200, "steps": 8, "seed": 5}
    assert set(flat) | {"method", "region", "box", "sequential", "iqc", "reductions"} == ANALYSIS_KEYS
    assert set(seq) | set(given_p) == set(file_fields(SECTION_MODELS["sequential"]))
    assert set(iqc) == set(file_fields(SECTION_MODELS["iqc"]))
    doc = with_entry(with_entry(EXPLICIT, ("analysis", "sequential"), seq), ("analysis", "reductions"), {"facial": False})
    doc = with_entry(doc, ("analysis", "iqc"), iqc)
    for key, value in flat.items():
        doc["analysis"][key] = value
    prob = problem_from_dict(doc)
    for method in METHODS:
        opts = prob.settings.for_method(method, prob.region, prob.box)
        own = {"sequential": {**seq, "initial_P": None}, "iqc": iqc}.get(method, flat)
        for key in file_fields(type(opts)):
            got = getattr(opts, key)
            if key == "bounds_box":
                got = np.column_stack(got).tolist()
            elif isinstance(got, (np.ndarray, tuple)):
                got = np.asarray(got).tolist()
            assert got == own[key], (method, key)
        if hasattr(opts, "reductions"):
            assert opts.reductions == Reductions(facial=False)
        assert "box" not in type(opts).model_fields or opts.box is not None
    assert len(prob.settings.for_method("local", prob.region).q) == 1
    doc["analysis"]["sequential"] = {**seq, **given_p}
    opts = problem_from_dict(doc).settings.for_method("sequential")
    assert np.asarray(opts.initial_P).tolist() == given_p["initial_P"] and opts.start == "linearisation"


def test_schema_defaults_are_the_methods_defaults():
    assert GlobalOptions().model_dump() == {"samples": 10_000, "steps": 10, "seed": 0, "lyapunov_degree": 4,
                                            "products": "linear"}
    local = LocalOptions()
    assert (local.lyapunov_degree, local.multiplier_degree, local.sublevel, local.samples, local.steps,
            local.bisection_steps, local.max_factors, local.seed, local.q, local.box) == \
        (4, 0, "fixed", 10_000, 30, 30, 2, 0, [], None)
    seq = SequentialOptions()
    assert (seq.alpha0, seq.delta_alpha, seq.rel_tol, seq.max_iter, seq.lyapunov_degree, seq.sigma_q, seq.eq_degree,
            seq.workers, seq.grow, seq.families, seq.samples, seq.steps, seq.seed) == \
        (0.1, 1.0, 1e-3, 15, 2, "quadratic", 0, 2, False, FAMILIES, 10_000, 30, 0)  # the paper's Algorithm 1
    assert all(getattr(seq, k) is None for k in ("time_budget_s", "pairs_keep", "ls_tol", "initial_P", "bounds_box"))
    # the builders' own defaults agree with the schema
    assert inspect.signature(pair_batch).parameters["which"].default == GlobalOptions().products
    assert inspect.signature(sg_terms).parameters["max_factors"].default == LocalOptions().max_factors
    build = inspect.signature(build_loop_sets).parameters
    assert {k: build[k].default for k in ModelOptions.model_fields} == ModelOptions().model_dump()
    assert build["eliminate"].default == Reductions().eliminate
    # the re-simulation of a result without recorded options uses its method's steps (reduced: 30, not 10)
    assert [options_model(m)().steps for m in METHODS] == [10, 30, 30, 30, 30, 30]
    assert [Settings().for_method(m).steps for m in METHODS] == [10, 30, 30, 30, 30, 30]


def test_settings_container():
    s = Settings.model_validate({"global": {"steps": 3}, "local": {"sublevel": "bisection"}})
    assert s.global_.steps == 3 and s.for_method("reduced").sublevel == "bisection"
    x = Polynomial.variables(1)[0]
    box = (np.array([-1.0]), np.array([1.0]))
    opts = s.updated(reductions={"newton": False}).for_method("local", [1.0 - x * x], box)
    assert opts.q[0] == 1.0 - x * x and opts.reductions == Reductions(newton=False) and opts.box[1].tolist() == [1.0]
    assert s.updated(sequential={"max_iter": 2}).sequential.max_iter == 2 and s.sequential.max_iter == 15
    with pytest.raises(InputError, match=r"^settings\.sequential\.alpha0: expected a positive number, got 0$"):
        s.updated(sequential={"alpha0": 0})
    with pytest.raises(InputError, match=r"^settings\.seq: unknown section"):
        s.updated(seq={})
    with pytest.raises(ValueError, match=r"local\.box is set through analysis\.box"):
        Settings(local=LocalOptions(box=box))
    with pytest.raises(InputError, match="unknown method"):
        options_model("magic")
    assert {options_model(m) for m in METHODS} == {GlobalOptions, LocalOptions, SequentialOptions, IQCOptions}


def test_recorded_options_are_json_and_complete():
    rec = SequentialOptions(initial_P=np.eye(2), bounds_box=([-1.0, -1.0], [1.0, 1.0])).record()
    assert rec["initial_P"] == [[1.0, 0.0], [0.0, 1.0]] and rec["bounds_box"] == [[-1.0, -1.0], [1.0, 1.0]]
    assert set(rec) == set(file_fields(SECTION_MODELS["sequential"])) and set(LocalOptions().record()) == set(file_fields(LocalOptions))


def test_readme_settings_table_is_the_schema():
    text = (ROOT / "README.md").read_text()
    found = re.search(r"<!-- settings table: generated by nnsos\.analysis\.options\.settings_table_markdown\(\) -->\n"
                      r"(.*?)\n<!-- end of settings table -->", text, re.S)
    assert found is not None, "README: settings table markers missing"
    assert found.group(1) == settings_table_markdown()
    for model in (GlobalOptions, LocalOptions, SequentialOptions):
        assert all(info.description for info in model.model_fields.values())


def test_network_files_read_only_their_own_entries(tmp_path):
    """An .npz with its own activations ignores controller.activation, a state dict has an architecture: rejected."""
    from nnsos.models.networks import FeedForward, Layer

    layers = MSD["controller"]["layers"]
    net = FeedForward([Layer.build("l0", layers[0]["W"], layers[0]["b"], "relu"),
                       Layer.build("l1", layers[1]["W"], layers[1]["b"], "identity")])
    net.to_npz(tmp_path / "own.npz")
    assert problem_from_dict(with_entry(MSD, ("controller",), {"file": "own.npz"}), tmp_path).loop.n == 2
    cases = [({"file": "own.npz", "activation": "relu"}, r"^controller\.activation: the \.npz file's own 'activations'"),
             ({"file": "own.npz", "activation": "swish"}, r"^controller\.activation: unknown name 'swish'; known: ")]
    torch = pytest.importorskip("torch")
    state = {"0.weight": torch.tensor(layers[0]["W"]), "0.bias": torch.tensor(layers[0]["b"]),
             "2.weight": torch.tensor(layers[1]["W"]), "2.bias": torch.tensor(layers[1]["b"])}
    torch.save(state, tmp_path / "net.pt")
    arch = ["linear", "relu", "linear"]
    assert problem_from_dict(with_entry(MSD, ("controller",), {"state_dict": "net.pt", "architecture": arch}), tmp_path)
    cases += [({"state_dict": "net.pt", "architecture": arch, "activation": "relu"},
               r"^controller\.activation: applies only to controller\.file or controller\.csv_dir"),
              ({"state_dict": "net.pt", "architecture": ["linear", "swish", "linear"]},
               r"^controller\.architecture\[1\]: unsupported layer type 'swish'; supported: ")]
    for ctrl, message in cases:
        with pytest.raises(InputError, match=message):
            problem_from_dict(with_entry(MSD, ("controller",), ctrl), tmp_path)
