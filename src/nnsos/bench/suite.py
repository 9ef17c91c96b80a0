"""``nnsos bench``: run the benchmark suites and write ``bench.json`` and ``bench.md``."""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path
from typing import Callable

from nnsos.errors import InputError
from nnsos.report.writer import jsonable

SUITES = ("build", "scaling", "reductions")


def check_suites(suites: tuple[str, ...]) -> None:
    """:class:`~nnsos.errors.InputError` naming any unknown suite."""
    unknown = [s for s in suites if s not in SUITES]
    if unknown or not suites:
        raise InputError(f"unknown benchmark suites {unknown or list(suites)}; choose from {', '.join(SUITES)}")


def run_suite(suites: tuple[str, ...], out_dir: Path, budget_s: float = 420.0,
              networks: tuple[tuple[int, ...] | str, ...] | None = None,
              progress: Callable[[str], None] = print) -> dict:
    """Run the named suites in order; writes ``out_dir/bench.json`` and ``out_dir/bench.md``.

    ``networks`` are the scaling suite's rows: hidden layer widths, or names of
    :data:`nnsos.bench.scaling.NAMED_ROWS` (default :data:`nnsos.bench.scaling.NETWORKS`)."""
    check_suites(suites)
    result: dict = {"machine": {"python": platform.python_version(), "processor": platform.machine(),
                                "cpus": __import__("os").cpu_count()}, "suites": {}}
    parts = []
    for name in suites:
        t0 = time.perf_counter()
        if name == "build":
            from nnsos.bench.build import run_build

            res = run_build(progress)
            parts.append("## Build time against SumOfSquares.py (and Drake)\n\n" + "\n".join(f"    {l}" for l in res["lines"]))
        elif name == "scaling":
            from nnsos.bench import scaling

            res = scaling.run_scaling(networks or scaling.NETWORKS, budget_s, progress=progress)
            parts.append("## Scaling with network size\n\n" + scaling.markdown(res))
        else:
            from nnsos.bench import reductions

            res = reductions.run_reductions(progress=progress)
            parts.append("## Reductions on against off (MPC-imitation network)\n\n" + reductions.markdown(res))
        res["seconds"] = time.perf_counter() - t0
        result["suites"][name] = res
        out_dir.mkdir(parents=True, exist_ok=True)  # written after every suite, so a long run keeps what it has
        (out_dir / "bench.json").write_text(json.dumps(jsonable(result), indent=1))
        (out_dir / "bench.md").write_text("# nnsos benchmarks\n\n" + "\n\n".join(parts) + "\n")
    return result
