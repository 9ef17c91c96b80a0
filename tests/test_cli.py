"""The command-line contract: exit codes, result.json fields, one-line errors."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nnsos.poly.polynomial import Polynomial

ROOT = Path(__file__).resolve().parents[1]


def nnsos(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nnsos.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_example_list():
    res = nnsos("example", "--list")
    assert res.returncode == 0
    assert "msd" in res.stdout and "counterexample" in res.stdout


def test_msd_result_json(tmp_path):
    res = nnsos("example", "msd", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["verdict"] == "GAS"
    for key in ("reason", "method", "solver", "solver_status"):
        assert isinstance(data[key], str)
    for key in ("residual_max", "gram_min_eig", "sound", "simulation_violations"):
        assert key in data["checks"]
    for key in ("build_s", "solve_s", "check_s", "total_s"):
        assert data["timing"][key] >= 0
    assert set(data["sdp"]) >= {"psd_blocks", "n_eq", "n_vars"}
    v = Polynomial.from_dict(data["lyapunov"])
    assert data["lyapunov"]["vars"] == ["q", "qdot"]
    assert v(np.array([1.0, 0.0])) > 0 and abs(v(np.zeros(2))) < 1e-12
    for fig in ("phase_portrait.png", "activations.png", "report.md"):
        assert (tmp_path / fig).stat().st_size > 0


def test_counterexample_exit_code_and_diagnostic(tmp_path):
    res = nnsos("example", "counterexample", "--method", "local-sdp-only", "--out", str(tmp_path))
    assert res.returncode == 1
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["solver_status"] == "optimal" and data["verdict"] == "not_certified"
    assert "alone is no certificate" in data["reason"]
    assert "lyapunov" not in data
    assert (tmp_path / "counterexample.png").exists()


@pytest.mark.parametrize("args", [("example", "nope"), ("verify", "does_not_exist.yaml"),
                                  ("example", "msd", "--method", "bogus"), ("example", "msd", "--solver", "sdpa"),
                                  ("bench", "--suites", "speed"), ("bench", "--networks", "2xq"),
                                  ("bench", "--networks", "0x5"), ("bench", "--budget", "-1")])
def test_bad_input_exit_2_one_line(args, tmp_path):
    res = nnsos(*args, "--out", str(tmp_path)) if args[0] == "example" and len(args) > 2 else nnsos(*args)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and res.stderr.startswith("nnsos: ")
    assert "Traceback" not in res.stderr


def test_bench_build_suite_writes_tables(tmp_path):
    res = nnsos("bench", "--suites", "build", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "bench.json").read_text())
    build = data["suites"]["build"]
    assert build["build_ratio_vs_sumofsquares"] > 1.0  # nnsos builds faster than the sympy-based peer
    assert "build_ratio_vs_sumofsquares" in (tmp_path / "bench.md").read_text()


def test_verify_problem_file(tmp_path):
    res = nnsos("verify", str(ROOT / "problems" / "msd.yaml"), "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "result.json").read_text())["verdict"] == "GAS"


def test_batch_summary_and_error_rows(tmp_path):
    folder = tmp_path / "problems"
    folder.mkdir()
    (folder / "msd.yaml").write_text((ROOT / "problems" / "msd.yaml").read_text())
    (folder / "broken.yaml").write_text("name: broken\nstates: [x]\nplant: [1, 2\n")
    res = nnsos("batch", str(folder), "--out", str(tmp_path / "out"), "--workers", "2")
    assert res.returncode == 1, res.stderr  # one problem is not certified (it does not even load)
    rows = {r["problem"]: r for r in json.loads((tmp_path / "out" / "summary.json").read_text())}
    assert rows["msd_yaml"]["verdict"] == "GAS" and rows["msd_yaml"]["sound"] is True
    assert rows["broken"]["verdict"] == "error" and "not valid YAML" in rows["broken"]["reason"]
    assert (tmp_path / "out" / "msd_yaml" / "result.json").exists()
    assert "| msd_yaml | global | GAS |" in (tmp_path / "out" / "summary.md").read_text()


def test_batch_on_a_dask_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")  # the optional extra 'cluster', installed by make test
    from nnsos.batch import run_batch

    files = [ROOT / "problems" / "msd.yaml", tmp_path / "broken.yaml"]
    files[1].write_text("name: broken\nstates: [x]\nplant: [1, 2\n")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        rows = {r["problem"]: r for r in run_batch(files, tmp_path / "out", cluster=cl.scheduler_address)}
    assert rows["msd_yaml"]["verdict"] == "GAS" and rows["msd_yaml"]["sound"] is True
    assert rows["broken"]["verdict"] == "error"
    assert json.loads((tmp_path / "out" / "summary.json").read_text())[0]["problem"] == "msd_yaml"


def test_batch_unreachable_cluster_is_exit_2(tmp_path):
    pytest.importorskip("distributed")
    res = nnsos("batch", str(ROOT / "problems"), "--out", str(tmp_path), "--cluster", "tcp://127.0.0.1:9")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith("nnsos: error: batch --cluster: cannot reach a Dask scheduler")


def test_sequential_report_tabulates_the_iterations(tmp_path):
    res = nnsos("example", "sat1d", "--method", "sequential", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "result.json").read_text())
    its = data["sequential"]["iterations"]
    report = (tmp_path / "report.md").read_text()
    rows = [line for line in report.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert "## Algorithm 1" in report and len(rows) == len(its) >= 2
    for line, rec in zip(rows, its):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert int(cells[0]) == rec["iteration"] and float(cells[1]) == pytest.approx(rec["alpha_A"], rel=1e-5)
        assert cells[2] == (f"{rec['alpha_B']:.6g}" if rec["alpha_B"] is not None else rec["note"])
