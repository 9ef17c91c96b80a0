"""``nnsos.verify``: one call from a loop to a checked verdict, and the :class:`Result` it returns.

The command line (``nnsos verify``, ``nnsos example``) runs through :func:`verify` and :meth:`Result.save` too:
problem files, built-in examples and loops built in Python take one path to a verdict.
"""
from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from nnsos.analysis.claim import size_line
from nnsos.analysis.progress import ProgressFn
from nnsos.analysis.result import AnalysisResult
from nnsos.api.loop import Loop, exact_text
from nnsos.errors import InputError
from nnsos.problem import Problem, run_problem
from nnsos.report.writer import result_document, write_outputs

__all__ = ["Result", "verify", "load"]


def load(path: str | Path) -> Problem:
    """A problem file (YAML), validated (:func:`nnsos.io.problem_file.load_problem`)."""
    from nnsos.io.problem_file import load_problem

    return load_problem(path)


def _problem(target: Loop | Problem | str | Path, method: str | None, box: Any, region: Sequence[Any] | None,
             options: dict) -> Problem:
    """The problem to run: a loop with the given analysis section, or a problem (file) with its own."""
    if isinstance(target, (str, Path)):
        target = load(target)
    if isinstance(target, Problem):
        given = sorted(k for k, v in {"box": box, "region": region, **options}.items() if v is not None)
        if given:
            raise InputError(f"verify: {', '.join(given)} apply to a Loop; a problem carries its own analysis "
                             "settings (edit its 'analysis' section)")
        return target
    if not isinstance(target, Loop):
        raise InputError(f"verify: expected a Loop, a Problem or a problem-file path, got {type(target).__name__}")
    from nnsos.io.problem_file import problem_from_dict

    analysis: dict = {k: v for k, v in options.items() if v is not None}
    if method is not None:
        analysis["method"] = method
    if box is not None:
        analysis["box"] = np.asarray(box, dtype=float).tolist()
    if region is not None:
        analysis["region"] = [exact_text(q) for q in region]
    document = target.with_analysis(analysis)
    problem = problem_from_dict(document)
    problem.source = {"document": document}
    return problem


def verify(target: Loop | Problem | str | Path, method: str | None = None, *, solver: str = "clarabel",
           box: Any = None, region: Sequence[Any] | None = None, time_limit: float | None = None,
           progress: ProgressFn | None = None, **options: Any) -> "Result":
    """Verify a closed loop: search a certificate, check it independently, decide.

    Parameters
    ----------
    target
        A :class:`~nnsos.api.loop.Loop`, a :class:`~nnsos.problem.Problem` (built-in examples,
        ``nnsos.examples.get_example``) or the path of a problem file.
    method
        ``global`` (eq:GlobalCondition), ``local`` and ``local-sdp-only`` (the two-step local method),
        ``reduced``, ``sequential`` (Algorithm 1) or ``iqc``; default: the problem's, else ``global``.
    solver
        ``clarabel`` (default), ``scs``, ``cvxopt`` or ``mosek``.
    box
        One ``[lo, hi]`` row per state: where plots are drawn and the simulation check samples (and iqc's
        default box of cuts; Algorithm 1 and the two-step methods take theirs from ``bounds_box``).
    region
        Expressions ``q_i(x) >= 0`` (sympy or text) of the region ``Q`` the local methods work in.
    time_limit
        Solver time limit per SDP, seconds.
    progress
        Receives the progress events of long searches.
    **options
        Further entries of the problem file's ``analysis`` section, validated by the same schema:
        ``lyapunov_degree=4``, ``sequential={"max_iterations": 5}``, ``iqc={...}``, ``reductions={...}``.

    Returns
    -------
    Result
        ``GAS``/``LAS`` only after the independent check, else ``not_certified`` with the reason.
    """
    problem = _problem(target, method, box, region, options)
    from nnsos.solvers.base import get_backend

    get_backend(solver)
    opts = {"time_limit": time_limit} if time_limit else None
    return Result(problem, run_problem(problem, method, solver, opts, progress=progress))


def _sympy(poly_dict: dict) -> Any:
    """A ``{vars, exponents, coefficients}`` polynomial as a sympy expression."""
    import sympy

    syms = sympy.symbols(poly_dict["vars"])
    return sympy.Add(*[float(c) * sympy.Mul(*[s ** int(e) for s, e in zip(syms, exps)])
                       for c, exps in zip(poly_dict["coefficients"], poly_dict["exponents"])])


class Result:
    """What :func:`verify` returns: the verdict, the certificate and ways to look at it.

    Attributes
    ----------
    problem
        The problem that was run (its loop, box and settings).
    analysis
        The raw :class:`~nnsos.analysis.result.AnalysisResult`.
    """

    def __init__(self, problem: Problem, analysis: AnalysisResult) -> None:
        self.problem, self.analysis = problem, analysis

    verdict = property(lambda self: self.analysis.verdict, doc="``GAS``, ``LAS`` or ``not_certified``.")
    reason = property(lambda self: self.analysis.reason, doc="Why: what was proven, or what failed.")
    certified = property(lambda self: self.analysis.certified, doc="The verdict is ``GAS`` or ``LAS``.")

    @property
    def json(self) -> dict:
        """The ``result.json`` document (:func:`nnsos.report.writer.result_document`)."""
        return result_document(self.analysis, self.problem)

    @property
    def V(self) -> Any:
        """The Lyapunov function as a sympy expression in the states (and lifted neuron outputs, see
        ``json["lifting"]``), or ``None`` when not certified."""
        a = self.analysis  # what result.json writes as "lyapunov", without building the whole document
        return _sympy(a.lyapunov.to_dict(a.lyapunov_vars)) if a.certified and a.lyapunov is not None else None

    @property
    def region(self) -> Any:
        """The certified region as a sympy relation ``p(x) <= level`` (local verdicts), else ``None``."""
        import sympy

        a = self.analysis
        if not a.certified or a.region is None or a.region_level is None:
            return None
        return sympy.Le(_sympy(a.region.to_dict(a.region_vars)), float(a.region_level), evaluate=False)

    def plot(self) -> Any:
        """The phase portrait with ``V``'s level sets and the certified region (2-state loops): a matplotlib
        ``Figure``, which a notebook displays."""
        from nnsos.report.writer import phase_figure

        fig = phase_figure(self.analysis, self.problem)
        if fig is None:
            raise InputError(f"plot: a phase portrait needs 2 states, the loop has {self.problem.loop.n}")
        return fig

    def save(self, folder: str | Path | None = None) -> Path:
        """Write ``result.json``, ``report.md``, the figures and (for a loop built in Python) ``problem.yaml``
        into ``folder`` (default ``results/<name>``); returns the path of ``result.json``."""
        out = Path(folder) if folder is not None else Path("results") / self.problem.name
        write_outputs(self.analysis, self.problem, out)
        document = self.problem.source.get("document")
        if document is not None:
            import yaml

            (out / "problem.yaml").write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
        return out / "result.json"

    def check(self, samples: int = 20_000, seed: int = 20_251_212, starts: int = 20) -> dict:
        """Re-check the certificate from scratch (``nnsos check``): the loop is rebuilt from the result's
        ``source``, the identities re-proven, the loop re-simulated and falsification tried; returns the report
        (``verdict`` ``confirmed`` or ``rejected``)."""
        from nnsos.check.recheck import recheck
        from nnsos.sources import rebuild

        from nnsos.report.writer import dumps

        return recheck(json.loads(dumps(self.json)), samples=samples, seed=seed, starts=starts, rebuild=rebuild)

    def summary(self) -> list[str]:
        """The lines the command line prints."""
        a, chk = self.analysis, self.analysis.checks
        return [f"verdict {a.verdict}: {a.reason}", f"sdp {size_line(a.sdp)}, solver_status {a.solver_status}",
                f"residual_max {chk.get('residual_max')}  gram_min_eig {chk.get('gram_min_eig')}  "
                f"sound {chk.get('sound')}  simulation_violations {chk.get('simulation_violations')}",
                "timing " + ", ".join(f"{k} {v:.3f}s" for k, v in a.timing.items())]

    def __repr__(self) -> str:
        return f"<nnsos.Result {self.problem.name}: {self.verdict} ({self.analysis.method})>"

    def _repr_html_(self) -> str:
        """Jupyter: the verdict, reason, method, timing and ``V``."""
        rows = [("verdict", f"<b>{self.verdict}</b>"), ("reason", html.escape(self.reason)),
                ("method", f"{self.analysis.method} ({self.analysis.solver}, {self.analysis.solver_status})"),
                ("time", f"{self.analysis.timing.get('total_s', 0.0):.2f} s")]
        rows += [(name, html.escape(str(value))[:2000]) for name, value in (("V", self.V), ("region", self.region))
                 if value is not None]
        body = "".join(f"<tr><th style='text-align:left'>{k}</th><td style='text-align:left'>{v}</td></tr>"
                       for k, v in rows)
        return f"<table><caption>nnsos: {html.escape(self.problem.name)}</caption>{body}</table>"
