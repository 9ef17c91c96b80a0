"""Soundness table: every loop of the soundness suite (``tests/soundness_suite.py``) with every method.

Run as ``.venv/bin/python bench/soundness_table.py [LOOP ...]``. Prints a Markdown table to stdout:
loop | truth | the verdict of each method with its wall time in seconds. A certificate that contradicts the
known truth (``GAS``/``LAS`` for an unstable loop, ``GAS`` for an only locally stable one) is marked
**FALSE**; the last lines count them and give the total time. Exit code 1 if any false certificate was found.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from nnsos.problem import METHODS, run_method  # noqa: E402
from soundness_suite import LOOPS, justification  # noqa: E402


def false_certificate(truth: str, verdict: str) -> bool:
    """A verdict that claims more than the truth allows."""
    return (truth == "unstable" and verdict in ("GAS", "LAS")) or (truth == "LAS" and verdict == "GAS")


def run_loop(name: str) -> tuple[str, list[tuple[str, float, bool]]]:
    """Truth and ``(verdict, seconds, false)`` per method (an exception shows as ``error``)."""
    cells, truth = [], ""
    for method in METHODS:
        problem, truth = LOOPS[name]()
        t0 = time.perf_counter()
        try:
            verdict = run_method(problem, method).verdict
        except Exception as exc:  # noqa: BLE001  (shown in the table, not hidden)
            verdict = f"error ({type(exc).__name__})"
        cells.append((verdict, time.perf_counter() - t0, false_certificate(truth, verdict)))
    return truth, cells


def main(argv: list[str]) -> int:
    names = argv or list(LOOPS)
    unknown = [n for n in names if n not in LOOPS]
    if unknown:
        print(f"unknown loop(s): {', '.join(unknown)}; available: {', '.join(LOOPS)}", file=sys.stderr)
        return 2
    print("| loop | truth | " + " | ".join(METHODS) + " |")
    print("|---|---|" + "---|" * len(METHODS))
    n_false, t_start = 0, time.perf_counter()
    for name in names:
        truth, cells = run_loop(name)
        out = []
        for verdict, seconds, false in cells:
            n_false += false
            text = f"**FALSE {verdict}**" if false else (f"**{verdict}**" if verdict in ("GAS", "LAS") else verdict)
            out.append(f"{text} ({seconds:.2f} s)")
        print(f"| `{name}` | {truth} | " + " | ".join(out) + " |", flush=True)
    total = time.perf_counter() - t_start
    print()
    print(f"{len(names)} loops x {len(METHODS)} methods, false certificates: {n_false}, total {total:.1f} s")
    print()
    print("Truths:")
    print()
    for name in names:
        print(f"- `{name}`: {justification(name)}")
    return 1 if n_false else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
