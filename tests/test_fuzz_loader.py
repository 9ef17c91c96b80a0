"""Property-based fuzzing of the problem-file loader: bad input is an ``InputError``, never a crash.

Random mutations of valid problem mappings (the paper's mass-spring-damper file and a small explicit plant):
dropped keys, wrong types, random strings, wrong-shaped matrices, NaN/inf and huge numbers, extra keys, and
random or corrupted YAML text. Loading must either succeed or raise :class:`~nnsos.errors.InputError`.

``NNSOS_FUZZ_EXAMPLES`` sets the example count of the default-suite test (100 when unset, well under a
minute); ``make fuzz`` runs the ``fuzz``-marked test with 10,000 examples.
"""
from __future__ import annotations

import copy
import os
import random
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nnsos.errors import InputError
from nnsos.io.problem_file import load_problem, problem_from_dict
from nnsos.models.activations import ACTIVATIONS
from problem_docs import EXPLICIT, MSD, with_entry

BASES = [MSD, EXPLICIT]
ENV_EXAMPLES = os.environ.get("NNSOS_FUZZ_EXAMPLES")
CI_EXAMPLES = int(ENV_EXAMPLES or 100)
FUZZ_EXAMPLES = int(ENV_EXAMPLES or 10_000)
FUZZ_SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

NUMBERS = st.one_of(
    st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 5e-324, 10**400, -(10**30), 0, 1]))
TEXT = st.one_of(
    st.text(max_size=20),
    st.sampled_from(["", " ", "relu", "identity", "tanh_approx", "softplus_approx", "global", "local", "explicit",
                     "backward_euler", "x1 +", "x1^-1", "q*qdot", "qdot^3 - 1e308*q", "1/0", "x1**2", "nan", "inf",
                     "u*u", "(x1", "x1 x2", "__class__", "1e999", "lambda: 0", "-x2", "0"]))
MATRICES = st.one_of(
    st.lists(NUMBERS, max_size=4),
    st.lists(st.lists(NUMBERS, min_size=0, max_size=4), max_size=4),
    st.lists(st.lists(st.lists(NUMBERS, max_size=2), max_size=2), max_size=2))
ACTIVATION_SPECS = st.fixed_dictionaries(
    {"name": st.one_of(st.sampled_from(sorted(ACTIVATIONS)), TEXT, st.none(), st.lists(NUMBERS, max_size=2))},
    optional={k: st.one_of(NUMBERS, TEXT, st.lists(NUMBERS, max_size=2))
              for k in ("c_sp", "c_tanh", "slope", "lo", "hi", "x")})
PATHS = st.one_of(TEXT, st.sampled_from(["README.md", "problems", "problems/msd.yaml", "pyproject.toml", ".", "",
                                           "x" * 300, "a\x00b", "../" * 40, "/dev/null", "/proc/self/status"]))
CONTROLLER_FILES = st.builds(lambda key, path, extra: {key: path, **extra},
                             st.sampled_from(["file", "csv_dir", "state_dict"]), PATHS,
                             st.dictionaries(st.sampled_from(["activation", "architecture"]),
                                             st.one_of(TEXT, ACTIVATION_SPECS, st.lists(NUMBERS, max_size=3)), max_size=2))
VALUES = st.one_of(st.none(), st.booleans(), NUMBERS, TEXT, MATRICES, ACTIVATION_SPECS,
                   st.lists(ACTIVATION_SPECS, max_size=3), CONTROLLER_FILES, st.lists(TEXT, max_size=3),
                   st.dictionaries(TEXT, st.one_of(NUMBERS, TEXT), max_size=3))
YAML_SNIPPETS = ["&a [*a]", "!!set {1, 2}", "2001-12-14", ".inf", "-.inf", ".nan", "~", "!!binary aGk=", "[" * 300,
                 "{a: " * 200, "!!python/name:os.system", "? [1, 2]\n: 3", "<<: {x: 1}", "\t", "'", "\"\\x\"", "0x1F",
                 "1e999", "1_000", "0o17", "- - - -", "yes", "*undefined"]
OPS = ("replace", "delete", "add", "reshape", "wrap")
KNOWN_KEYS = sorted({"name", "states", "inputs", "plant", "controller", "analysis", "type", "dynamics", "ts", "A", "B",
                     "nonlinearities", "input", "gain", "activation", "layers", "W", "b", "method", "region", "box",
                     "lyapunov_degree", "input_saturation", "saturation_form", "sublevel", "seed", "file", "csv_dir",
                     "state_dict", "architecture"})


def _paths(node, prefix: tuple = ()) -> list[tuple]:
    """Paths to every entry of a nested document (depth first)."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    out: list[tuple] = []
    for k, v in items:
        out += [prefix + (k,)] + _paths(v, prefix + (k,))
    return out


@st.composite
def mutated(draw) -> object:
    """A valid base problem with 1-4 random mutations at random entries (the whole document last, rarely)."""
    doc = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 4))):
        path = draw(st.sampled_from(_paths(doc) + [()]))
        holder = doc
        for k in path[:-1]:
            holder = holder[k]
        node = holder[path[-1]] if path else doc
        op = draw(st.sampled_from(OPS))
        if op == "add" and isinstance(node, dict):
            node[draw(st.one_of(st.sampled_from(KNOWN_KEYS), TEXT))] = draw(VALUES)
            continue
        if op == "add" and isinstance(node, list):
            node.append(draw(VALUES))
            continue
        if op == "delete" and path:
            del holder[path[-1]]
            continue
        if op == "reshape" and isinstance(node, list) and node:
            flat = [x for r in node for x in (r if isinstance(r, list) else [r])]
            new = draw(st.sampled_from([[r[:-1] if isinstance(r, list) else [r, r] for r in node], node[:-1],
                                        node + node[:1], [node], flat]))
        elif op == "wrap":
            new = draw(st.sampled_from([[node], {"value": node}, str(node)]))
        else:
            new = draw(VALUES)
        if path:
            holder[path[-1]] = new
        else:
            doc = new
    return doc


@st.composite
def yaml_text(draw) -> str:
    """Random YAML-ish text, or the dump of a (mutated) problem with a random slice replaced."""
    if draw(st.booleans()):
        return draw(st.text(alphabet="{}[]:,-#!&*|>'\"\n \t.e+0123456789abqxuWnAB_", max_size=200))
    text = yaml.safe_dump(draw(mutated()) if draw(st.booleans()) else draw(st.sampled_from(BASES)))
    i = draw(st.integers(0, len(text)))
    j = draw(st.integers(i, min(len(text), i + 20)))
    return text[:i] + draw(st.one_of(st.text(max_size=10), st.sampled_from(YAML_SNIPPETS))) + text[j:]


def assert_clean(load, arg) -> None:
    """Loading succeeds or raises a non-empty InputError; anything else propagates and fails the test."""
    try:
        load(arg)
    except InputError as exc:
        assert str(exc).strip(), f"empty InputError message for {arg!r:.200}"


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _load_text(text: str, where: Path) -> None:
    path = where / "problem.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    assert_clean(load_problem, path)


def test_bases_are_valid():
    for base in BASES:
        problem_from_dict(copy.deepcopy(base))


@settings(max_examples=CI_EXAMPLES, **FUZZ_SETTINGS)
@given(doc=mutated())
def test_fuzz_problem_from_dict(doc):
    assert_clean(problem_from_dict, doc)


@settings(max_examples=max(10, CI_EXAMPLES // 2), **FUZZ_SETTINGS)
@given(text=yaml_text())
def test_fuzz_load_problem_file(text, fuzz_dir):
    _load_text(text, fuzz_dir)


@pytest.mark.fuzz
@pytest.mark.skipif(ENV_EXAMPLES is None, reason="set NNSOS_FUZZ_EXAMPLES (make fuzz) for the long fuzz run")
@settings(max_examples=FUZZ_EXAMPLES, **FUZZ_SETTINGS)
@given(case=st.one_of(mutated(), yaml_text()))
def test_fuzz_loader_many(case, fuzz_dir):
    if isinstance(case, str):
        _load_text(case, fuzz_dir)
    else:
        assert_clean(problem_from_dict, case)


# loader bugs found by the fuzz and by probing around it: each used to escape as TypeError, OverflowError,
# PolynomialInvariantError, RecursionError, BadZipFile, OSError, to hang (x^9^9^9), or to evaluate attribute access
REGRESSIONS = [
    (EXPLICIT, ("analysis", "region"), True, "analysis.region: expected a list"),
    (MSD, ("plant", "nonlinearities"), True, "plant.nonlinearities: expected a list"),
    (MSD, ("controller", "layers", 0, "W"), [[10**400, 1.0], [1.0, 1.0]], "expected a numeric matrix"),
    (MSD, ("plant", "ts"), 10**400, "plant.ts: expected a positive number"),
    (EXPLICIT, ("plant", "dynamics", 0), float("inf"), "expected a finite number"),
    (EXPLICIT, ("analysis", "region", 0), 10**400, "expected a finite number"),
    (EXPLICIT, ("plant", "dynamics", 0), "1e308*1e308*x1", "overflow to infinity"),
    (EXPLICIT, ("plant", "dynamics", 0), "x1^9^9^9", "powers must be integer literals"),
    (EXPLICIT, ("plant", "dynamics", 0), "x1^99999999999999999999", "powers must be integer literals"),
    (EXPLICIT, ("plant", "dynamics", 0), "((x1+x2+u)^50)^50", "expands beyond degree"),
    (EXPLICIT, ("plant", "dynamics", 0), "I*x1", "unknown variable"),
    (EXPLICIT, ("plant", "dynamics", 0), "x1.__class__", "expected a polynomial expression"),
    (EXPLICIT, ("inputs",), ["x1"], "inputs: names must differ from the states"),
    (MSD, ("controller", "layers", 0, "activation"), {"name": [1]}, "string 'name'"),
    (MSD, ("controller", "layers", 0, "activation"), ["relu", {"name": {"a": 1}}], "string 'name'"),
    (MSD, ("plant", "nonlinearities", 0, "activation"), {"name": None}, "string 'name'"),
    (MSD, ("controller",), {"file": "x" * 5000}, "not found"),
    (MSD, ("controller",), {"file": "README.md", "activation": {"name": [1]}}, "string 'name'"),
    (MSD, ("name",), "..", "file-name-safe"),
]


@pytest.mark.parametrize("base,path,value,message", REGRESSIONS)
def test_loader_regressions(base, path, value, message):
    with pytest.raises(InputError, match=re.escape(message)):
        problem_from_dict(with_entry(base, path, value))


@pytest.mark.parametrize("text,message", [("[" * 5000, "nested too deeply"), ("{a: " * 3000, "nested too deeply"),
                                          ("{1: 2, foo: 3}", "unknown entries 1, foo")])
def test_yaml_regressions(tmp_path, text, message):
    (tmp_path / "p.yaml").write_text(text)
    with pytest.raises(InputError, match=re.escape(message)):
        load_problem(tmp_path / "p.yaml")


def test_corrupt_controller_archive(tmp_path):
    (tmp_path / "net.npz").write_bytes(b"PK\x03\x04 not really a zip archive")
    doc = with_entry(MSD, ("controller",), {"file": "net.npz", "activation": "relu"})
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match="controller.file: cannot read"):
        load_problem(tmp_path / "p.yaml")


def _bad_files(count: int, seed: int = 7) -> list[str]:
    """Deterministic invalid problem texts (checked to fail loading in-process first)."""
    rng, out = random.Random(seed), []
    while len(out) < count:
        doc = _mutate_plain(rng)
        try:
            problem_from_dict(doc)
        except InputError:
            out.append(yaml.safe_dump(doc))
    return out


def _mutate_plain(rng: random.Random) -> object:
    doc = copy.deepcopy(rng.choice(BASES))
    node = doc
    while True:
        key = rng.choice(sorted(node, key=str) if isinstance(node, dict) else range(len(node)))
        child = node[key]
        if not isinstance(child, (dict, list)) or not child or rng.random() < 0.3:
            node[key] = rng.choice([None, "???", [[1.0, 2.0, 3.0]], float("nan"), 1e308, {"x": 1}, -1, [], True])
            return doc
        node = child


def test_cli_bad_files_exit_2_one_line(tmp_path):
    for i, text in enumerate(_bad_files(5)):
        path = tmp_path / f"bad{i}.yaml"
        path.write_text(text)
        res = subprocess.run([sys.executable, "-m", "nnsos.cli", "verify", str(path), "--out", str(tmp_path / "o")],
                             capture_output=True, text=True)
        assert res.returncode == 2, (text, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
        assert lines[0].startswith("nnsos: error:"), lines[0]
