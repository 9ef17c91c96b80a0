"""The one schema of every analysis setting: a typed model per method (types, bounds, defaults, a description each).

Everything reads these models: the analyses (:mod:`~nnsos.analysis.global_stability`,
:mod:`~nnsos.analysis.local_two_step`, :mod:`~nnsos.analysis.sequential`), the problem-file loader
(:mod:`nnsos.io.problem_file`, which derives its key lists from them), :class:`~nnsos.problem.Problem` (its
:class:`Settings`), ``nnsos check`` (the re-simulation's ``steps``), the benchmarks and the README's settings
table (:func:`settings_table_markdown`, tested to match).

* :class:`GlobalOptions`: method ``global``, problem entries ``analysis.<field>``;
* :class:`LocalOptions`: methods ``local``, ``local-sdp-only``, ``reduced``, entries ``analysis.<field>`` (a name
  both models have, such as ``steps``, sets both);
* :class:`SequentialOptions`: method ``sequential`` (Algorithm 1), entries ``analysis.sequential.<field>``;
* :class:`ModelOptions`: how the loop sets are built, every method (Python API only);
* :class:`~nnsos.analysis.reductions.Reductions`: every method, entries ``analysis.reductions.<name>``.

Fields whose ``json_schema_extra`` names an ``entry`` are filled from that problem entry (``q`` from
``analysis.region``, ``box`` from ``analysis.box``, ``reductions`` from ``analysis.reductions``), not from the
method's own section.
"""
from __future__ import annotations

from typing import Annotated, Any, Literal, get_args

import numpy as np
from pydantic import (AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, PlainSerializer, ValidationError,
                      WithJsonSchema, model_validator)
from pydantic.fields import FieldInfo
from pydantic_core import ErrorDetails

from nnsos.analysis.reductions import Reductions
from nnsos.analysis.sequential_sdp import FAMILIES, OPTIONAL_FAMILIES, PAIR_DEGREE
from nnsos.errors import InputError
from nnsos.poly.polynomial import Polynomial

MAX_DEGREE = 100  # of any degree setting (as of any expression in a problem file)
CONFIG = ConfigDict(extra="forbid", arbitrary_types_allowed=True, validate_assignment=True, allow_inf_nan=False)


def _finite(value: Any, ndim: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError("expected a numeric array") from None
    if arr.ndim != ndim or not np.all(np.isfinite(arr)):
        raise ValueError(f"expected a finite {ndim}-d numeric array")
    return arr


def as_box(value: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: two finite vectors of one length with ``lo < hi`` (a ``ValueError`` otherwise)."""
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError("expected a pair (lo, hi) of state vectors")
    lo, hi = (_finite(v, 1) for v in value)
    if lo.shape != hi.shape or not np.all(lo < hi):
        raise ValueError("expected lo < hi, entry by entry")
    return lo, hi


def as_square_matrix(value: Any) -> np.ndarray:
    """A finite square matrix (a ``ValueError`` otherwise)."""
    arr = _finite(value, 2)
    if arr.shape[0] != arr.shape[1]:
        raise ValueError("expected a square matrix")
    return arr


def _known_families(value: tuple[str, ...]) -> tuple[str, ...]:
    unknown = [f for f in value if f not in FAMILIES + OPTIONAL_FAMILIES]
    if unknown:
        raise ValueError(f"expected a list of {', '.join(FAMILIES + OPTIONAL_FAMILIES)}")
    return value


Box = Annotated[tuple[np.ndarray, np.ndarray], BeforeValidator(as_box),
                PlainSerializer(lambda b: [b[0].tolist(), b[1].tolist()], when_used="json"),
                WithJsonSchema({"type": "array", "format": "box"})]
SquareMatrix = Annotated[np.ndarray, BeforeValidator(as_square_matrix),
                         PlainSerializer(lambda a: a.tolist(), when_used="json"),
                         WithJsonSchema({"type": "array", "format": "matrix"})]
Region = Annotated[list[Polynomial], WithJsonSchema({"type": "array"})]
Families = Annotated[tuple[str, ...], AfterValidator(_known_families),
                     WithJsonSchema({"type": "array", "items": {"enum": list(FAMILIES + OPTIONAL_FAMILIES)}})]


def _degree(default: int, text: str, low: int = 2) -> Any:
    return Field(default, strict=True, ge=low, le=MAX_DEGREE, multiple_of=2, description=text)


def _count(default: int, text: str, low: int = 1) -> Any:
    return Field(default, strict=True, ge=low, description=text)


def _from_entry(entry: str, text: str, **kw: Any) -> Any:
    return Field(description=text, json_schema_extra={"entry": entry}, **kw)


BOX_TEXT = "sampling box of the simulation check"
REDUCTIONS_TEXT = "which reductions are on"


class SimulationCheck(BaseModel):
    """The closed-loop simulation every method runs once its certificate is proven (``steps`` per method)."""

    model_config = CONFIG

    samples: int = _count(10_000, "initial states of the simulation check")
    steps: int = _count(30, "steps per simulated trajectory")
    seed: int = _count(0, "seed of the sampled initial states", low=0)

    @property
    def cuts_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The box of the cuts valid only there (the method's ``bounds_box``; none for a method without one)."""
        return getattr(self, "bounds_box", None)

    def record(self) -> dict:
        """JSON-ready values of the method's own entries (what ``result.json`` records as ``options``)."""
        return self.model_dump(mode="json", include=set(file_fields(type(self))))


class GlobalOptions(SimulationCheck):
    """Settings of the global analysis (SDP ``eq:SDPFormulationGlobalAsymptoticStability``)."""

    lyapunov_degree: int = _degree(4, "even degree of V in the state (4: quartic, as in the paper's "
                                      "mass-spring-damper example)")
    products: Literal["none", "linear", "all"] = Field(
        "linear", description="which products g_i g_j of the loop's inequalities get SOS multipliers (linear: "
                              "products of two degree-1 inequalities)")
    steps: int = _count(10, "steps per simulated trajectory")


class LocalOptions(SimulationCheck):
    """Settings of the two-step analysis (``local``, ``local-sdp-only``, ``reduced``)."""

    q: Region = _from_entry("analysis.region", "polynomials q_i(x) of Q = {x : q_i(x) >= 0}",
                            default_factory=list)
    lyapunov_degree: int = _degree(4, "even degree of V (its basis includes the constant monomial)")
    multiplier_degree: int = _count(0, "degree budget of the identities (at least the degree of V(x) - V(x+); "
                                       "0: that degree)", low=0)
    sublevel: Literal["fixed", "bisection"] = Field(
        "fixed", description="largest sublevel set: fixed (sigma_gamma = 1, one SDP maximising gamma) or "
                             "bisection (sigma_gamma free, bisection on gamma)")
    box: Box | None = _from_entry("analysis.box", BOX_TEXT, default=None)
    bisection_steps: int = _count(30, "bisection steps of the sublevel variant bisection", low=0)
    max_factors: int = _count(2, "method reduced: most factors g_i in one product of S_g")
    bounds_box: Box | None = Field(
        None, description="box of states: the loop gets the cuts valid there (ReLU chords, the smooth functions' "
                          "local sectors and Taylor bounds) and step 1 proves Q inside it",
        json_schema_extra={"file": "box"})
    reductions: Reductions = _from_entry("analysis.reductions", REDUCTIONS_TEXT, default_factory=Reductions)


class SequentialOptions(SimulationCheck):
    """Settings of Algorithm 1 (paper defaults: ``alpha_0 = 0.1``, ``Delta alpha_LS = 1``, 0.1 %, 15 iterations)."""

    alpha0: float = Field(0.1, strict=True, gt=0, description="initial level alpha_0")
    delta_alpha: float = Field(1.0, strict=True, gt=0, description="first step Delta alpha_LS of every line search")
    rel_tol: float = Field(1e-3, strict=True, gt=0, description="stop when alpha^B changes by less than this "
                                                               "relative amount")
    max_iter: int = _count(15, "most iterations (problems A and B)")
    time_budget_s: float | None = Field(
        None, strict=True, gt=0, description="wall-clock budget: once spent, the line search stops at its best "
                                             "certified point and the last certified region is the result")
    lyapunov_degree: int = _degree(2, "even degree of V")
    sigma_q: Literal["quadratic", "quartic", "quartic_sparse"] = Field(
        "quadratic", description="basis of sigma_q: [x], [x, x^2] (the paper's full quartic) or [x, x1^2]")
    eq_degree: int = _count(0, "degree of the multipliers of the equalities h", low=0)
    workers: int = _count(2, "local processes of the speculative bisection (same result as one)")
    grow: bool = Field(False, strict=True, description="problem B picks the sigma_q of least integral over "
                                                       "analysis.box")
    families: Families = Field(
        FAMILIES, description="multiplier families; g_pairs (opt-in): products g_i g_j of the linear "
                              "inequalities with quadratic SOS multipliers (grow with the square of the neurons)")
    pair_degree: int = _degree(PAIR_DEGREE, "with g_pairs: degree budget of the pair terms sigma_ij g_i g_j (4: "
                                            "quadratic SOS multipliers; 2: a non-negative constant per pair, the "
                                            "quadratic constraints of iqc)")
    cut_multipliers: Literal["sos", "constant"] = Field(
        "sos", description="multipliers of the inequalities of degree 2 or more in the lifting variables (the cuts "
                           "of smooth functions): sos (polynomials in the state, and tau_i g_i q terms) or constant "
                           "(one non-negative constant each: the remainder keeps the size it has for ReLU networks)")
    pairs_keep: int | None = Field(
        None, strict=True, ge=1, description="with g_pairs: each line search after the first keeps only that many "
                                             "products, those with the largest multiplier trace (a sub-family: "
                                             "every certificate stays valid)")
    ls_tol: float | None = Field(None, strict=True, gt=0,
                                 description="relative width at which a line search stops (none: rel_tol)")
    line_search: Literal["adaptive", "paper"] = Field(
        "adaptive", description="paper: every line search probes alpha + delta_alpha, then bisects to ls_tol; "
                                "adaptive (backtracking): each problem's search probes the step it last accepted "
                                "(first delta_alpha) and halves it until a level is feasible, down to ls_tol")
    initial_P: SquareMatrix | None = Field(
        None, description="n x n P replacing the paper's P - A_lin^T P A_lin = I; must satisfy the ENSURE "
                          "clause P - A_lin^T P A_lin > 0", json_schema_extra={"file": "matrix"})
    start: Literal["linearisation", "iqc"] = Field(
        "linearisation", description="the first sigma_q = x^T P x: linearisation (the paper's P, or initial_P) or "
                                     "iqc (the ellipse {x^T P x <= 1} of method iqc over bounds_box, found first)")
    iqc_pairs: bool = Field(False, strict=True, description="with start iqc: the ellipse's quadratic constraints "
                                                            "include the products of the linear inequalities (iqc "
                                                            "option pairs; ReLU networks with kinks at 0 need them)")
    bounds_box: Box | None = Field(
        None, description="box of states: each ReLU that may switch there gets its chord and each smooth function "
                          "its local sector and Taylor cuts (interval bounds), and problems A and B prove the region "
                          "inside the box",
        json_schema_extra={"file": "box"})
    box: Box | None = _from_entry("analysis.box", BOX_TEXT, default=None)
    reductions: Reductions = _from_entry("analysis.reductions", REDUCTIONS_TEXT, default_factory=Reductions)

    @model_validator(mode="after")
    def _one_start(self) -> "SequentialOptions":
        """``start: iqc`` finds its own ``P`` over ``bounds_box``: neither ``initial_P`` nor a missing box; ``iqc_pairs``
        only with that start."""
        if self.start == "iqc" and self.initial_P is not None:
            raise ValueError("start 'iqc' finds P itself: leave initial_P unset, or use start 'linearisation'")
        if self.start == "iqc" and self.bounds_box is None:
            raise ValueError("start 'iqc' needs bounds_box (the box of the local sectors of the iqc ellipse)")
        if self.iqc_pairs and self.start != "iqc":
            raise ValueError("iqc_pairs sets the constraints of the iqc start: it needs start 'iqc'")
        return self


class IQCOptions(SimulationCheck):
    """Settings of the quadratic-constraint baseline ``iqc`` (Yin, Seiler, Arcak 2021; :mod:`nnsos.analysis.iqc`)."""

    bounds_box: Box | None = Field(
        None, description="box of states, symmetric about the equilibrium, over which the local sectors hold; the "
                          "ellipse is proven inside it (none: analysis.box)", json_schema_extra={"file": "box"})
    logdet_steps: int = _count(4, "SDPs of the log-det majorisation (trace(W P), W = P_prev^-1) enlarging the "
                                  "ellipse")
    pairs: bool = Field(False, strict=True, description="also use the products of the linear homogeneous "
                                                        "inequalities (e.g. y_i >= 0, y_j - v_j >= 0 of ReLUs)")
    box: Box | None = _from_entry("analysis.box", BOX_TEXT, default=None)

    @property
    def cuts_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The box of the local sectors: ``bounds_box``, else the problem's ``box``."""
        return self.bounds_box if self.bounds_box is not None else self.box


class ModelOptions(BaseModel):
    """How the loop sets ``K_phi``, ``K_L`` are built (:func:`~nnsos.models.semialgebraic.build_loop_sets`)."""

    model_config = CONFIG

    redundant: bool = Field(True, strict=True, description="add the activations' valid redundant inequalities "
                                                           "(keeps the SDPs strictly feasible)")
    normalize: bool = Field(False, strict=True, description="scale every g_i and h_j to a largest coefficient of 1")


METHOD_OPTIONS: dict[str, type[SimulationCheck]] = {
    "global": GlobalOptions, "local": LocalOptions, "local-sdp-only": LocalOptions, "reduced": LocalOptions,
    "sequential": SequentialOptions, "iqc": IQCOptions}
SECTIONS = {"global": "global_", "local": "local", "local-sdp-only": "local", "reduced": "local",
            "sequential": "sequential", "iqc": "iqc"}  # method -> Settings field


def options_model(method: str) -> type[SimulationCheck]:
    """The options model of an analysis method (an :class:`InputError` for an unknown method)."""
    if method not in METHOD_OPTIONS:
        raise InputError(f"unknown method {method!r}; choose one of: {', '.join(METHOD_OPTIONS)}")
    return METHOD_OPTIONS[method]


def field_extra(info: FieldInfo, key: str) -> str | None:
    """A field's schema note: ``"entry"``, the problem entry that fills it from outside its method's section, or
    ``"file"``, how a problem file writes it (``"box"``: one ``[lo, hi]`` row per state; ``"matrix"``: ``n x n``)."""
    extra = info.json_schema_extra
    value = extra.get(key) if isinstance(extra, dict) else None
    return None if value is None else str(value)


def file_fields(model: type[BaseModel]) -> dict[str, FieldInfo]:
    """The fields a method's section of a problem file may set (those not filled from another entry)."""
    return {name: info for name, info in model.model_fields.items() if field_extra(info, "entry") is None}


class Settings(BaseModel):
    """The analysis settings of a :class:`~nnsos.problem.Problem`: one options model per method, plus the
    loop-set build options and the reductions shared by all methods."""

    model_config = ConfigDict(**CONFIG, validate_by_name=True, validate_by_alias=True)

    global_: GlobalOptions = Field(default_factory=GlobalOptions, alias="global", description="method global")
    local: LocalOptions = Field(default_factory=LocalOptions, description="methods local, local-sdp-only, reduced")
    sequential: SequentialOptions = Field(default_factory=SequentialOptions, description="method sequential")
    iqc: IQCOptions = Field(default_factory=IQCOptions, description="method iqc")
    model: ModelOptions = Field(default_factory=ModelOptions, description="loop-set build")
    reductions: Reductions = Field(default_factory=Reductions, description=REDUCTIONS_TEXT)

    @model_validator(mode="after")
    def _entries_set_once(self) -> "Settings":
        """``q``, ``box`` and ``reductions`` come from the problem and :attr:`reductions`, never from a section."""
        for section in ("global_", "local", "sequential", "iqc"):
            opts = getattr(self, section)
            for name in sorted(opts.model_fields_set):
                entry = field_extra(type(opts).model_fields[name], "entry")
                if entry is not None:
                    raise ValueError(f"{section.rstrip('_')}.{name} is set through {entry} (Problem.region, "
                                     "Problem.box, Settings.reductions), not in a method's section")
        return self

    def for_method(self, method: str, region: list[Polynomial] | None = None,
                   box: tuple[np.ndarray, np.ndarray] | None = None) -> SimulationCheck:
        """The options of ``method``, with the problem's region ``Q``, box and :attr:`reductions` filled in."""
        model = options_model(method)
        opts = getattr(self, SECTIONS[method])
        values = {name: getattr(opts, name) for name in opts.model_fields_set}
        filled = {"q": list(region or []), "box": box, "reductions": self.reductions}
        values.update({k: v for k, v in filled.items() if k in model.model_fields and v is not None})
        return validated(model, values, "settings." + SECTIONS[method].rstrip("_"))

    def updated(self, **sections: dict) -> "Settings":
        """A validated copy with the given sections' fields updated (``sequential={"max_iter": 3}``, ...)."""
        data = {name: getattr(self, name) for name in type(self).model_fields}
        for key, values in sections.items():
            name = "global_" if key == "global" else key
            if name not in data:
                raise InputError(f"settings.{key}: unknown section; known: global, local, sequential, iqc, "
                                 "model, reductions")
            cur = data[name]
            data[name] = {**{k: getattr(cur, k) for k in cur.model_fields_set}, **values}
        return validated(Settings, data, "settings")


def validated(model: type[BaseModel], values: Any, where: str) -> Any:
    """``model.model_validate(values)``, a pydantic error turned into a one-line :class:`InputError` naming the
    entry below ``where`` (``analysis.sequential.alpha0: expected a positive number, got -1``)."""
    try:
        return model.model_validate(values)
    except ValidationError as exc:
        raise InputError(describe_error(exc, where, model)) from None


def _field_at(model: type[BaseModel], loc: tuple) -> FieldInfo | None:
    """The field an error location points at (list indices point at their list's field)."""
    info = None
    for part in loc:
        fields = model.model_fields if isinstance(model, type) and issubclass(model, BaseModel) else {}
        name = next((n for n, f in fields.items() if f.alias == part), part)
        if name not in fields:
            return info if isinstance(part, int) else None
        info = fields[name]
        model = info.annotation  # type: ignore[assignment]
    return info


def _expected(err: ErrorDetails, info: FieldInfo | None) -> str:
    """What the entry expected, in words, for one pydantic error."""
    kind = "integer" if info is not None and int in (info.annotation, *get_args(info.annotation)) else "number"
    a_kind = ("an " if kind == "integer" else "a ") + kind
    ctx, typ = err.get("ctx") or {}, err["type"]
    if typ in ("greater_than", "greater_than_equal"):
        bound = ctx.get("gt", ctx.get("ge"))
        if bound == 0:
            return f"a {'positive' if typ == 'greater_than' else 'non-negative'} {kind}"
        return f"{a_kind} {'>' if typ == 'greater_than' else '>='} {bound}"
    words = {"less_than_equal": f"{a_kind} <= {ctx.get('le')}", "multiple_of": "an even degree",
             "int_type": "an integer", "float_type": "a number", "finite_number": "a finite number",
             "bool_type": "true or false", "string_type": "a string", "tuple_type": "a list",
             "list_type": "a list", "model_type": "a mapping", "dict_type": "a mapping",
             "literal_error": f"one of {ctx.get('expected')}", "is_instance_of": f"a {ctx.get('class')}"}
    if typ in words:
        return words[typ]
    return err["msg"][0].lower() + err["msg"][1:]


def describe_error(exc: ValidationError, where: str, model: type[BaseModel]) -> str:
    """One line for the first error of ``exc``: the entry, what it expected and what it got."""
    err = exc.errors()[0]
    loc = tuple(err["loc"])
    path = where + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc)
    if err["type"] == "extra_forbidden":
        return f"{path}: unknown setting"
    if err["type"] == "missing":
        return f"{path}: missing required setting"
    got = repr(err["input"])[:60]
    if err["type"] == "value_error":  # the validators above say what they expected
        why = str(err.get("ctx", {}).get("error", err["msg"]))
        return f"{path}: {why}, got {got}" if why.startswith("expected ") else f"{path}: {why}"
    return f"{path}: expected {_expected(err, _field_at(model, loc))}, got {got}"


def _kind_text(prop: dict) -> str:
    """A JSON-schema property in words (``even integer in [2, 100]``, ``number > 0 or none``, ...)."""
    if "anyOf" in prop:
        kinds = [_kind_text(p) for p in prop["anyOf"] if p.get("type") != "null"]
        return " or ".join(kinds) + " or none"
    if "enum" in prop:
        return "one of " + ", ".join(f"`{v}`" for v in prop["enum"])
    kind = prop.get("type")
    if kind == "boolean":
        return "true or false"
    if kind == "array":
        forms = {"box": "one `[lo, hi]` row per state", "matrix": "`n x n` matrix"}
        items = prop.get("items", {}).get("enum")
        return forms.get(prop.get("format", ""), "list of " + ", ".join(f"`{v}`" for v in items) if items else "list")
    text = ("even " if prop.get("multipleOf") == 2 else "") + ("integer" if kind == "integer" else "number")
    if "minimum" in prop and "maximum" in prop:
        return f"{text} in [{prop['minimum']:g}, {prop['maximum']:g}]"
    if "minimum" in prop or "exclusiveMinimum" in prop:
        return f"{text} >= {prop['minimum']:g}" if "minimum" in prop else f"{text} > {prop['exclusiveMinimum']:g}"
    return text


def _default_text(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return ", ".join(f"`{v}`" for v in value)
    return f"`{value}`" if isinstance(value, str) else f"{value:g}"


TABLE_SECTIONS = ((GlobalOptions, "analysis.", "global"), (LocalOptions, "analysis.", "local, local-sdp-only, reduced"),
                  (SequentialOptions, "analysis.sequential.", "sequential"), (IQCOptions, "analysis.iqc.", "iqc"),
                  (Reductions, "analysis.reductions.", "all"))


def _joined(uses: list[tuple[str, FieldInfo, dict]], text: Any) -> str:
    """One value for an entry several models share, or each model's own (``global: 10; local: 30``)."""
    values = [text(info) for _, info, _ in uses]
    if len(set(values)) == 1:
        return values[0]
    return "; ".join(f"{label.split(',')[0]}: {v}" for (label, _, _), v in zip(uses, values))


def settings_table_markdown() -> str:
    """The README's table of every analysis setting of a problem file, generated from the models above."""
    rows: dict[str, list[tuple[str, FieldInfo, dict]]] = {}
    for model, prefix, label in TABLE_SECTIONS:
        props = model.model_json_schema()["properties"]
        for name, info in file_fields(model).items():
            rows.setdefault(prefix + name, []).append((label, info, props[name]))
    lines = ["| entry | methods | type | default | meaning |", "|---|---|---|---|---|"]
    for entry, uses in rows.items():
        lines.append(f"| `{entry}` | {', '.join(label for label, _, _ in uses)} | {_kind_text(uses[0][2])} | "
                     f"{_joined(uses, lambda i: _default_text(i.default))} | {_joined(uses, lambda i: i.description)} |")
    return "\n".join(lines)
