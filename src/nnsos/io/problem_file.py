"""YAML problem files: loading and validation.

Every error names the offending entry (``controller.layers[1].W``) and what was expected versus given, and
is an :class:`~nnsos.errors.InputError`, which the command line reports in one line with exit code 2.
The format is documented in the README ("Problem files"); ``load_problem`` is its reference.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nnsos.errors import InputError
from nnsos.models.activations import make_activation
from nnsos.models.builders import Controller, Layer, backward_euler_loop, feedforward_loop, ren_loop
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import METHODS, Problem

TOP_KEYS = {"name", "description", "states", "inputs", "plant", "controller", "analysis"}
PLANT_KEYS = {"type", "dynamics", "input_saturation", "saturation_form", "ts", "A", "B", "nonlinearities"}
CONTROLLER_KEYS = {"type", "layers", "file", "state_dict", "architecture", "matrices", "activations"}
ANALYSIS_KEYS = {"method", "lyapunov_degree", "products", "samples", "steps", "region", "box", "multiplier_degree",
                 "sublevel", "bisection_steps", "seed"}
_EXPR_OK = re.compile(r"^[\w\s.+\-*/^()]*$")


def _require(mapping: dict, key: str, where: str) -> Any:
    if key not in mapping:
        raise InputError(f"{where}: missing required entry '{key}'")
    return mapping[key]


def _check_keys(mapping: Any, allowed: set[str], where: str) -> dict:
    if not isinstance(mapping, dict):
        raise InputError(f"{where}: expected a mapping, got {type(mapping).__name__}")
    unknown = sorted(set(mapping) - allowed)
    if unknown:
        raise InputError(f"{where}: unknown entr{'y' if len(unknown) == 1 else 'ies'} {', '.join(map(str, unknown))}; "
                         f"allowed: {', '.join(sorted(allowed))}")
    return mapping


def _matrix(value: Any, where: str, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{where}: expected a numeric matrix, got {value!r:.60}") from None
    if arr.ndim == 1 and shape is not None and len(shape) == 2:
        arr = arr.reshape(1, -1) if shape[0] == 1 else arr.reshape(-1, 1) if shape[1] == 1 else arr
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where}: contains NaN or infinite entries")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            exp = tuple("any" if s is None else s for s in shape)
            raise InputError(f"{where}: expected shape {exp}, got {arr.shape}")
    return arr


def parse_polynomial(text: Any, names: list[str], where: str) -> Polynomial:
    """Parse a polynomial expression in the given variable names (sympy, once, outside any hot loop)."""
    import sympy

    if isinstance(text, (int, float)) and not isinstance(text, bool):
        return Polynomial.constant(len(names), float(text))
    if not isinstance(text, str) or not text.strip() or not _EXPR_OK.match(text):
        raise InputError(f"{where}: expected a polynomial expression string, got {text!r}")
    symbols = {n: sympy.Symbol(n) for n in names}
    try:
        expr = sympy.parse_expr(text.replace("^", "**"), local_dict=symbols, evaluate=True)
        poly = sympy.Poly(sympy.expand(expr), *symbols.values())
    except Exception as exc:  # noqa: BLE001 - sympy raises many types for malformed text
        raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} ({type(exc).__name__})") from None
    unknown = sorted(str(s) for s in expr.free_symbols if str(s) not in symbols)
    if unknown:
        raise InputError(f"{where}: unknown variable(s) {', '.join(unknown)} in {text!r}; known: {', '.join(names)}")
    terms = poly.terms()
    exps = np.array([t[0] for t in terms], dtype=np.int64).reshape(-1, len(names))
    coefs = np.array([float(t[1]) for t in terms])
    return Polynomial.from_terms(exps, coefs, nvars=len(names))


def _names(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v.isidentifier() for v in value):
        raise InputError(f"{where}: expected a non-empty list of identifiers, got {value!r}")
    if len(set(value)) != len(value):
        raise InputError(f"{where}: names must be distinct, got {value!r}")
    return value


def _activation_list(spec: Any, count: int, where: str) -> list:
    if isinstance(spec, list):
        if len(spec) != count:
            raise InputError(f"{where}: expected {count} activations (one per neuron), got {len(spec)}")
        return [make_activation(s) for s in spec]
    act = make_activation(spec)
    return [act] * count


def _controller(spec: dict, n_in: int, base: Path) -> Controller:
    _check_keys(spec, CONTROLLER_KEYS, "controller")
    if "layers" in spec:
        layers = spec["layers"]
        if not isinstance(layers, list) or not layers:
            raise InputError("controller.layers: expected a non-empty list of layers")
        hidden, prev = [], n_in
        for i, lay in enumerate(layers):
            where = f"controller.layers[{i}]"
            _check_keys(lay, {"W", "b", "activation"}, where)
            w = _matrix(_require(lay, "W", where), f"{where}.W", (None, prev))
            b = _matrix(lay.get("b", np.zeros(w.shape[0])), f"{where}.b", (w.shape[0],))
            if i == len(layers) - 1:
                if lay.get("activation", "identity") not in ("identity", "linear"):
                    raise InputError(f"{where}.activation: the last layer is the affine output layer; expected "
                                     f"'identity', got {lay.get('activation')!r} (add an identity layer after it)")
                return Controller(hidden, w, b)
            hidden.append(Layer(w, b, _activation_list(_require(lay, "activation", where), w.shape[0], f"{where}.activation")))
            prev = w.shape[0]
    raise InputError("controller: expected 'layers' (inline weights)")


def load_problem(path: str | Path) -> Problem:
    """Load and validate a YAML problem file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"problem file {str(path)!r} not found")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InputError(f"{path.name}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if data is None:
        raise InputError(f"{path.name}: the file is empty")
    problem = problem_from_dict(data, path.parent)
    problem.source = {"file": str(path.resolve())}
    return problem


def problem_from_dict(data: Any, base: Path = Path(".")) -> Problem:
    """Validate a parsed problem mapping and build the :class:`Problem`."""
    _check_keys(data, TOP_KEYS, "problem")
    name = _require(data, "name", "problem")
    if not isinstance(name, str) or not re.fullmatch(r"[\w.-]+", name):
        raise InputError(f"name: expected a file-name-safe string, got {name!r}")
    states = _names(_require(data, "states", "problem"), "states")
    n = len(states)
    plant = _check_keys(_require(data, "plant", "problem"), PLANT_KEYS, "plant")
    ptype = plant.get("type", "explicit")
    ctrl_spec = _require(data, "controller", "problem")
    ctrl = _controller(ctrl_spec, n, base)
    if ptype == "explicit":
        inputs = _names(data.get("inputs", ["u"]), "inputs")
        if ctrl.n_out != len(inputs):
            raise InputError(f"controller: output layer has {ctrl.n_out} outputs, expected {len(inputs)} (inputs {inputs})")
        dyn = _require(plant, "dynamics", "plant")
        if not isinstance(dyn, list) or len(dyn) != n:
            raise InputError(f"plant.dynamics: expected a list of {n} expressions (one per state), got {dyn!r:.80}")
        f = [parse_polynomial(e, states + inputs, f"plant.dynamics[{i}]") for i, e in enumerate(dyn)]
        sat = plant.get("input_saturation")
        if sat is not None:
            sat = tuple(_matrix(sat, "plant.input_saturation", (2,)))
        loop = feedforward_loop(f, ctrl, states, sat, plant.get("saturation_form", "neuron"), name)
    elif ptype == "backward_euler":
        ts = _require(plant, "ts", "plant")
        if not isinstance(ts, (int, float)) or isinstance(ts, bool) or not ts > 0:
            raise InputError(f"plant.ts: expected a positive number, got {ts!r}")
        a = _matrix(_require(plant, "A", "plant"), "plant.A", (n, n))
        b = _matrix(_require(plant, "B", "plant"), "plant.B", (n, ctrl.n_out))
        nls = []
        for k, item in enumerate(plant.get("nonlinearities", []) or []):
            where = f"plant.nonlinearities[{k}]"
            _check_keys(item, {"activation", "input", "gain"}, where)
            nls.append((make_activation(_require(item, "activation", where)),
                        _matrix(_require(item, "input", where), f"{where}.input", (n,)),
                        _matrix(_require(item, "gain", where), f"{where}.gain", (n,))))
        loop = backward_euler_loop(a, b, float(ts), ctrl, nls, states, name)
    else:
        raise InputError(f"plant.type: expected 'explicit' or 'backward_euler', got {ptype!r}")
    return _with_analysis(name, data.get("description", ""), loop, data.get("analysis", {}) or {}, states)


def _with_analysis(name: str, description: str, loop, spec: Any, states: list[str]) -> Problem:
    _check_keys(spec, ANALYSIS_KEYS, "analysis")
    method = spec.get("method", "global")
    if method not in METHODS:
        raise InputError(f"analysis.method: expected one of {', '.join(METHODS)}, got {method!r}")
    region = [parse_polynomial(q, states, f"analysis.region[{i}]") for i, q in enumerate(spec.get("region", []) or [])]
    box = None
    if "box" in spec:
        arr = _matrix(spec["box"], "analysis.box", (len(states), 2))
        if np.any(arr[:, 0] >= arr[:, 1]):
            raise InputError("analysis.box: each row must be [lo, hi] with lo < hi")
        box = (arr[:, 0], arr[:, 1])
    glob = {k: spec[k] for k in ("lyapunov_degree", "products", "samples", "steps", "seed") if k in spec}
    local = {k: spec[k] for k in ("lyapunov_degree", "multiplier_degree", "sublevel", "samples", "steps",
                                  "bisection_steps", "seed") if k in spec}
    for key in ("lyapunov_degree", "samples", "steps", "multiplier_degree", "bisection_steps", "seed"):
        if key in spec and (not isinstance(spec[key], int) or isinstance(spec[key], bool) or spec[key] < 0):
            raise InputError(f"analysis.{key}: expected a non-negative integer, got {spec[key]!r}")
    if "lyapunov_degree" in spec and spec["lyapunov_degree"] % 2:
        raise InputError(f"analysis.lyapunov_degree: expected an even degree, got {spec['lyapunov_degree']}")
    return Problem(name, loop, method, region, box, {"global": glob, "local": local}, str(description))
