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
         mode: str) -> None:
    """Verify a problem through the Python API (:func:`nnsos.api.verify`), save it, print the summary."""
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
    if mode == "json":
        json_line({"event": "result", "problem": problem.name, "method": result.analysis.method,
                   "verdict": result.verdict, "reason": result.reason, "certified": result.certified,
                   "result_file": str(path)})
    raise typer.Exit(0 if result.certified else 1)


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


@app.command()
@_reported
def verify(problem_file: Path = typer.Argument(..., help="problem YAML file"), method: Optional[str] = METHOD,
           solver: str = SOLVER, out: Optional[Path] = OUT, time_limit: Optional[float] = TIME_LIMIT,
           max_memory: Optional[str] = MAX_MEMORY, quiet: bool = QUIET, log_json: bool = LOG_JSON,
           debug: bool = DEBUG) -> None:
    """Verify the closed loop described by a problem file."""
    mode = _progress_mode(quiet, log_json)
    _set_max_memory(max_memory)
    from nnsos.io.problem_file import load_problem

    problem = load_problem(problem_file)
    _run(problem, method, solver, out, time_limit, mode)


@app.command()
@_reported
def example(name: Optional[str] = typer.Argument(None, help="example name (see --list)"),
            list_: bool = typer.Option(False, "--list", help="list the built-in examples"),
            variant: Optional[str] = typer.Option(None, help="variant of the example: runs <name>_<variant> "
                                                  "(e.g. pendulum_yin --variant relu32)"),
            method: Optional[str] = METHOD, solver: str = SOLVER, out: Optional[Path] = OUT,
            time_limit: Optional[float] = TIME_LIMIT, max_memory: Optional[str] = MAX_MEMORY,
            quiet: bool = QUIET, log_json: bool = LOG_JSON, debug: bool = DEBUG) -> None:
    """Run a built-in example from the paper."""
    mode = _progress_mode(quiet, log_json)
    _set_max_memory(max_memory)
    from nnsos.examples import describe, get_example

    if list_ or name is None:
        for key, text in describe().items():
            print(f"{key:16s} {text}")
        raise typer.Exit(0)
    _run(get_example(f"{name}_{variant}" if variant else name), method, solver, out, time_limit, mode)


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


def _networks(spec: str) -> tuple[tuple[int, ...], ...]:
    """``"2x5,3x8"`` (layers x width) or ``"16-8"`` (widths) -> hidden layer widths per network."""
    out = []
    for item in (s.strip() for s in spec.split(",") if s.strip()):
        try:
            if "x" in item:
                layers, width = (int(v) for v in item.split("x"))
                widths = (width,) * layers
            else:
                widths = tuple(int(v) for v in item.split("-"))
        except ValueError:
            raise NNSOSError(f"--networks: expected items like 2x16 or 16-8, got {item!r}") from None
        if not widths or min(widths) < 1:
            raise NNSOSError(f"--networks: every layer needs at least one neuron, got {item!r}")
        out.append(widths)
    return tuple(out)


@app.command()
@_reported
def bench(suites: str = typer.Option("build,scaling,reductions", help="comma-separated: build, scaling, reductions"),
          out: Path = typer.Option(Path("results/bench"), help="output folder for bench.json and bench.md"),
          networks: str = typer.Option("2x5,2x10,2x16,2x32,3x8", help="scaling networks (layers x width)"),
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
