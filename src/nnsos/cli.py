"""Command line: ``nnsos verify | example | check``.

Exit codes: 0 stability certified, 1 not certified, 2 bad input or internal error (one line on stderr;
``--debug`` shows the traceback).
"""
from __future__ import annotations

import functools
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Callable, Optional

os.environ.setdefault("OMP_NUM_THREADS", "1")

import typer  # noqa: E402
from rich.console import Console  # noqa: E402

from nnsos.errors import NNSOSError  # noqa: E402

app = typer.Typer(add_completion=False, no_args_is_help=True, help="SOS stability verification of neural-network control loops.")
console = Console(stderr=True)


def _fail(exc: BaseException, debug: bool) -> None:
    if debug:
        traceback.print_exc()
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    kind = "error" if isinstance(exc, NNSOSError) else f"internal error ({type(exc).__name__})"
    print(f"nnsos: {kind}: {msg}", file=sys.stderr)
    raise typer.Exit(2)


def _reported(command: Callable) -> Callable:
    """Every failure of a command becomes one line on stderr and exit code 2 (traceback with ``--debug``)."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except typer.Exit:
            raise
        except Exception as exc:  # noqa: BLE001 - the command-line contract: no traceback unless --debug
            _fail(exc, kwargs.get("debug", False))

    return wrapper


def _set_max_memory(value: Optional[str]) -> None:
    """``--max-memory``: validated, then exported so that worker processes inherit it (:mod:`nnsos.sos.size`)."""
    if value is not None:
        from nnsos.sos.size import ENV_VAR, parse_bytes

        os.environ[ENV_VAR] = str(parse_bytes(value, "--max-memory"))


def _progress_mode(quiet: bool, log_json: bool) -> str:
    """``--quiet`` / ``--log-json`` as a mode of :func:`nnsos.report.progress.progress_sink`."""
    if quiet and log_json:
        raise NNSOSError("--quiet and --log-json exclude each other; give at most one")
    return "quiet" if quiet else ("json" if log_json else "live")


def _run(problem, method: Optional[str], solver: str, out: Optional[Path], time_limit: Optional[float],
         mode: str, profile: bool = False) -> None:
    """Verify a problem through the Python API (:func:`nnsos.api.verify`), save it, print the summary (and with
    ``profile`` the table of :func:`print_profile`, also appended to ``report.md``)."""
    from nnsos.api import verify
    from nnsos.problem import METHODS
    from nnsos.report.progress import json_line, progress_sink
    from nnsos.solvers.base import get_backend

    out = out or Path("results") / problem.name
    method = method or problem.method
    if method not in METHODS:
        raise NNSOSError(f"unknown method {method!r}; choose one of: {', '.join(METHODS)}")
    get_backend(solver)
    details = Console(stderr=True, quiet=mode == "quiet")
    details.print(f"[bold]nnsos[/bold] {problem.name}: method [cyan]{method}[/cyan], solver [cyan]{solver}[/cyan]")
    t0 = time.perf_counter()
    with progress_sink(mode, console) as progress:
        result = verify(problem, method, solver=solver, time_limit=time_limit, progress=progress)
    path = result.save(out)
    colour = "green" if result.certified else "yellow"
    console.print(f"verdict [bold {colour}]{result.verdict}[/bold {colour}]: {result.reason}", soft_wrap=True)
    for line in result.summary()[1:]:
        details.print(f"  {line}", soft_wrap=True)
    details.print(f"  wrote {path}, {out / 'report.md'} ({time.perf_counter() - t0:.2f}s)", soft_wrap=True)
    if profile:
        a = result.analysis
        print_profile({"solves": a.extra.get("solves", []), "timing": a.timing, "sdp": a.sdp}, out / "report.md")
    if mode == "json":
        json_line({"event": "result", "problem": problem.name, "method": result.analysis.method,
                   "verdict": result.verdict, "reason": result.reason, "certified": result.certified,
                   "result_file": str(path)})
    raise typer.Exit(0 if result.certified else 1)


PROFILE_COLUMNS = (("certificate", "SDP"), ("status", "status"), ("iterations", "iter"), ("s_per_iteration", "s/iter"),
                   ("assemble_s", "asm s"), ("presolve_s", "pre s"), ("facial_removed", "facial cut"),
                   ("solve_s", "solver s"), ("refine_s", "refine s"), ("rows", "rows"), ("psd_scalars", "PSD scalars"))
"""``(key, header)`` of the ``--profile`` table; ``facial cut`` counts the monomials facial reduction removed."""


def _number(value: object) -> str:
    """A recorded number for the profile table: seconds to 3 decimals (1 from 10 s on), ``-`` when not recorded."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 10 else f"{value:.1f}"
    return str(value)


def profile_rows(doc: dict) -> list[dict[str, str]]:
    """One row per entry of a result document's ``solves`` (formatted, ``-`` where a number is not recorded).

    Each entry has ``certificate``, ``status``, ``iterations`` and ``timing`` (``assemble_s``, ``presolve_s``,
    ``solve_s``, ``refine_s``); ``rows`` and ``psd_scalars`` come from an entry's ``sizes`` (``n_eq``, ``psd_blocks``) and the
    facial reduction's count from its ``facial_reduction`` (``removed_monomials``) where the entry records them.
    """
    from nnsos.bench.common import psd_scalars

    rows = []
    for entry in doc.get("solves") or []:
        timing, sizes = entry.get("timing") or {}, entry.get("sizes") or {}
        iterations, solve_s = entry.get("iterations"), timing.get("solve_s")
        blocks = sizes.get("psd_blocks")
        values = {"certificate": entry.get("certificate"), "status": entry.get("status"), "iterations": iterations,
                  "s_per_iteration": solve_s / iterations if iterations and solve_s is not None else None,
                  "assemble_s": timing.get("assemble_s"), "presolve_s": timing.get("presolve_s"),
                  "facial_removed": (entry.get("facial_reduction") or {}).get("removed_monomials"),
                  "solve_s": solve_s, "refine_s": timing.get("refine_s"), "rows": sizes.get("n_eq"),
                  "psd_scalars": psd_scalars(blocks) if blocks is not None else None}
        rows.append({key: _number(values[key]) for key, _ in PROFILE_COLUMNS})
    return rows


def profile_totals(doc: dict) -> str:
    """The run's build/solve/check/total seconds (``timing``), their overhead ratio ``(build + check) / solve`` and
    the size of the main program as built (``sdp``), in one line."""
    from nnsos.bench.common import psd_scalars
    from nnsos.bench.scaling import overhead_ratio

    timing, sdp = doc.get("timing") or {}, doc.get("sdp") or {}
    blocks = sdp.get("psd_blocks")
    spent = ", ".join(f"{k[:-2]} {_number(timing.get(k))} s" for k in ("build_s", "solve_s", "check_s", "total_s"))
    return (f"run: {spent}; (build+check)/solve {_number(overhead_ratio(timing))}; main program as built: "
            f"{_number(len(blocks) if blocks is not None else None)} PSD blocks, "
            f"{_number(psd_scalars(blocks) if blocks is not None else None)} PSD scalars, "
            f"{_number(sdp.get('n_eq'))} rows, {_number(sdp.get('n_vars'))} variables")


def print_profile(doc: dict, report: Path | None = None) -> None:
    """``--profile``: the table of :func:`profile_rows` and the line of :func:`profile_totals` on stderr; with
    ``report``, both appended to that Markdown file as a section ``Profile``."""
    from rich import box
    from rich.table import Table

    from nnsos.bench.common import markdown_table

    rows, totals = profile_rows(doc), profile_totals(doc)
    table = Table(title="SDPs solved", title_justify="left", box=box.SIMPLE_HEAD, padding=0,
                  pad_edge=False)
    for key, header in PROFILE_COLUMNS:  # headers break at spaces; fold, never truncate, so that no digit is hidden
        table.add_column(header.replace(" ", "\n"), justify="left" if key in ("certificate", "status") else "right",
                         overflow="fold", no_wrap=key == "certificate")
    for row in rows:
        table.add_row(*(row[key] for key, _ in PROFILE_COLUMNS))
    console.print(table)
    console.print(totals, markup=False, highlight=False, soft_wrap=True)
    if report is not None and report.exists():
        section = f"\n## Profile\n\n{markdown_table(rows, list(PROFILE_COLUMNS))}\n\n{totals}\n"
        report.write_text(report.read_text(encoding="utf-8") + section, encoding="utf-8")


METHOD = typer.Option(None, help="global | local | local-sdp-only | reduced | sequential | iqc")
SOLVER = typer.Option("clarabel", help="clarabel | scs | cvxopt | mosek")
OUT = typer.Option(None, help="output folder (default results/<name>/)")
TIME_LIMIT = typer.Option(None, help="solver time limit per SDP, seconds")
MAX_MEMORY = typer.Option(None, help="memory limit of one SDP, e.g. 8G (default: half the available memory); "
                          "larger programs end not_certified before they are built")
DEBUG = typer.Option(False, help="show tracebacks")
QUIET = typer.Option(False, "--quiet", help="no progress and no summary: only the verdict line (stderr)")
LOG_JSON = typer.Option(False, "--log-json", help="progress as JSON lines on stdout, then one line "
                        '{"event": "result", "verdict", "reason", "result_file", ...}; human text stays on stderr')
PROFILE = typer.Option(False, "--profile", help="after the run, a table of every SDP solved (status, iterations, "
                       "assembly/presolve/solver seconds) and the run's build/solve/check totals (stderr; also "
                       "appended to report.md)")


@app.command()
@_reported
def verify(problem_file: Path = typer.Argument(..., help="problem YAML file"), method: Optional[str] = METHOD,
           solver: str = SOLVER, out: Optional[Path] = OUT, time_limit: Optional[float] = TIME_LIMIT,
           max_memory: Optional[str] = MAX_MEMORY, quiet: bool = QUIET, log_json: bool = LOG_JSON,
           profile: bool = PROFILE, debug: bool = DEBUG) -> None:
    """Verify the closed loop described by a problem file."""
    mode = _progress_mode(quiet, log_json)
    _set_max_memory(max_memory)
    from nnsos.io.problem_file import load_problem

    problem = load_problem(problem_file)
    _run(problem, method, solver, out, time_limit, mode, profile)


@app.command()
@_reported
def example(name: Optional[str] = typer.Argument(None, help="example name (see --list)"),
            list_: bool = typer.Option(False, "--list", help="list the built-in examples"),
            variant: Optional[str] = typer.Option(None, help="variant of the example: runs <name>_<variant> "
                                                  "(e.g. pendulum_yin --variant relu32; tanh32 is "
                                                  "pendulum_yin itself)"),
            method: Optional[str] = METHOD, solver: str = SOLVER, out: Optional[Path] = OUT,
            time_limit: Optional[float] = TIME_LIMIT, max_memory: Optional[str] = MAX_MEMORY,
            quiet: bool = QUIET, log_json: bool = LOG_JSON, profile: bool = PROFILE, debug: bool = DEBUG) -> None:
    """Run a built-in example from the paper."""
    mode = _progress_mode(quiet, log_json)
    _set_max_memory(max_memory)
    from nnsos.examples import describe, example_name, get_example

    if list_ or name is None:
        for key, text in describe().items():
            print(f"{key:16s} {text}")
        raise typer.Exit(0)
    _run(get_example(example_name(name, variant)), method, solver, out, time_limit, mode, profile)


@app.command()
@_reported
def check(result_file: Path = typer.Argument(..., help="result.json written by verify/example"),
          out: Optional[Path] = typer.Option(None, help="write the re-check report to this JSON file"),
          samples: int = typer.Option(20_000, help="re-simulation and falsification samples"),
          starts: int = typer.Option(20, help="local minimisations of the decrease margin"),
          seed: int = typer.Option(20_251_212, help="random seed of the re-check"),
          debug: bool = DEBUG) -> None:
    """Re-check a saved certificate from scratch (separate code path), re-simulate and try to falsify it."""
    import json

    from nnsos.check.recheck import recheck
    from nnsos.io.documents import load_result
    from nnsos.report.writer import jsonable
    from nnsos.sources import rebuild

    data = load_result(result_file)
    if samples < 1 or starts < 0:
        raise NNSOSError(f"--samples must be positive and --starts non-negative, got {samples}, {starts}")
    t0 = time.perf_counter()
    rep = recheck(data, samples=samples, seed=seed, starts=starts, rebuild=rebuild)
    console.print(f"[bold]nnsos check[/bold] {result_file}: problem {rep['problem']}, claimed {rep['claimed']} "
                  f"({rep['method']})")
    for ident in rep["identities"]:
        console.print(f"  identity {ident['certificate']}.{ident['name']} ({ident['kind']}): sound {ident['sound']}  "
                      f"residual_max {ident['residual_max']}  gram_min_eig {ident['gram_min_eig']}  "
                      f"margin_needed {ident['margin_needed']}" + (f"  [{ident['reason']}]" if ident["reason"] else ""))
    if rep["simulation"] is not None:
        sim, fal = rep["simulation"], rep["falsification"]
        console.print(f"  simulation {sim['n_samples']} samples x {sim['steps']} steps: violations {sim['violations']}")
        console.print(f"  falsification {fal['samples']} samples + {fal['starts']} local searches: violations "
                      f"{fal['violations']}, worst margin {fal['worst_margin']:.3g}")
    ok = rep["verdict"] == "confirmed"
    colour = "green" if ok else "red"
    console.print(f"check [bold {colour}]{rep['verdict']}[/bold {colour}]: {rep['reason']} "
                  f"({time.perf_counter() - t0:.2f}s)")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(jsonable(rep), indent=2) + "\n", encoding="utf-8")
        console.print(f"  wrote {out}")
    raise typer.Exit(0 if ok else 1)


@app.command()
@_reported
def batch(spec: str = typer.Argument(..., help="a folder of problem YAML files, or a glob pattern"),
          out: Path = typer.Option(Path("results/batch"), help="output folder (one subfolder per problem)"),
          workers: int = typer.Option(2, help="local worker processes"), method: Optional[str] = METHOD,
          solver: str = SOLVER,
          cluster: Optional[str] = typer.Option(None, help="Dask scheduler address (tcp://host:8786) instead of local processes"),
          debug: bool = DEBUG) -> None:
    """Verify many problem files on a local process pool (or a Dask cluster); writes summary.json and summary.md."""
    from nnsos.batch import problem_files, run_batch

    files = problem_files(spec)
    if workers < 1:
        raise NNSOSError(f"--workers must be at least 1, got {workers}")
    where = f"Dask scheduler {cluster}" if cluster else f"{workers} workers"
    console.print(f"[bold]nnsos batch[/bold]: {len(files)} problem files, {where}")
    rows = run_batch(files, out, workers, method, solver, cluster)
    for r in rows:
        console.print(f"  {r['problem']:24s} {r['verdict']:14s} {r['total_s']:7.2f}s  {r['reason'][:70]}")
    console.print(f"  wrote {out / 'summary.json'}, {out / 'summary.md'}")
    raise typer.Exit(0 if all(r["verdict"] in ("GAS", "LAS") for r in rows) else 1)


def _networks(spec: str) -> tuple[tuple[int, ...] | str, ...]:
    """``"2x5,3x8"`` (layers x width) or ``"16-8"`` (widths) -> hidden layer widths per network; names of
    :data:`nnsos.bench.scaling.NAMED_ROWS` (``relu32_global``) stay names."""
    from nnsos.bench.scaling import NAMED_ROWS

    out: list[tuple[int, ...] | str] = []
    for item in (s.strip() for s in spec.split(",") if s.strip()):
        if item in NAMED_ROWS:
            out.append(item)
            continue
        try:
            if "x" in item:
                layers, width = (int(v) for v in item.split("x"))
                widths = (width,) * layers
            else:
                widths = tuple(int(v) for v in item.split("-"))
        except ValueError:
            raise NNSOSError(f"--networks: expected items like 2x16 or 16-8 or one of {', '.join(NAMED_ROWS)}, "
                             f"got {item!r}") from None
        if not widths or min(widths) < 1:
            raise NNSOSError(f"--networks: every layer needs at least one neuron, got {item!r}")
        out.append(widths)
    return tuple(out)


@app.command()
@_reported
def bench(suites: str = typer.Option("build,scaling,reductions", help="comma-separated: build, scaling, reductions"),
          out: Path = typer.Option(Path("results/bench"), help="output folder for bench.json and bench.md"),
          networks: str = typer.Option("2x5,2x10,2x16,2x32,3x8", help="scaling networks (layers x width), "
                                        "and whole-run rows by name: relu32_global"),
          budget: float = typer.Option(420.0, help="Algorithm 1 wall-clock budget per network, seconds"),
          debug: bool = DEBUG) -> None:
    """Benchmarks: build time against SumOfSquares.py, scaling with network size, reductions on/off."""
    from nnsos.bench.suite import check_suites, run_suite

    if budget <= 0:
        raise NNSOSError(f"--budget must be positive, got {budget}")
    names = tuple(s.strip() for s in suites.split(",") if s.strip())
    check_suites(names)
    nets = _networks(networks)
    console.print(f"[bold]nnsos bench[/bold]: {', '.join(names)}")
    run_suite(names, out, budget, nets, progress=lambda line: console.print(f"  {line}", markup=False, highlight=False))
    console.print(f"  wrote {out / 'bench.json'}, {out / 'bench.md'}")


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
