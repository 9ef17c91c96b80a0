"""``--profile`` (one table row per SDP solved, from result.json ``solves``) and the scaling suite's named rows."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from nnsos.bench import scaling
from nnsos.cli import PROFILE_COLUMNS, _networks, _number, app, profile_rows, profile_totals
from nnsos.errors import NNSOSError
from nnsos.examples.benchmarks import data_dir

ROOT = Path(__file__).resolve().parents[1]
WIDE = {"COLUMNS": "200"}  # no folded cells: one table line per row


def _table_rows(text: str) -> list[list[str]]:
    """The body of the rich table ``SDPs solved``: the cells of each line between its rule and the blank line."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("SDPs solved"))
    rule = next(i for i in range(start, len(lines)) if set(lines[i].strip()) == {"─"})
    body = []
    for line in lines[rule + 1:]:
        if not line.strip():
            break
        body.append(line.split())
    return body


def test_profile_table_matches_result_json(tmp_path):
    res = CliRunner().invoke(app, ["verify", str(ROOT / "problems" / "msd.yaml"), "--out", str(tmp_path),
                                   "--profile", "--quiet"], env=WIDE)
    assert res.exit_code in (0, 1), res.output  # a verdict either way, never an error
    doc = json.loads((tmp_path / "result.json").read_text())
    solves = doc["solves"]
    assert solves, "the global method solves at least one SDP"
    rows = _table_rows(res.stderr)
    assert len(rows) == len(solves)
    for cells, entry in zip(rows, solves):
        assert len(cells) == len(PROFILE_COLUMNS)
        assert cells[0] == entry["certificate"] and cells[1] == entry["status"]
        assert int(cells[2]) == entry["iterations"]
        assert cells[7] == _number(entry["timing"]["solve_s"]) and cells[8] == _number(entry["timing"]["refine_s"])
        assert cells[3] == _number(entry["timing"]["solve_s"] / entry["iterations"])
    timing = doc["timing"]
    assert f"total {_number(timing['total_s'])} s" in res.stderr
    ratio = (timing["build_s"] + timing["check_s"]) / timing["solve_s"]
    assert f"(build+check)/solve {_number(ratio)}" in res.stderr
    report = (tmp_path / "report.md").read_text()
    section = report[report.index("## Profile"):]
    md_rows = [line for line in section.splitlines() if line.startswith(f"| {solves[0]['certificate']} |")]
    assert len(md_rows) == 1 and f"| {solves[0]['iterations']} |" in md_rows[0]


def test_profile_rows_show_only_recorded_numbers():
    doc = {"solves": [{"certificate": "decrease", "status": "optimal", "iterations": 20,
                       "timing": {"assemble_s": 0.25, "presolve_s": 0.125, "solve_s": 2.0},
                       "sizes": {"psd_blocks": [2, 3, 10], "n_eq": 77},
                       "facial_reduction": {"removed_monomials": 4}},
                      {"certificate": "positivity", "status": "infeasible", "iterations": 0,
                       "timing": {"solve_s": 0.5}}],
           "timing": {"build_s": 1.0, "solve_s": 4.0, "check_s": 3.0, "total_s": 8.0},
           "sdp": {"psd_blocks": [2, 3], "n_eq": 12, "n_vars": 30}}
    full, bare = profile_rows(doc)
    assert full == {"certificate": "decrease", "status": "optimal", "iterations": "20", "s_per_iteration": "0.100",
                    "assemble_s": "0.250", "presolve_s": "0.125", "facial_removed": "4", "solve_s": "2.000",
                    "refine_s": "-", "rows": "77", "psd_scalars": str(3 + 6 + 55)}
    assert bare["s_per_iteration"] == "-"  # no iterations: no seconds per iteration
    assert [bare[k] for k in ("assemble_s", "presolve_s", "facial_removed", "rows", "psd_scalars")] == ["-"] * 5
    totals = profile_totals(doc)
    assert "build 1.000 s, solve 4.000 s, check 3.000 s, total 8.000 s" in totals
    assert "(build+check)/solve 1.000;" in totals and "2 PSD blocks, 9 PSD scalars, 12 rows, 30 variables" in totals
    assert "(build+check)/solve -" in profile_totals({"timing": {"build_s": 1.0}})


FAKE_RELU32 = {"network": scaling.RELU32_LABEL, "name": "relu32_global", "verdict": "GAS", "build_s": 41.5,
               "solve_s": 20.0, "check_s": 38.5, "total_s": 100.0, "overhead_ratio": 4.0, "solver_iterations": 31,
               "peak_rss_mb": 1312, "write_s": 5.21, "outputs_mb": 57.25, "psd_blocks": 4353, "psd_scalars": 98765, "rows": 123456}


def test_markdown_renders_the_relu32_row():
    text = scaling.markdown({"rows": [], "named_rows": [FAKE_RELU32], "growth_exponents": {}, "budget_s": 420.0})
    header = next(line for line in text.splitlines() if line.startswith("| row |"))
    row = next(line for line in text.splitlines() if line.startswith(f"| {scaling.RELU32_LABEL} |"))
    cells = dict(zip([c.strip() for c in header.strip("|").split("|")], [c.strip() for c in row.strip("|").split("|")]))
    assert cells == {"row": scaling.RELU32_LABEL, "verdict": "GAS", "build s": "41.5", "solve s": "20",
                     "check s": "38.5", "total s": "100", "(build+check)/solve": "4", "solver iter": "31",
                     "peak RSS MB": "1312", "write s": "5.21",
                     "outputs MB": "57.2", "PSD blocks": "4353", "PSD scalars": "98765",
                     "rows": "123456"}
    assert "Growth exponents" not in text  # no network rows, no fit


def test_overhead_ratio():
    assert scaling.overhead_ratio({"build_s": 3.0, "solve_s": 2.0, "check_s": 1.0}) == 2.0
    assert scaling.overhead_ratio({"build_s": 3.0, "solve_s": 0.0}) is None


def test_networks_option_accepts_named_rows():
    assert _networks("2x5, relu32_global,16-8") == ((5, 5), "relu32_global", (16, 8))
    with pytest.raises(NNSOSError, match="relu32_global"):
        _networks("relu64_global")


def test_bench_runs_the_named_row(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setitem(scaling.NAMED_ROWS, "relu32_global", lambda progress: calls.append(1) or dict(FAKE_RELU32))
    monkeypatch.setattr(scaling, "run_network", lambda *a, **k: pytest.fail("no network row was asked for"))
    res = CliRunner().invoke(app, ["bench", "--suites", "scaling", "--networks", "relu32_global",
                                   "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert calls == [1]
    data = json.loads((tmp_path / "bench.json").read_text())["suites"]["scaling"]
    assert data["rows"] == [] and data["named_rows"][0]["solver_iterations"] == 31
    assert f"| {scaling.RELU32_LABEL} | GAS |" in (tmp_path / "bench.md").read_text()


def test_relu32_global_is_the_linearised_pendulum():
    problem = scaling.relu32_global_problem()
    folder = data_dir("pendulum-yin2021") / "relu32"
    w1, w2, w3 = (np.loadtxt(folder / f"W{i}.csv", delimiter=",", ndmin=2) for i in (1, 2, 3))
    x = np.random.default_rng(3).uniform(*problem.box, size=(100, 2))
    u = (np.maximum(np.maximum(x @ w1.T, 0.0) @ w2.T, 0.0) @ w3.T)[:, 0]
    dt, g, m, length, mu = 0.02, 10.0, 0.15, 0.5, 0.05
    theta, w = x[:, 0], x[:, 1]
    direct = np.column_stack([theta + dt * w, w + dt * (g / length * theta - mu / (m * length ** 2) * w
                                                        + u / (m * length ** 2))])
    np.testing.assert_allclose(problem.loop.step(x), direct, rtol=1e-12, atol=1e-12)
    assert problem.method == "global" and problem.settings.global_.lyapunov_degree == 2
