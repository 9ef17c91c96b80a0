"""Sinks of the progress events (:mod:`nnsos.analysis.progress`): a live display, JSON lines or nothing.

:func:`progress_sink` selects one by mode:

``live``
    On a terminal, one status line that stays at the bottom (spinner, elapsed time, method, the latest event:
    iteration and level being solved, SDPs solved, best level so far) under one permanent line per finished
    Algorithm 1 iteration, SDP started and method step. Elsewhere (CI logs, pipes) the same events as plain
    lines, without the per-level ``try`` events and without escape sequences.
``json``
    One JSON object per event on standard output: ``{"event": "progress", "t": seconds since the start,
    "stage", "message", **fields}``.
``quiet``
    Nothing.
"""
from __future__ import annotations

import json
import sys
import time
from contextlib import contextmanager
from typing import Any, Iterator

from rich.console import Console
from rich.progress import Progress as RichProgress
from rich.progress import SpinnerColumn, TextColumn, TimeElapsedColumn

from nnsos.analysis.progress import Progress, ProgressFn
from nnsos.report.writer import jsonable

MODES = ("live", "json", "quiet")
LASTING = frozenset({"method", "solve", "step", "iteration"})
"""Stages that get a permanent line in the live display (the others only update its status line)."""


def json_line(record: dict) -> None:
    """Write ``record`` as one JSON line on standard output (non-finite floats as strings) and flush it."""
    print(json.dumps(jsonable(record)), file=sys.stdout, flush=True)


class JsonLines:
    """The ``json`` sink: one JSON object per event, ``t`` in seconds since the sink was made."""

    def __init__(self) -> None:
        self.start = time.perf_counter()

    def __call__(self, event: Progress) -> None:
        json_line({"event": "progress", "t": round(time.perf_counter() - self.start, 3), "stage": event.stage,
                   "message": event.message, **event.fields})


class PlainLines:
    """The ``live`` sink off a terminal: one plain line per event except ``try`` (never wrapped)."""

    def __init__(self, console: Console) -> None:
        self.console = console

    def __call__(self, event: Progress) -> None:
        if event.stage != "try":
            self.console.print(f"  {event.message}", style="dim", markup=False, highlight=False, soft_wrap=True)


class LiveStatus:
    """The ``live`` sink on a terminal: a status line of the search's state under its permanent lines.

    The state is the union of the fields of the events since the last ``method`` event.
    """

    def __init__(self, console: Console) -> None:
        columns = SpinnerColumn(), TimeElapsedColumn(), TextColumn("{task.description}", markup=False)
        self.display = RichProgress(*columns, console=console, transient=True)
        self.task = self.display.add_task("starting", total=None)
        self.state: dict[str, Any] = {}

    def __call__(self, event: Progress) -> None:
        if event.stage == "method":
            self.state = {}
        self.state.update(event.fields)
        if event.stage in LASTING:
            self.display.console.print(f"  {event.message}", style="dim", markup=False, highlight=False)
        self.display.update(self.task, description=self.status(event))

    def status(self, event: Progress) -> str:
        """The status line: the method, the event's text, the SDPs solved and the best level so far."""
        method = str(self.state.get("method", ""))
        parts = [event.message] if event.message.startswith(f"{method}:") else [method, event.message]
        if "sdps" in self.state:
            parts.append(f"{self.state['sdps']} SDPs solved")
        if self.state.get("best_alpha") is not None:
            parts.append(f"best alpha {self.state['best_alpha']:.5g}")
        return " | ".join(p for p in parts if p)


@contextmanager
def progress_sink(mode: str, console: Console) -> Iterator[ProgressFn | None]:
    """The receiver of the progress events for ``mode`` (:data:`MODES`), live while the block runs.

    Parameters
    ----------
    mode
        ``live``, ``json`` or ``quiet``.
    console
        Where the live display and the plain lines go (standard error in the command line).

    Yields
    ------
    ProgressFn or None
        ``None`` for ``quiet``: the searches then prepare no events at all.
    """
    if mode not in MODES:
        raise ValueError(f"progress mode must be one of {', '.join(MODES)}, got {mode!r}")
    if mode == "quiet":
        yield None
    elif mode == "json":
        yield JsonLines()
    elif not console.is_terminal or console.is_dumb_terminal:
        yield PlainLines(console)
    else:
        live = LiveStatus(console)
        with live.display:
            yield live
