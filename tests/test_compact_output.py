"""Large certificates beside result.json (gzip-compressed JSON with its SHA-256), read back by ``nnsos check``."""
from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path

import pytest

from nnsos.examples import get_example
from nnsos.io.documents import load_result
from nnsos.errors import InputError
from nnsos.problem import run_problem
from nnsos.report import writer

from test_result_schema import validated

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def msd():
    problem = get_example("msd")
    return problem, run_problem(problem)


def _check(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nnsos.cli", "check", str(path), "--samples", "2000"],
                          capture_output=True, text=True)


def test_small_certificate_stays_inline(msd, tmp_path):
    data = writer.write_json(msd[1], msd[0], tmp_path / "result.json")
    assert "constraints" in data["certificate"]["decrease"]
    assert not (tmp_path / writer.CERTIFICATE_FILE).exists()


def test_large_certificate_goes_beside_and_checks(msd, tmp_path, monkeypatch):
    monkeypatch.setattr(writer, "INLINE_CERTIFICATE_BYTES", 1_000)
    inline = writer.result_document(msd[1], msd[0])["certificate"]
    data = writer.write_json(msd[1], msd[0], tmp_path / "result.json")
    ref = data["certificate"]
    assert ref["file"] == writer.CERTIFICATE_FILE and ref["format"] == "gzip-compressed JSON"
    side = tmp_path / writer.CERTIFICATE_FILE
    assert json.loads(gzip.decompress(side.read_bytes())) == inline  # any program can read it: gzip + JSON
    validated(json.loads((tmp_path / "result.json").read_text()))
    assert load_result(tmp_path / "result.json")["certificate"] == inline
    res = _check(tmp_path / "result.json")
    assert res.returncode == 0 and "check confirmed" in res.stderr, res.stderr[-1500:]
    # a changed certificate file is refused (one line, exit 2), not checked as if it were the run's
    tampered = json.loads(gzip.decompress(side.read_bytes()))
    tampered["decrease"]["nvars"] += 1
    side.write_bytes(gzip.compress(json.dumps(tampered).encode()))
    with pytest.raises(InputError, match="does not match its SHA-256"):
        load_result(tmp_path / "result.json")
    res = _check(tmp_path / "result.json")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    # a later, small result in the same folder removes the stale file
    monkeypatch.setattr(writer, "INLINE_CERTIFICATE_BYTES", 2_000_000)
    writer.write_json(msd[1], msd[0], tmp_path / "result.json")
    assert not side.exists()


def test_certificate_file_must_lie_beside(tmp_path):
    (tmp_path / "result.json").write_text(json.dumps({"certificate": {"file": "../x.gz", "format": "gzip-compressed JSON",
                                                                      "sha256": "0" * 64, "json_bytes": 1}}))
    with pytest.raises(InputError, match="beside it"):
        load_result(tmp_path / "result.json")
