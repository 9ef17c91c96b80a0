"""YAML problem files: loading and validation.

Every error names the offending entry (``controller.layers[1].W``) and what was expected versus given, and
is an :class:`~nnsos.errors.InputError`, which the command line reports in one line with exit code 2.
Every entry is applied or rejected: an entry that the given plant or controller type does not read is an error
naming what it applies to. The methods' settings are validated against their models in
:mod:`nnsos.analysis.options` (the key lists below are derived from them). The format is documented in the
README ("Problem files"); ``load_problem`` is its reference.
"""
from __future__ import annotations

import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from nnsos.errors import InputError, NNSOSError
from nnsos.io.documents import load_document
from nnsos.io.expressions import parse_plant, parse_polynomial
from nnsos.analysis.options import (GlobalOptions, IQCOptions, LocalOptions, SequentialOptions, Settings,
                                    SimulationCheck, field_extra,
                                    file_fields, validated)
from nnsos.analysis.reductions import Reductions
from nnsos.models.activations import make_activation
from nnsos.models.builders import backward_euler_loop, feedforward_loop, ren_loop
from nnsos.models.networks import FeedForward, Layer
from nnsos.models.plant import PlantExpressions
from nnsos.problem import METHODS, Problem

TOP_KEYS = {"name", "description", "states", "inputs", "plant", "controller", "analysis"}
PLANT_KEYS = {"type", "dynamics", "lift_products", "input_saturation", "saturation_form", "ts", "A", "B", "nonlinearities"}
CONTROLLER_KEYS = {"layers", "file", "csv_dir", "state_dict", "architecture", "onnx", "activation", "type",
                   "matrices", "activations"}
# which plant entries each plant type reads, and what that type is given by (for the message on the others)
PLANT_TYPES = {"explicit": ({"type", "dynamics", "lift_products", "input_saturation", "saturation_form"},
                            "an explicit plant is x+ = plant.dynamics(x, u); write the function into plant.dynamics"),
               "backward_euler": ({"type", "ts", "A", "B", "nonlinearities"},
                                  "a backward_euler plant is given by ts, A, B and nonlinearities")}
# which controller entries each network source reads, and how that source gets its activations
CONTROLLER_SOURCES = {"layers": ({"layers"}, "with inline layers every layer names its own activation"),
                      "file": ({"file", "activation"}, "an .npz network takes its activations from its own "
                                                       "'activations' array, else from controller.activation"),
                      "csv_dir": ({"csv_dir", "activation"}, "a csv_dir network takes controller.activation for its "
                                                             "hidden layers"),
                      "state_dict": ({"state_dict", "architecture"}, "controller.architecture names every layer's "
                                                                     "activation"),
                      "onnx": ({"onnx"}, "an ONNX network's operators give its activations"),
                      "type ren": ({"type", "matrices", "activations"}, "a REN is given by matrices and activations")}
SECTION_MODELS: dict[str, type[SimulationCheck]] = {"sequential": SequentialOptions, "iqc": IQCOptions}  # own sections
ANALYSIS_OWN = {"method", "region", "box", "reductions", *SECTION_MODELS}  # the others: the methods' own settings
ANALYSIS_KEYS = ANALYSIS_OWN | set(file_fields(GlobalOptions)) | set(file_fields(LocalOptions))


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


def _matrix(value: Any, where: str, shape: tuple[int | None, ...] | None = None) -> np.ndarray:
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


def _names(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v.isidentifier() for v in value):
        raise InputError(f"{where}: expected a non-empty list of identifiers, got {value!r}")
    if len(set(value)) != len(value):
        raise InputError(f"{where}: names must be distinct, got {value!r}")
    return value


def _optional(mapping: dict, key: str, empty: Any) -> Any:
    """``mapping[key]``, with a missing entry or YAML's empty value (``None``) read as ``empty``."""
    value = mapping.get(key)
    return empty if value is None else value


def _only(mapping: dict, allowed: set[str], where: str, owners: dict[str, tuple[set[str], str]], this: str,
          label: str) -> None:
    """Reject entries of ``mapping`` that ``this`` kind does not read, naming the kinds that do read them."""
    extra = sorted(set(mapping) - allowed)
    if extra:
        readers = [k for k, (keys, _) in owners.items() if extra[0] in keys]
        raise InputError(f"{where}.{extra[0]}: applies only to {' or '.join(f'{label}{r}' for r in readers)}; "
                         f"{owners[this][1]}")


def _activation(spec: Any, where: str):
    """An activation from its name or ``{name, parameters}``; an unknown name lists the known ones."""
    if isinstance(spec, dict) and not isinstance(spec.get("name"), str):
        raise InputError(f"{where}: expected a name or a mapping with a string 'name', got {spec!r:.80}")
    try:
        return make_activation(spec)
    except InputError as exc:
        raise InputError(f"{where}: {str(exc).removeprefix('activation: ')}") from None


def _activation_list(spec: Any, count: int, where: str) -> list:
    if isinstance(spec, list):
        if len(spec) != count:
            raise InputError(f"{where}: expected {count} activations (one per neuron), got {len(spec)}")
        return [_activation(s, f"{where}[{i}]") for i, s in enumerate(spec)]
    act = _activation(spec, where)
    return [act] * count


def _has_own_activations(path: Path) -> bool:
    """Whether an ``.npz`` network archive carries its own ``activations`` array."""
    try:
        with np.load(path, allow_pickle=False) as archive:
            return "activations" in archive.files
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"controller.file: cannot read {str(path)!r}: {type(exc).__name__}: {exc}") from None


def _network_file(spec: dict, source: str, n_in: int, base: Path) -> FeedForward:
    """The controller network from an ``.npz`` ``file``, a ``csv_dir``, a torch ``state_dict`` or an ``onnx`` model."""
    path = base / str(spec[source])
    try:
        found = path.exists()
    except (OSError, ValueError):  # name too long, embedded null byte
        found = False
    if not found:
        raise InputError(f"controller.{source}: {str(path)!r:.200} not found")
    act = spec.get("activation")
    if act is not None:
        _activation_list(act, len(act) if isinstance(act, list) else 1, "controller.activation")
        if source == "file" and path.is_file() and _has_own_activations(path):
            raise InputError("controller.activation: the .npz file's own 'activations' array sets the activations; "
                             "remove one of the two")
    try:
        if source == "file":
            net = FeedForward.from_npz(path, spec.get("activation"))
        elif source == "csv_dir":
            net = FeedForward.from_csv_dir(path, _require(spec, "activation", "controller"))
        elif source == "onnx":
            from nnsos.models.onnx_import import from_onnx

            net = from_onnx(path)
        else:
            from nnsos.models.torch_import import load_state_dict_file

            net = load_state_dict_file(path, _require(spec, "architecture", "controller"))
    except InputError as exc:  # the architecture's (architecture[i]) and the ONNX model's own errors: say where
        if source == "onnx":
            raise InputError(f"controller.onnx: {exc}") from None
        raise (InputError(f"controller.{exc}") if str(exc).startswith("architecture") else exc) from None
    except NNSOSError:
        raise
    except (OSError, ValueError, TypeError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"controller.{source}: cannot read {str(path)!r}: {type(exc).__name__}: {exc}") from None
    if net.n_inputs != n_in:
        raise InputError(f"controller.{source}: the network takes {net.n_inputs} inputs, expected {n_in} states")
    return net


def _controller_source(spec: dict) -> str:
    """Which one of :data:`CONTROLLER_SOURCES` the controller is; entries that source does not read are rejected."""
    if "type" in spec and spec["type"] != "ren":
        raise InputError(f"controller.type: expected 'ren' (omit it for a feedforward network), got {spec['type']!r:.60}")
    sources = [k for k in CONTROLLER_SOURCES if k in spec or (k == "type ren" and "type" in spec)]
    if len(sources) != 1:
        raise InputError(f"controller: expected exactly one of {', '.join(CONTROLLER_SOURCES)}; got {sources or 'none'}")
    _only(spec, CONTROLLER_SOURCES[sources[0]][0], "controller", CONTROLLER_SOURCES, sources[0], "controller.")
    return sources[0]


def _controller(spec: dict, source: str, n_in: int, base: Path) -> FeedForward:
    """The feedforward controller network: inline ``layers``, an ``.npz`` ``file``, a ``csv_dir``, a torch
    ``state_dict`` or an ``onnx`` model."""
    if source != "layers":
        return _network_file(spec, source, n_in, base)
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
    description = _optional(data, "description", "")
    if not isinstance(description, str):
        raise InputError(f"description: expected a string, got {description!r:.60}")
    states = _names(_require(data, "states", "problem"), "states")
    plant = _check_keys(_require(data, "plant", "problem"), PLANT_KEYS, "plant")
    ptype = plant.get("type", "explicit")
    if not isinstance(ptype, str) or ptype not in PLANT_TYPES:
        raise InputError(f"plant.type: expected 'explicit' or 'backward_euler', got {ptype!r}")
    _only(plant, PLANT_TYPES[ptype][0], "plant", PLANT_TYPES, ptype, "plant.type ")
    ctrl_spec = _check_keys(_require(data, "controller", "problem"), CONTROLLER_KEYS, "controller")
    source = _controller_source(ctrl_spec)
    if ptype == "explicit":
        loop = _explicit_loop(data, name, states, plant, ctrl_spec, source, base)
    elif source == "type ren":
        raise InputError("controller.type: a REN controller needs plant.type 'explicit'")
    else:
        if "inputs" in data:
            raise InputError("inputs: applies only to plant.type explicit; a backward_euler plant's inputs are the "
                             "columns of plant.B")
        loop = _backward_euler_loop(name, states, plant, _controller(ctrl_spec, source, len(states), base))
    return _with_analysis(name, description, loop, _optional(data, "analysis", {}), loop.state_names)


def _dynamics(plant: dict, states: list[str], inputs: list[str]) -> PlantExpressions:
    """``plant.dynamics``: polynomials, or expressions with functions and quotients in lifted form."""
    dyn = _require(plant, "dynamics", "plant")
    if not isinstance(dyn, list) or len(dyn) != len(states):
        raise InputError(f"plant.dynamics: expected a list of {len(states)} expressions (one per state), got {dyn!r:.80}")
    whole = plant.get("lift_products", False)
    if not isinstance(whole, bool):
        raise InputError(f"plant.lift_products: expected true or false, got {whole!r:.40}")
    return parse_plant(dyn, states, inputs, "plant.dynamics", lift_products=whole)


def _explicit_loop(data: dict, name: str, states: list[str], plant: dict, ctrl_spec: dict, source: str, base: Path):
    """``x+ = f(x, u)`` with a feedforward controller (optional input saturation) or a REN."""
    inputs = _names(data.get("inputs", ["u"]), "inputs")
    if set(inputs) & set(states):
        raise InputError(f"inputs: names must differ from the states, got {inputs!r} and states {states!r}")
    if source == "type ren":
        extra = sorted({"input_saturation", "saturation_form"} & set(plant))
        if extra:
            raise InputError(f"plant.{extra[0]}: applies only with a feedforward controller; a REN controller's "
                             "output is the plant input (put a saturation into its activations)")
        return _ren_loop(name, states, inputs, plant, ctrl_spec)
    ctrl = _controller(ctrl_spec, source, len(states), base)
    if ctrl.n_outputs != len(inputs):
        raise InputError(f"controller: output layer has {ctrl.n_outputs} outputs, expected {len(inputs)} (inputs {inputs})")
    f = _dynamics(plant, states, inputs)
    sat = plant.get("input_saturation")
    form = plant.get("saturation_form", "neuron")
    if sat is None and "saturation_form" in plant:
        raise InputError("plant.saturation_form: applies only with plant.input_saturation")
    if form not in ("neuron", "relu_pair"):
        raise InputError(f"plant.saturation_form: expected 'neuron' or 'relu_pair', got {form!r}")
    if sat is not None:
        sat = tuple(_matrix(sat, "plant.input_saturation", (2,)))
    return feedforward_loop(f.polys, ctrl, states, sat, form, name, f.lifts, f.relations)


def _backward_euler_loop(name: str, states: list[str], plant: dict, ctrl: FeedForward):
    """``x+ = x + ts (A x+ + B u+ + sum_k gain_k psi_k(input_k . x+))``."""
    n = len(states)
    ts = _require(plant, "ts", "plant")
    if not isinstance(ts, (int, float)) or isinstance(ts, bool) or not 0 < ts < 1e300:
        raise InputError(f"plant.ts: expected a positive number, got {ts!r}")
    a = _matrix(_require(plant, "A", "plant"), "plant.A", (n, n))
    b = _matrix(_require(plant, "B", "plant"), "plant.B", (n, ctrl.n_outputs))
    nls, nl_spec = [], _optional(plant, "nonlinearities", [])
    if not isinstance(nl_spec, list):
        raise InputError(f"plant.nonlinearities: expected a list of {{activation, input, gain}}, got {nl_spec!r:.80}")
    for k, item in enumerate(nl_spec):
        where = f"plant.nonlinearities[{k}]"
        _check_keys(item, {"activation", "input", "gain"}, where)
        nls.append((_activation(_require(item, "activation", where), f"{where}.activation"),
                    _matrix(_require(item, "input", where), f"{where}.input", (n,)),
                    _matrix(_require(item, "gain", where), f"{where}.gain", (n,))))
    return backward_euler_loop(a, b, float(ts), ctrl, nls, states, name)


def _ren_loop(name: str, states: list[str], inputs: list[str], plant: dict, spec: dict):
    """A REN (or implicit network) controller in the paper's matrix form (eq:RENdescription)."""
    from nnsos.models.networks import ImplicitNetwork

    mats_spec = _require(spec, "matrices", "controller")
    allowed = {"A", "B1", "B2", "C1", "D11", "D12", "C2", "D21", "D22", "b_x", "b_v", "b_u"}
    _check_keys(mats_spec, allowed, "controller.matrices")
    mats: dict[str, Any] = {k: _matrix(v, f"controller.matrices.{k}") for k, v in mats_spec.items()}
    d11 = np.atleast_2d(_require(mats, "D11", "controller.matrices"))
    acts = _activation_list(_require(spec, "activations", "controller"), d11.shape[0], "controller.activations")
    net = ImplicitNetwork(acts, **mats)  # validates shapes and well-posedness (WellPosednessError)
    if net.D21.shape[0] != len(inputs):
        raise InputError(f"controller.matrices.D21: {net.D21.shape[0]} outputs, expected {len(inputs)} (inputs {inputs})")
    f = _dynamics(plant, states, inputs)
    full = {k: getattr(net, k) for k in allowed}
    return ren_loop(f.polys, full, list(acts), states, name, f.lifts, f.relations)


def _with_analysis(name: str, description: str, loop, spec: Any, states: list[str]) -> Problem:
    """The ``analysis`` section: method, region, box, and every method's settings validated by its model."""
    _check_keys(spec, ANALYSIS_KEYS, "analysis")
    method = spec.get("method", "global")
    if method not in METHODS:
        raise InputError(f"analysis.method: expected one of {', '.join(METHODS)}, got {method!r}")
    region_spec = _optional(spec, "region", [])
    if not isinstance(region_spec, list):
        raise InputError(f"analysis.region: expected a list of polynomial expressions, got {region_spec!r:.80}")
    region = [parse_polynomial(q, states, f"analysis.region[{i}]") for i, q in enumerate(region_spec)]
    box = _box(spec["box"], "analysis.box", len(states)) if spec.get("box") is not None else None
    own = {model: _file_forms(model, {k: v for k, v in spec.items() if k in file_fields(model)}, "analysis", len(states))
           for model in (GlobalOptions, LocalOptions)}
    reductions = _check_keys(_optional(spec, "reductions", {}), set(Reductions.names()), "analysis.reductions")
    settings = Settings(global_=validated(GlobalOptions, own[GlobalOptions], "analysis"),
                        local=validated(LocalOptions, own[LocalOptions], "analysis"),
                        sequential=_section("sequential", _optional(spec, "sequential", {}), len(states)),
                        iqc=_section("iqc", _optional(spec, "iqc", {}), len(states)),
                        reductions=validated(Reductions, reductions, "analysis.reductions"))
    return Problem(name, loop, method, region, box, settings, description)


def _box(value: Any, where: str, n_states: int) -> tuple[np.ndarray, np.ndarray]:
    """A box of states: one ``[lo, hi]`` row per state with ``lo < hi``, returned as ``(lo, hi)``."""
    arr = _matrix(value, where, (n_states, 2))
    if np.any(arr[:, 0] >= arr[:, 1]):
        raise InputError(f"{where}: each row must be [lo, hi] with lo < hi")
    return arr[:, 0].copy(), arr[:, 1].copy()


def _file_forms(model: type[SimulationCheck], values: dict, where: str, n_states: int) -> dict:
    """The entries of a method's settings that a file writes in their own form: a box as one ``[lo, hi]`` row per
    state, a matrix as ``n x n`` rows."""
    values = dict(values)
    for key, info in file_fields(model).items():
        form, at = field_extra(info, "file"), f"{where}.{key}"
        if form is not None and values.get(key) is not None:
            values[key] = _box(values[key], at, n_states) if form == "box" else _matrix(values[key], at, (n_states,) * 2)
    return values


def _section(name: str, spec: Any, n_states: int) -> Any:
    """``analysis.sequential`` (Algorithm 1) or ``analysis.iqc``: a method's own settings, validated by its model
    (:data:`SECTION_MODELS`)."""
    model = SECTION_MODELS[name]
    values = _file_forms(model, _check_keys(spec, set(file_fields(model)), f"analysis.{name}"), f"analysis.{name}",
                         n_states)
    return validated(model, values, f"analysis.{name}")
