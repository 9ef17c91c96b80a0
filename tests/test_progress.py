"""Progress events of the searches and their sinks: the numbers they report are those of the run, and the
command line's --quiet and --log-json keep their contract (one verdict line; every stdout line JSON)."""
from __future__ import annotations

import io
import json
import subprocess
import sys
from dataclasses import replace

import pytest
from rich.console import Console

from nnsos.analysis.progress import Emitter, Progress
from nnsos.examples import get_example
from nnsos.problem import run_method, run_problem
from nnsos.report.progress import LiveStatus, PlainLines, progress_sink


def nnsos(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nnsos.cli", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def sat1d_run():
    """Algorithm 1 on sat1d (x+ = 1.5x - sat(x), a few seconds) with every event it sends."""
    events: list[Progress] = []
    result = run_method(get_example("sat1d"), "sequential", progress=events.append)
    return result, events


def test_algorithm1_events_carry_the_runs_numbers(sat1d_run):
    result, events = sat1d_run
    assert result.certified
    iterations = [e.fields for e in events if e.stage == "iteration"]
    records = result.extra["sequential"]["iterations"]
    assert [f["iteration"] for f in iterations] == [r["iteration"] for r in records] == list(range(1, len(records) + 1))
    for f, rec in zip(iterations, records):
        assert f["alpha_A"] == rec["alpha_A"] and f["alpha_B"] == rec["alpha_B"] and f["sdps"] == rec["sdps_so_far"]
    assert iterations[-1]["sdps"] == result.extra["sequential"]["sdps"]
    assert iterations[-1]["best_alpha"] == pytest.approx(result.region_level)  # the certified level
    elapsed = [f["elapsed_s"] for f in iterations]
    assert all(a < b for a, b in zip(elapsed, elapsed[1:]))
    levels = [e.fields for e in events if e.stage == "alpha"]
    assert levels and all(f["method"] == "sequential" and f["step"] in ("A", "B") for f in levels)
    assert all(isinstance(f["alpha"], float) and isinstance(f["feasible"], bool) for f in levels)
    counts = [e.fields["sdps"] for e in events if e.stage in ("try", "alpha", "iteration")]
    assert counts == sorted(counts) and counts[0] == 0  # SDPs solved so far never decrease
    tried = {a for e in events if e.stage == "try" for a in e.fields["alphas"]}
    assert {f["alpha"] for f in levels} <= tried  # every answered level was announced before it was solved
    assert any(f["feasible"] for f in levels) and any(not f["feasible"] for f in levels)


def test_global_events_report_the_programs_size():
    events: list[Progress] = []
    result = run_method(get_example("msd"), "global", progress=events.append)
    assert [e.stage for e in events] == ["build", "solve"]
    solve = events[1].fields
    assert solve["method"] == "global" and solve["sdp"] == "decrease" and solve["sdps"] == 0
    assert (solve["n_eq"], solve["n_vars"]) == (result.sdp["n_eq"], result.sdp["n_vars"])
    blocks = result.sdp["psd_blocks"]
    assert solve["psd_blocks"] == len(blocks) and solve["largest_block"] == max(blocks)


def test_comparison_methods_are_announced():
    events: list[Progress] = []
    run_problem(replace(get_example("sat1d"), compare=("local",)), "iqc", progress=events.append)
    start = next(i for i, e in enumerate(events) if e.stage == "method")
    assert events[start].fields == {"method": "local", "comparison": True}
    assert {e.fields["method"] for e in events[:start]} == {"iqc"}
    assert {e.fields["method"] for e in events[start:]} == {"local"}
    assert [e.fields["sdp"] for e in events[start:] if e.stage == "solve"] == ["local decrease", "largest sublevel"]


def test_emitter_without_receiver_counts_and_prepares_nothing():
    say = Emitter(None, method="global")
    say.solving("decrease", program=None)  # type: ignore[arg-type]  # its sizes are never asked for
    say.trying("level 1")
    assert say.sdps == 2


def _sample_events() -> list[Progress]:
    return [Progress("try", "iter 1 A: solving alpha 0.1", {"method": "sequential", "iteration": 1, "sdps": 0}),
            Progress("alpha", "iter 1 A: alpha 0.1 feasible [x]", {"method": "sequential", "sdps": 1}),
            Progress("iteration", "iter 1: alpha_A 0.1", {"method": "sequential", "sdps": 1, "best_alpha": 0.1})]


def test_plain_lines_off_a_terminal_have_no_escapes_and_no_try_events():
    buf = io.StringIO()
    sink = PlainLines(Console(file=buf, width=20))
    for event in _sample_events():
        sink(event)
    assert buf.getvalue() == "  iter 1 A: alpha 0.1 feasible [x]\n  iter 1: alpha_A 0.1\n"  # not wrapped at 20


def test_live_status_keeps_one_line_per_iteration():
    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=120)
    with progress_sink("live", console) as sink:
        assert isinstance(sink, LiveStatus)
        for event in _sample_events():
            sink(event)
        status = sink.status(_sample_events()[0])
        assert status == "sequential | iter 1 A: solving alpha 0.1 | 1 SDPs solved | best alpha 0.1"
    assert "iter 1: alpha_A 0.1" in buf.getvalue()


def test_unknown_mode_is_refused():
    with pytest.raises(ValueError, match="progress mode"):
        with progress_sink("loud", Console()):
            pass


def test_log_json_lines_end_with_the_result(tmp_path):
    res = nnsos("example", "sat1d", "--method", "sequential", "--log-json", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    lines = [json.loads(line) for line in res.stdout.splitlines()]
    *progress, last = lines
    assert progress and all(r["event"] == "progress" for r in progress)
    assert {"iteration", "alpha", "try"} <= {r["stage"] for r in progress}
    times = [r["t"] for r in progress]
    assert times == sorted(times)
    data = json.loads((tmp_path / "result.json").read_text())
    assert last == {"event": "result", "problem": "sat1d", "method": "sequential", "verdict": data["verdict"],
                    "reason": data["reason"], "certified": True, "result_file": str(tmp_path / "result.json")}
    assert "verdict LAS" in res.stderr and "iter 1" not in res.stderr  # human text on stderr, no progress there


def test_quiet_prints_only_the_verdict(tmp_path):
    res = nnsos("example", "msd", "--quiet", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert res.stdout == ""
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("verdict GAS: ")


def test_quiet_and_log_json_exclude_each_other(tmp_path):
    res = nnsos("example", "msd", "--quiet", "--log-json", "--out", str(tmp_path))
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.strip().count("\n") == 0 and "--quiet and --log-json" in res.stderr
    assert not (tmp_path / "result.json").exists()
