"""MkDocs hook: the reference tables of the site are rendered from the code at build time, so they cannot go stale.

A page asks for a table with a directive, an HTML comment:

=================================  ==================================================================================
``<!-- nnsos:settings -->``        every analysis setting (:func:`nnsos.analysis.options.settings_table_markdown`)
``<!-- nnsos:settings METHOD -->`` the rows of that table that apply to one method
``<!-- nnsos:entries -->``         the problem-file entries, per plant type and controller source
                                   (the key lists of :mod:`nnsos.io.problem_file`)
``<!-- nnsos:activations -->``     the activation registry :data:`nnsos.models.activations.ACTIVATIONS`
``<!-- nnsos:functions -->``       the plant functions of :mod:`nnsos.io.expressions`
``<!-- nnsos:methods -->``         the methods (:data:`nnsos.analysis.methods.METHODS`)
``<!-- nnsos:examples -->``        the built-in examples (:data:`nnsos.examples.EXAMPLES`)
``<!-- nnsos:result-keys -->``     the top-level keys of ``result.json`` from ``nnsos/report/result.schema.json``
``<!-- nnsos:readme TITLE -->``    the section of README.md under the heading that starts with ``TITLE``
=================================  ==================================================================================

An unknown directive, a README section that is gone, or a problem-file entry without a meaning here (or a meaning
for an entry the loader no longer has) fails the build. The Sphinx roles of docstrings (``:class:`~a.B```), which
mkdocstrings leaves as text, become code (``B``).
"""
from __future__ import annotations

import inspect
import json
import re
from importlib import resources
from pathlib import Path
from typing import Any, Callable

from mkdocs.exceptions import PluginError

ROOT = Path(__file__).resolve().parents[1]
DIRECTIVE = re.compile(r"<!-- nnsos:([\w-]+)(?: (.*?))? -->")
ROLE = re.compile(r":(?:class|func|meth|mod|data|attr|exc):`~?([\w.]+)`")
HTML_ROLE = re.compile(r":(?:class|func|meth|mod|data|attr|exc):<code>(~?)([\w.]+)</code>")  # after mkdocstrings

# what each problem-file entry means; the hook checks this against the loader's key lists both ways
MEANINGS = {
    "name": "output folder name (`results/<name>/`), a file-name-safe string",
    "description": "free text for the report",
    "states": "state names, the variables of every expression",
    "inputs": "input names (default `[u]`); explicit plants only (a `backward_euler` plant's inputs are the "
              "columns of `plant.B`)",
    "plant": "the plant, `plant.type` `explicit` (default) or `backward_euler`",
    "controller": "the controller network: exactly one of its sources below",
    "analysis": "the method and its settings (below)",
    "plant.type": "`explicit` (default) or `backward_euler`",
    "plant.dynamics": "one expression per state in the states and inputs: polynomials, the plant functions below "
                      "and division (`x+_i = f_i(x, u)`)",
    "plant.lift_products": "lift a one-variable product of plant functions whole (`univariate`), true or false",
    "plant.input_saturation": "`[lo, hi]`: the plant receives `clip(u, lo, hi)`",
    "plant.saturation_form": "how the saturation is modelled: one `neuron` (default) or a `relu_pair`",
    "plant.ts": "sampling time of `x+ = x + ts (A x+ + B u+ + sum_k gain_k act_k(input_k . x+))`",
    "plant.A": "`n x n` matrix",
    "plant.B": "`n x p` matrix (p inputs)",
    "plant.nonlinearities": "list of `{activation, input, gain}`: `gain * activation(input . x+)` added",
    "controller.layers": "list of `{W, b, activation}`, hidden layers then the affine output layer (activation "
                         "`identity`); an activation is a name, `{name: ..., parameters}` or one per neuron",
    "controller.file": "an `.npz` network archive (its own `activations` array, else `controller.activation`)",
    "controller.csv_dir": "a folder of CSV weight files (with `controller.activation`)",
    "controller.state_dict": "a torch state dict (with `controller.architecture`)",
    "controller.onnx": "an ONNX model file (Gemm, MatMul + Add and the supported activations)",
    "controller.architecture": "layer types of a state dict, e.g. `[linear, relu, linear]`",
    "controller.activation": "activation of the hidden layers of a `file` or `csv_dir` network",
    "controller.type": "`ren`: a recurrent equilibrium network (`eq:RENdescription`)",
    "controller.matrices": "REN matrices `A, B1, B2, C1, D11, D12, C2, D21, D22` and offsets `b_x, b_v, b_u`",
    "controller.activations": "REN: one activation per neuron",
    "analysis.method": "the method (default `global`): METHODS",
    "analysis.region": "local methods: polynomials `q_i(x)` with `Q = {x : q_i(x) >= 0}`",
    "analysis.box": "one `[lo, hi]` row per state: plots, sampling of the certified region, default box of `iqc`",
    "analysis.reductions": "`{name: true/false}`, see [the reductions](benchmarks.md#reductions)",
    "analysis.sequential": "Algorithm 1's settings (`analysis.sequential.<setting>`, table below)",
    "analysis.iqc": "`iqc`'s settings (`analysis.iqc.<setting>`, table below)",
}


def _cell(text: str) -> str:
    """Plain text as Markdown: outside code spans brackets and braces escaped (no reference links, no attribute
    lists), ``<`` and ``>`` as entities; pipes escaped for tables."""
    parts = re.split(r"(`+[^`]*`+)", " ".join(text.split()))
    plain = lambda p: re.sub(r"([\[\]{}])", r"\\\1", p).replace("<", "&lt;").replace(">", "&gt;")  # noqa: E731
    return "".join(p if p.startswith("`") else plain(p) for p in parts).replace("|", "\\|")


def _text(doc: str | None) -> str:
    """The first paragraph of a docstring, its Sphinx roles as code."""
    first = (doc or "").strip().split("\n\n")[0]
    return _cell(ROLE.sub(lambda m: f"`{m.group(1).rsplit('.', 1)[-1]}`", first))


def _settings(method: str | None) -> str:
    from nnsos.analysis.options import settings_table_markdown

    lines = settings_table_markdown().splitlines()
    if method is None:
        return "\n".join(lines)
    from nnsos.problem import METHODS

    if method not in METHODS:
        raise PluginError(f"nnsos:settings: unknown method {method!r}")
    rows = [line for line in lines[2:] if {method, "all"} & {m.strip() for m in line.split("|")[2].split(",")}]
    return "\n".join(lines[:2] + rows)


def _entries(_: str | None) -> str:
    from nnsos.io.problem_file import (ANALYSIS_OWN, CONTROLLER_KEYS, CONTROLLER_SOURCES, PLANT_KEYS, PLANT_TYPES,
                                       TOP_KEYS)
    from nnsos.problem import METHODS

    keys = {**{k: "" for k in TOP_KEYS}, **{f"plant.{k}": "plant" for k in PLANT_KEYS},
            **{f"controller.{k}": "controller" for k in CONTROLLER_KEYS},
            **{f"analysis.{k}": "analysis" for k in ANALYSIS_OWN}}
    if set(keys) != set(MEANINGS):
        raise PluginError(f"docs/hooks.py MEANINGS: entries without a meaning {sorted(set(keys) - set(MEANINGS))}, "
                          f"meanings of no entry {sorted(set(MEANINGS) - set(keys))}")
    owners = {"plant": {k: [f"type {t}" for t, (ks, _) in PLANT_TYPES.items() if k in ks] for k in PLANT_KEYS},
              "controller": {k: [s for s, (ks, _) in CONTROLLER_SOURCES.items() if k in ks] for k in CONTROLLER_KEYS}}
    lines = ["| entry | read by | meaning |", "|---|---|---|"]
    for key in MEANINGS:
        read_by = ", ".join(owners.get(keys[key], {}).get(key.split(".", 1)[-1], []))
        meaning = MEANINGS[key].replace("METHODS", ", ".join(f"[`{m}`](methods/{m}.md)" for m in METHODS))
        lines.append(f"| `{key}` | {read_by} | {meaning} |")
    return "\n".join(lines)


def _activations(_: str | None) -> str:
    import nnsos.io.problem_file  # noqa: F401 - registers every activation (smooth, enclosures, univariate)
    from nnsos.models.activations import ACTIVATIONS

    lines = ["| name | parameters (default) | graph |", "|---|---|---|"]
    for name, cls in sorted(ACTIVATIONS.items()):
        params = [f"`{p.name}` ({p.default!r})" if p.default is not inspect.Parameter.empty else f"`{p.name}`"
                  for p in inspect.signature(cls).parameters.values() if p.name != "name"]
        alias = f" (alias of `{cls.name}`)" if cls.name != name else ""
        lines.append(f"| `{name}`{alias} | {', '.join(params) or '-'} | {_text(cls.__doc__)} |")
    return "\n".join(lines)


def _functions(_: str | None) -> str:
    from nnsos.io.expressions import FUNCTIONS

    return ", ".join(f"`{f}`" for f in FUNCTIONS)


def _methods(_: str | None) -> str:
    from nnsos.analysis.methods import METHODS

    lines = ["| `--method` | proves | needs `analysis.region` | may use cuts valid on a box |", "|---|---|---|---|"]
    for name, unit in METHODS.items():
        proves = unit.proves or "never a certificate (diagnostic)"
        lines.append(f"| [`{name}`]({name}.md) | {proves} | {'yes' if unit.needs_region else 'no'} | "
                     f"{'yes' if unit.bounded_cuts else 'no'} |")
    return "\n".join(lines)


def _examples(_: str | None) -> str:
    from nnsos.examples import describe

    return "\n".join(["| `nnsos example` | what it is |", "|---|---|"]
                     + [f"| `{name}` | {_cell(text)} |" for name, text in describe().items()])


def _kind(prop: dict, defs: dict) -> str:
    """A schema property in a few words (objects link to their table)."""
    if "$ref" in prop:
        name = prop["$ref"].rsplit("/", 1)[-1]
        return f"[{name}](#{name})" if name in _parts(defs) else _kind(defs[name], defs)
    if "anyOf" in prop or "oneOf" in prop:
        return " or ".join(dict.fromkeys(_kind(p, defs) for p in prop.get("anyOf") or prop["oneOf"]))
    if "enum" in prop:
        return "one of " + ", ".join(f"`{v}`" for v in prop["enum"])
    if "const" in prop:
        return f"`{json.dumps(prop['const'])}`"
    kind = prop.get("type", "any")
    if kind == "array" and "items" in prop:
        return f"array of {_kind(prop['items'], defs)}"
    if kind == "object" and isinstance(prop.get("additionalProperties"), dict):
        return f"object of {_kind(prop['additionalProperties'], defs)}"
    return " or ".join(kind) if isinstance(kind, list) else kind


def _parts(defs: dict) -> list[str]:
    """The schema's object definitions with properties of their own (each gets a table)."""
    return [name for name, body in defs.items() if body.get("type") == "object" and "properties" in body]


def _table(body: dict, defs: dict) -> list[str]:
    required = set(body.get("required", []))
    lines = ["| key | always | type | content |", "|---|---|---|---|"]
    for key, prop in body["properties"].items():
        target = defs.get(prop.get("$ref", "").rsplit("/", 1)[-1], {}) if isinstance(prop, dict) else {}
        text = (prop.get("description") or target.get("description", "")) if isinstance(prop, dict) else ""
        kind = _kind(prop, defs) if isinstance(prop, dict) else "any"
        lines.append(f"| `{key}` | {'yes' if key in required else ''} | {kind} | {_cell(text)} |")
    return lines


def _result_keys(_: str | None) -> str:
    schema = json.loads(resources.files("nnsos.report").joinpath("result.schema.json").read_text(encoding="utf-8"))
    defs = schema["$defs"]
    out = _table(schema, defs) + ["", "## Parts", ""]
    for name in _parts(defs):
        out += [f"### {name}", "", _cell(defs[name].get("description", "")), ""] + _table(defs[name], defs) + [""]
    return "\n".join(out)


def _readme(title: str | None) -> str:
    if not title:
        raise PluginError("nnsos:readme: expected a section title")
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    found = re.search(rf"^## {re.escape(title)}[^\n]*\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    if found is None:
        raise PluginError(f"nnsos:readme: README.md has no section '## {title}'")
    return found.group(1).strip()


RENDER: dict[str, Callable[[str | None], str]] = {
    "settings": _settings, "entries": _entries, "activations": _activations, "functions": _functions,
    "methods": _methods, "examples": _examples, "result-keys": _result_keys, "readme": _readme}


def on_page_markdown(markdown: str, **_: Any) -> str:
    """Replace every directive of a page by its table."""
    def render(match: re.Match) -> str:
        name, arg = match.group(1), match.group(2)
        if name not in RENDER:
            raise PluginError(f"unknown directive <!-- nnsos:{name} -->; known: {', '.join(RENDER)}")
        return RENDER[name](arg)

    out = DIRECTIVE.sub(render, markdown)
    if "<!-- nnsos" in out:
        raise PluginError(f"malformed directive: {out[out.index('<!-- nnsos'):][:60]!r}")
    return out


def on_page_content(html: str, **_: Any) -> str:
    """The Sphinx roles of docstrings rendered by mkdocstrings (``:class:`~a.B```) as plain code (``B``)."""
    def code(match: re.Match) -> str:
        return f"<code>{match.group(2).rsplit('.', 1)[-1] if match.group(1) else match.group(2)}</code>"

    return HTML_ROLE.sub(code, html)
