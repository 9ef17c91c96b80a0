"""Write a run's outputs: ``result.json``, PNG figures and a Markdown report, in one output folder."""
from __future__ import annotations

import gzip
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from nnsos.analysis.claim import size_line
from nnsos.analysis.result import AnalysisResult
from nnsos.poly.polynomial import Polynomial
from nnsos.problem import Problem
from nnsos.report import plots


CERTIFICATE_FILE = "certificate.json.gz"
"""Where a large certificate is written, beside ``result.json``."""
INLINE_CERTIFICATE_BYTES = 2_000_000
"""Certificates up to this size (compact JSON) stay inside ``result.json``."""


def jsonable(obj):
    """JSON-ready copy: numpy arrays and scalars to Python values, non-finite floats to strings, complex numbers to
    ``{re, im}`` (real ones to their real part)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (complex, np.complexfloating)):
        return jsonable(obj.real) if obj.imag == 0 else {"re": jsonable(obj.real), "im": jsonable(obj.imag)}
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else str(f)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def result_document(result: AnalysisResult, problem: Problem) -> dict:
    """The ``result.json`` document of a run (JSON-ready).

    The certificate is taken as it is: :mod:`nnsos.check.serialize` builds it from Python numbers and lists
    (converting it element by element took longer than the solve on 64-neuron networks), and it is present only
    for a certified result, whose numbers are finite; :func:`dumps` refuses anything else.
    """
    data = result.to_dict()
    certificate = data.pop("certificate", None)
    doc = jsonable({"problem": problem.name, "description": problem.description,
                    "states": list(problem.loop.state_names), "source": problem.source, **data})
    if certificate is not None:
        doc["certificate"] = certificate
    return doc


def _numpy_value(obj: object) -> object:
    """``json`` hook: numpy scalars and arrays as Python values."""
    if isinstance(obj, (np.ndarray, np.generic)):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def dumps(data: object, **kwargs: Any) -> str:
    """JSON text of a result document; non-finite numbers (which :func:`jsonable` writes as strings) are an error."""
    return json.dumps(data, default=_numpy_value, allow_nan=False, **kwargs)


def write_json(result: AnalysisResult, problem: Problem, path: Path) -> dict:
    """Write ``result.json`` and return the dictionary written.

    A certificate larger than :data:`INLINE_CERTIFICATE_BYTES` (as compact JSON) goes to
    :data:`CERTIFICATE_FILE` beside it, gzip-compressed JSON that any program can read, and ``result.json`` names
    that file with its SHA-256 (``nnsos check`` reads it back, :func:`nnsos.io.documents.load_result`).
    """
    data = result_document(result, problem)
    side = path.parent / CERTIFICATE_FILE
    side.unlink(missing_ok=True)  # a stale certificate of an earlier run in the same folder
    if "certificate" in data:
        blob = dumps(data["certificate"], separators=(",", ":")).encode("utf-8")
        if len(blob) > INLINE_CERTIFICATE_BYTES:
            packed = gzip.compress(blob, compresslevel=6, mtime=0)
            side.write_bytes(packed)
            data = {**data, "certificate": {"file": CERTIFICATE_FILE, "format": "gzip-compressed JSON",
                                            "sha256": hashlib.sha256(packed).hexdigest(), "json_bytes": len(blob)}}
    path.write_text(dumps(data, indent=2) + "\n", encoding="utf-8")
    return data


def phase_figure(result: AnalysisResult, problem: Problem) -> Figure | None:
    """The phase portrait of a 2-state loop with ``V``'s level sets and the regions of the result (else ``None``)."""
    if problem.loop.n != 2:
        return None
    from nnsos.models.semialgebraic import build_loop_sets

    sets = build_loop_sets(problem.loop)
    lyap = sets.evaluator(result.lyapunov, result.lyapunov_vars) if result.lyapunov is not None else None
    regions: list[tuple[plots.StateFn, float, str]] = []
    seq = result.extra.get("sequential", {}).get("regions", [])
    for rec in seq:
        regions.append((Polynomial.from_dict(rec["sigma_q_A"]), rec["alpha_A"], f"Q^A after iteration {rec['iteration']}"))
    if result.region is not None and result.region_level is not None and not seq:
        regions.append((sets.evaluator(result.region, result.region_vars), result.region_level, "certified region"))
    if result.method in ("local", "local-sdp-only", "reduced"):
        for i, q in enumerate(problem.region):
            regions.append((-q, 0.0, f"Q (q{i} >= 0)"))
    lo, hi = problem.plot_box()
    return plots.phase_portrait(problem.loop, lo, hi, lyap, regions, title=f"{problem.name}: {result.verdict} "
                                f"({result.method})", extra_curves=problem.curves)


def make_figures(result: AnalysisResult, problem: Problem, out: Path) -> list[Path]:
    """The figures that fit the problem: phase portrait (2 states), then the problem's own ``figures``."""
    figs: list[Path] = []
    fig = phase_figure(result, problem)
    if fig is not None:
        fig.savefig(out / "phase_portrait.png", dpi=130)
        figs.append(out / "phase_portrait.png")
    figs.extend(draw(out) for draw in problem.figures)
    return figs


def write_report(result: AnalysisResult, problem: Problem, data: dict, figs: list[Path], path: Path) -> None:
    """A self-contained Markdown report next to the PNGs."""
    chk = result.checks
    lines = [f"# nnsos report: {problem.name}", "", problem.description, "",
             f"- **verdict:** `{result.verdict}`", f"- **reason:** {result.reason}",
             f"- method `{result.method}`, solver `{result.solver}` (status `{result.solver_status}`)",
             f"- SDP: {size_line(result.sdp)}",
             f"- checks: residual max {chk.get('residual_max')}, remainder Gram min eigenvalue {chk.get('gram_min_eig')}, "
             f"sound {chk.get('sound')}, simulation violations {chk.get('simulation_violations')}",
             "- timing (s): " + ", ".join(f"{k} {v:.3f}" for k, v in result.timing.items()), ""]
    if result.lyapunov is not None:
        lines += ["## Lyapunov function", "", "```", result.lyapunov.to_string(result.lyapunov_vars, 6), "```", ""]
    if "lyapunov_gram" in data:
        lines += ["Eigenvalues of P: " + ", ".join(f"{e:.4g}" for e in data["lyapunov_gram"]["P_eigenvalues"]), ""]
    if result.region is not None:
        lines += [f"## Certified region: {{p <= {result.region_level:.6g}}}", "", "```",
                  result.region.to_string(result.region_vars, 6), "```", ""]
    for key in ("certified_area_in_box", "areas", "comparison"):
        if key in data:
            lines += [f"## {key}", "", "```", json.dumps(data[key], indent=1)[:4000], "```", ""]
    if "sequential" in data:
        lines += _sequential_section(data["sequential"])
    for f in figs:
        lines += [f"![{f.stem}]({f.name})", ""]
    path.write_text("\n".join(lines), encoding="utf-8")


def _sequential_section(seq: dict) -> list[str]:
    """Algorithm 1's history as a table: the levels of problems A and B per iteration, SDP counts and sizes."""
    fmt = lambda v: f"{v:.6g}" if isinstance(v, (int, float)) else "-"  # noqa: E731
    lines = ["## Algorithm 1", "", f"{seq.get('message', '')}; SDP statuses: "
             + ", ".join(f"{k} {v}" for k, v in seq.get("statuses", {}).items()), "",
             "| iteration | alpha^A | alpha^B | SDPs so far | elapsed s | variables | largest Gram block |",
             "|---|---|---|---|---|---|---|"]
    for rec in seq.get("iterations", []):
        sizes = rec.get("sdp_sizes", {})
        alpha_b = fmt(rec["alpha_B"]) if rec.get("alpha_B") is not None else rec.get("note", "failed")
        lines.append(f"| {rec['iteration']} | {fmt(rec['alpha_A'])} | {alpha_b} | {rec['sdps_so_far']} | "
                     f"{rec['elapsed_s']:.1f} | {sizes.get('n_vars', '-')} | {max(sizes.get('psd_blocks') or [0])} |")
    lines.append("")
    for key in ("bounds_box", "regions_shrunk_points"):
        if key in seq:
            lines += [f"- {key}: {seq[key]}"]
    return lines + [""]


def write_outputs(result: AnalysisResult, problem: Problem, out: Path) -> dict:
    """Write everything for one run into ``out``; returns the JSON data."""
    out.mkdir(parents=True, exist_ok=True)
    data = write_json(result, problem, out / "result.json")
    figs = make_figures(result, problem, out)
    write_report(result, problem, data, figs, out / "report.md")
    return data
