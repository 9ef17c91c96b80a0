"""YAML problem files: loading and validation.

Every error names the offending entry (``controller.layers[1].W``) and what was expected versus given, and
is an :class:`~nnsos.errors.InputError`, which the command line reports in one line with exit code 2.
The format is documented in the README ("Problem files"); ``load_problem`` is its reference.
"""
from __future__ import annotations

import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from nnsos.errors import InputError, NNSOSError
from nnsos.io.documents import load_document
from nnsos.models.activations import make_activation
from nnsos.models.builders import backward_euler_loop, feedforward_loop, ren_loop
from nnsos.analysis.reductions import Reductions
from nnsos.models.networks import FeedForward, Layer
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import METHODS, Problem

TOP_KEYS = {"name", "description", "states", "inputs", "plant", "controller", "analysis"}
PLANT_KEYS = {"type", "dynamics", "input_saturation", "saturation_form", "ts", "A", "B", "nonlinearities"}
CONTROLLER_KEYS = {"layers", "file", "csv_dir", "state_dict", "architecture", "activation", "type", "matrices",
                   "activations"}
ANALYSIS_KEYS = {"method", "lyapunov_degree", "products", "samples", "steps", "region", "box", "multiplier_degree",
                 "sublevel", "bisection_steps", "seed", "sequential", "reductions"}
SEQUENTIAL_KEYS = {"alpha0": float, "delta_alpha": float, "rel_tol": float, "max_iter": int, "lyapunov_degree": int,
                   "sigma_q": str, "eq_degree": int, "workers": int, "samples": int, "steps": int, "seed": int,
                   "grow": bool, "families": list, "time_budget_s": float, "bounds_box": np.ndarray,
                   "pairs_keep": int, "ls_tol": float, "initial_P": np.ndarray}
_EXPR_OK = re.compile(r"^[\w\s.+\-*/^()]*$")
_TOKEN = re.compile(r"\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?|[^\W\d]\w*|\*\*|[-+*/^()]")
MAX_DEGREE = 100  # of any expression in a problem file
MAX_TERMS = 100_000  # of its expansion


def _require(mapping: dict, key: str, where: str) -> Any:
    if key not in mapping:
        raise InputError(f"{where}: missing required entry '{key}'")
    return mapping[key]


def _check_keys(mapping: Any, allowed: set[str], where: str) -> dict:
    if not isinstance(mapping, dict):
        raise InputError(f"{where}: expected a mapping, got {type(mapping).__name__}")
    unknown = sorted(map(str, set(mapping) - allowed))
    if unknown:
        raise InputError(f"{where}: unknown entr{'y' if len(unknown) == 1 else 'ies'} {', '.join(map(str, unknown))}; "
                         f"allowed: {', '.join(sorted(allowed))}")
    return mapping


def _matrix(value: Any, where: str, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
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
        try:
            value = float(text)
        except OverflowError:
            value = float("inf")
        if not np.isfinite(value):
            raise InputError(f"{where}: expected a finite number, got {text!r:.60}")
        return Polynomial.constant(len(names), value)
    if not isinstance(text, str) or not text.strip() or not _EXPR_OK.match(text):
        raise InputError(f"{where}: expected a polynomial expression string, got {text!r}")
    tokens = _TOKEN.findall(text)
    if "".join(tokens) != "".join(text.split()):
        raise InputError(f"{where}: expected a polynomial expression string, got {text!r}")
    unknown = sorted({t for t in tokens if t[0].isalpha() or t[0] == "_"} - set(names))
    if unknown:
        raise InputError(f"{where}: unknown variable(s) {', '.join(unknown)} in {text!r}; known: {', '.join(names)}")
    symbols = {n: sympy.Symbol(n) for n in names}
    try:
        unevaluated = sympy.parse_expr(text.replace("^", "**"), local_dict=symbols, evaluate=False)
        _expansion_guard(unevaluated, text, names, where)
        expr = sympy.parse_expr(text.replace("^", "**"), local_dict=symbols, evaluate=True)
        poly = sympy.Poly(sympy.expand(expr), *symbols.values())
        terms = poly.terms()
        coefs = np.array([float(t[1]) for t in terms])
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - sympy raises many types for malformed text
        raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} ({type(exc).__name__})") from None
    if not np.all(np.isfinite(coefs)):
        raise InputError(f"{where}: coefficients of {text!r} overflow to infinity")
    exps = np.array([t[0] for t in terms], dtype=np.int64).reshape(-1, len(names))
    return Polynomial.from_terms(exps, coefs, nvars=len(names))


def _expansion_guard(expr: Any, text: str, names: list[str], where: str) -> None:
    """Refuse, before expanding, powers that are not integer literals of at most ``MAX_DEGREE`` and expressions
    whose expansion could exceed degree ``MAX_DEGREE`` or ``MAX_TERMS`` terms (``x^9^9^9`` would never finish)."""
    import math

    import sympy

    def walk(e) -> tuple[int, int]:  # (degree bound, term-count bound)
        if e.is_Symbol:
            return 1, 1
        if e.is_Number:
            return 0, 1
        if e.is_Add or e.is_Mul:
            parts = [walk(a) for a in e.args]
            deg = max(d for d, _ in parts) if e.is_Add else sum(d for d, _ in parts)
            terms = sum(t for _, t in parts) if e.is_Add else math.prod(t for _, t in parts)
        elif e.is_Pow and isinstance(e.exp, sympy.Integer) and abs(int(e.exp)) <= MAX_DEGREE:
            (d, t), k = walk(e.base), int(e.exp)
            if d > 0 and k < 0:
                raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} (negative power)")
            deg, terms = d * abs(k), math.comb(abs(k) + t - 1, abs(k)) if d else 1
        elif e.is_Pow:
            raise InputError(f"{where}: powers must be integer literals of at most {MAX_DEGREE}, "
                             f"got {str(e.exp)!r} in {text!r}")
        else:
            raise InputError(f"{where}: cannot parse {text!r} as a polynomial in {', '.join(names)} ({type(e).__name__})")
        if deg > MAX_DEGREE or terms > MAX_TERMS:
            raise InputError(f"{where}: {text!r} expands beyond degree {MAX_DEGREE} or {MAX_TERMS} terms")
        return deg, terms

    walk(expr)


def _names(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v.isidentifier() for v in value):
        raise InputError(f"{where}: expected a non-empty list of identifiers, got {value!r}")
    if len(set(value)) != len(value):
        raise InputError(f"{where}: names must be distinct, got {value!r}")
    return value


def _activation(spec: Any, where: str):
    if isinstance(spec, dict) and not isinstance(spec.get("name"), str):
        raise InputError(f"{where}: expected a name or a mapping with a string 'name', got {spec!r:.80}")
    return make_activation(spec)


def _activation_list(spec: Any, count: int, where: str) -> list:
    if isinstance(spec, list):
        if len(spec) != count:
            raise InputError(f"{where}: expected {count} activations (one per neuron), got {len(spec)}")
        return [_activation(s, f"{where}[{i}]") for i, s in enumerate(spec)]
    act = _activation(spec, where)
    return [act] * count


def _controller(spec: dict, n_in: int, base: Path) -> FeedForward:
    """The controller network: inline ``layers``, an ``.npz`` ``file``, a ``csv_dir`` or a torch ``state_dict``."""
    _check_keys(spec, CONTROLLER_KEYS, "controller")
    sources = [k for k in ("layers", "file", "csv_dir", "state_dict") if k in spec]
    if len(sources) != 1:
        raise InputError(f"controller: expected exactly one of layers, file, csv_dir, state_dict; got {sources or 'none'}")
    if "layers" not in spec:
        path = base / str(spec[sources[0]])
        try:
            found = path.exists()
        except (OSError, ValueError):  # name too long, embedded null byte
            found = False
        if not found:
            raise InputError(f"controller.{sources[0]}: {str(path)!r:.200} not found")
        if isinstance(spec.get("activation"), dict) and not isinstance(spec["activation"].get("name"), str):
            raise InputError(f"controller.activation: expected a name or a mapping with a string 'name', "
                             f"got {spec['activation']!r:.80}")
        try:
            if sources[0] == "file":
                net = FeedForward.from_npz(path, spec.get("activation"))
            elif sources[0] == "csv_dir":
                net = FeedForward.from_csv_dir(path, _require(spec, "activation", "controller"))
            else:
                from nnsos.models.torch_import import load_state_dict_file

                net = load_state_dict_file(path, _require(spec, "architecture", "controller"))
        except NNSOSError:
            raise
        except (OSError, ValueError, TypeError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"controller.{sources[0]}: cannot read {str(path)!r}: {type(exc).__name__}: {exc}") from None
        if net.n_inputs != n_in:
            raise InputError(f"controller.{sources[0]}: the network takes {net.n_inputs} inputs, expected {n_in} states")
        return net
    layers = spec["layers"]
    if not isinstance(layers, list) or not layers:
        raise InputError("controller.layers: expected a non-empty list of layers")
    built, prev = [], n_in
    for i, lay in enumerate(layers):
        where = f"controller.layers[{i}]"
        _check_keys(lay, {"W", "b", "activation"}, where)
        w = _matrix(_require(lay, "W", where), f"{where}.W", (None, prev))
        b = _matrix(lay.get("b", np.zeros(w.shape[0])), f"{where}.b", (w.shape[0],))
        if i == len(layers) - 1:
            if lay.get("activation", "identity") not in ("identity", "linear"):
                raise InputError(f"{where}.activation: the last layer is the affine output layer; expected "
                                 f"'identity', got {lay.get('activation')!r} (add an identity layer after it)")
            built.append(Layer.build(where, w, b, "identity"))
            return FeedForward(built)
        acts = _activation_list(_require(lay, "activation", where), w.shape[0], f"{where}.activation")
        built.append(Layer(w, b, tuple(acts)))
        prev = w.shape[0]
    raise InputError("controller.layers: expected at least one layer")


def load_problem(path: str | Path) -> Problem:
    """Load and validate a YAML problem file."""
    path = Path(path)
    data = load_document(path, "problem file")
    if data is None:
        raise InputError(f"{path.name}: the file is empty")
    problem = problem_from_dict(data, path.parent)
    problem.source = {"file": str(path.resolve())}
    return problem


def problem_from_dict(data: Any, base: Path = Path(".")) -> Problem:
    """Validate a parsed problem mapping and build the :class:`Problem`."""
    _check_keys(data, TOP_KEYS, "problem")
    name = _require(data, "name", "problem")
    if not isinstance(name, str) or not re.fullmatch(r"[\w.-]+", name) or not name.strip("."):
        raise InputError(f"name: expected a file-name-safe string, got {name!r}")
    states = _names(_require(data, "states", "problem"), "states")
    n = len(states)
    plant = _check_keys(_require(data, "plant", "problem"), PLANT_KEYS, "plant")
    ptype = plant.get("type", "explicit")
    ctrl_spec = _require(data, "controller", "problem")
    if isinstance(ctrl_spec, dict) and ctrl_spec.get("type") == "ren":
        if ptype != "explicit":
            raise InputError("controller.type: a REN controller needs plant.type 'explicit'")
        return _ren_problem(data, name, states, plant, ctrl_spec)
    ctrl = _controller(ctrl_spec, n, base)
    if ptype == "explicit":
        inputs = _names(data.get("inputs", ["u"]), "inputs")
        if set(inputs) & set(states):
            raise InputError(f"inputs: names must differ from the states, got {inputs!r} and states {states!r}")
        if ctrl.n_outputs != len(inputs):
            raise InputError(f"controller: output layer has {ctrl.n_outputs} outputs, expected {len(inputs)} (inputs {inputs})")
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
        if not isinstance(ts, (int, float)) or isinstance(ts, bool) or not 0 < ts < 1e300:
            raise InputError(f"plant.ts: expected a positive number, got {ts!r}")
        a = _matrix(_require(plant, "A", "plant"), "plant.A", (n, n))
        b = _matrix(_require(plant, "B", "plant"), "plant.B", (n, ctrl.n_outputs))
        nls, nl_spec = [], plant.get("nonlinearities", []) or []
        if not isinstance(nl_spec, list):
            raise InputError(f"plant.nonlinearities: expected a list of {{activation, input, gain}}, got {nl_spec!r:.80}")
        for k, item in enumerate(nl_spec):
            where = f"plant.nonlinearities[{k}]"
            _check_keys(item, {"activation", "input", "gain"}, where)
            nls.append((_activation(_require(item, "activation", where), f"{where}.activation"),
                        _matrix(_require(item, "input", where), f"{where}.input", (n,)),
                        _matrix(_require(item, "gain", where), f"{where}.gain", (n,))))
        loop = backward_euler_loop(a, b, float(ts), ctrl, nls, states, name)
    else:
        raise InputError(f"plant.type: expected 'explicit' or 'backward_euler', got {ptype!r}")
    return _with_analysis(name, data.get("description", ""), loop, data.get("analysis", {}) or {}, states)


def _ren_problem(data: dict, name: str, states: list[str], plant: dict, spec: dict) -> Problem:
    """A REN (or implicit network) controller in the paper's matrix form (eq:RENdescription)."""
    from nnsos.models.networks import ImplicitNetwork

    _check_keys(spec, {"type", "matrices", "activations"}, "controller")
    mats_spec = _require(spec, "matrices", "controller")
    allowed = {"A", "B1", "B2", "C1", "D11", "D12", "C2", "D21", "D22", "b_x", "b_v", "b_u"}
    _check_keys(mats_spec, allowed, "controller.matrices")
    mats = {k: _matrix(v, f"controller.matrices.{k}") for k, v in mats_spec.items()}
    d11 = np.atleast_2d(_require(mats, "D11", "controller.matrices"))
    acts = _activation_list(_require(spec, "activations", "controller"), d11.shape[0], "controller.activations")
    net = ImplicitNetwork(acts, **mats)  # validates shapes and well-posedness (WellPosednessError)
    inputs = _names(data.get("inputs", ["u"]), "inputs")
    if net.D21.shape[0] != len(inputs):
        raise InputError(f"controller.matrices.D21: {net.D21.shape[0]} outputs, expected {len(inputs)} (inputs {inputs})")
    dyn = _require(plant, "dynamics", "plant")
    if not isinstance(dyn, list) or len(dyn) != len(states):
        raise InputError(f"plant.dynamics: expected a list of {len(states)} expressions (one per state), got {dyn!r:.80}")
    f = [parse_polynomial(e, states + inputs, f"plant.dynamics[{i}]") for i, e in enumerate(dyn)]
    full = {k: getattr(net, k) for k in ("A", "B1", "B2", "C1", "D11", "D12", "C2", "D21", "D22", "b_x", "b_v", "b_u")}
    loop = ren_loop(f, full, list(acts), states, name)
    return _with_analysis(name, data.get("description", ""), loop, data.get("analysis", {}) or {}, loop.state_names)


def _with_analysis(name: str, description: str, loop, spec: Any, states: list[str]) -> Problem:
    _check_keys(spec, ANALYSIS_KEYS, "analysis")
    method = spec.get("method", "global")
    if method not in METHODS:
        raise InputError(f"analysis.method: expected one of {', '.join(METHODS)}, got {method!r}")
    region_spec = spec.get("region", []) or []
    if not isinstance(region_spec, list):
        raise InputError(f"analysis.region: expected a list of polynomial expressions, got {region_spec!r:.80}")
    region = [parse_polynomial(q, states, f"analysis.region[{i}]") for i, q in enumerate(region_spec)]
    box = _box(spec["box"], "analysis.box", len(states)) if "box" in spec else None
    glob = {k: spec[k] for k in ("lyapunov_degree", "products", "samples", "steps", "seed") if k in spec}
    local = {k: spec[k] for k in ("lyapunov_degree", "multiplier_degree", "sublevel", "samples", "steps",
                                  "bisection_steps", "seed") if k in spec}
    for key in ("lyapunov_degree", "samples", "steps", "multiplier_degree", "bisection_steps", "seed"):
        if key in spec and (not isinstance(spec[key], int) or isinstance(spec[key], bool) or spec[key] < 0):
            raise InputError(f"analysis.{key}: expected a non-negative integer, got {spec[key]!r}")
    if "lyapunov_degree" in spec and spec["lyapunov_degree"] % 2:
        raise InputError(f"analysis.lyapunov_degree: expected an even degree, got {spec['lyapunov_degree']}")
    seq = _sequential_settings(spec.get("sequential", {}) or {}, len(states))
    reductions = spec.get("reductions", {}) or {}
    if not isinstance(reductions, dict):
        raise InputError(f"analysis.reductions: expected a mapping of reduction names to true/false, got {reductions!r:.80}")
    Reductions.from_settings(reductions)  # validated here, so that a bad name fails at load time
    settings = {"global": glob, "local": local, "sequential": seq, "reductions": dict(reductions)}
    return Problem(name, loop, method, region, box, settings, str(description))


def _box(value: Any, where: str, n_states: int) -> tuple[np.ndarray, np.ndarray]:
    """A box of states: one ``[lo, hi]`` row per state with ``lo < hi``, returned as ``(lo, hi)``."""
    arr = _matrix(value, where, (n_states, 2))
    if np.any(arr[:, 0] >= arr[:, 1]):
        raise InputError(f"{where}: each row must be [lo, hi] with lo < hi")
    return arr[:, 0].copy(), arr[:, 1].copy()


def _sequential_settings(spec: Any, n_states: int) -> dict:
    """``analysis.sequential``: Algorithm 1 settings (``alpha0``, ``delta_alpha``, ``rel_tol``, ``max_iter``, ...)."""
    _check_keys(spec, set(SEQUENTIAL_KEYS), "analysis.sequential")
    out = {}
    for key, value in spec.items():
        kind = SEQUENTIAL_KEYS[key]
        if kind is np.ndarray:  # bounds_box: one [lo, hi] row per state, as analysis.box; initial_P: n x n
            where = f"analysis.sequential.{key}"
            out[key] = _box(value, where, n_states) if key == "bounds_box" else _matrix(value, where, (n_states,) * 2)
            continue
        if kind in (bool, list):
            from nnsos.analysis.sequential_sdp import FAMILIES, OPTIONAL_FAMILIES

            known = FAMILIES + OPTIONAL_FAMILIES
            if not isinstance(value, kind) or (kind is list and not set(value) <= set(known)):
                raise InputError(f"analysis.sequential.{key}: expected a {kind.__name__}"
                                 + (f" of {', '.join(known)}" if kind is list else "") + f", got {value!r}")
            out[key] = tuple(value) if kind is list else value
            continue
        ok = isinstance(value, str) if kind is str else (
            isinstance(value, (int, float)) and not isinstance(value, bool) and (kind is float or float(value).is_integer()))
        if not ok or (kind is not str and not value > 0 and key not in ("seed", "eq_degree")):
            raise InputError(f"analysis.sequential.{key}: expected a positive {kind.__name__}, got {value!r}")
        out[key] = kind(value)
    if out.get("sigma_q", "quadratic") not in ("quadratic", "quartic", "quartic_sparse"):
        raise InputError(f"analysis.sequential.sigma_q: expected quadratic, quartic or quartic_sparse, got {out['sigma_q']!r}")
    return out
