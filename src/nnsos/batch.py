"""Batch verification of many problem files on a local process pool (``nnsos batch``).

Each problem runs in its own worker process (``concurrent.futures``; a handful of local SDP jobs is what
this machine class runs best, see the project brief), writes its own ``result.json``/report folder, and the
batch writes ``summary.json`` and ``summary.md`` (one row per problem) next to them. A problem that fails to
load or run is a row with verdict ``error`` and its one-line message; it never stops the batch.

Across machines, ``cluster`` names a running Dask scheduler (``tcp://host:8786``; the optional extra
``cluster`` installs ``distributed``): the problems are then submitted to its workers instead, which need nnsos
installed and the problem files and output folder on a shared path.
"""
from __future__ import annotations

import glob
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from nnsos.errors import InputError


def problem_files(spec: str) -> list[Path]:
    """``spec`` is a folder (its ``*.yaml``/``*.yml``) or a glob pattern; sorted, at least one file."""
    path = Path(spec)
    if path.is_dir():
        files = sorted([*path.glob("*.yaml"), *path.glob("*.yml")])
    else:
        files = sorted(Path(p) for p in glob.glob(spec))
    if not files:
        raise InputError(f"batch: no problem files match {spec!r}")
    return files


def _one(path: Path, out_root: Path, method: str | None, solver: str) -> dict:
    """Load, run and write one problem; returns its summary row (never raises)."""
    from nnsos.api import load, verify

    t0 = time.perf_counter()
    row = {"file": str(path), "problem": path.stem, "method": method, "verdict": "error", "reason": "", "total_s": 0.0}
    try:
        problem = load(path)
        result = verify(problem, method, solver=solver)
        result.save(out_root / problem.name)
        row.update(problem=problem.name, method=result.analysis.method, verdict=result.verdict, reason=result.reason,
                   sound=result.analysis.checks.get("sound"), out=str(out_root / problem.name))
    except Exception as exc:  # noqa: BLE001 - a failed problem is a row of the summary, not the end of the batch
        row["reason"] = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    row["total_s"] = time.perf_counter() - t0
    return row


def _on_cluster(address: str, files: list[Path], out_root: Path, method: str | None, solver: str) -> list[dict]:
    """Run :func:`_one` for every file on the Dask scheduler at ``address``."""
    try:
        from distributed import Client
    except ImportError as exc:
        raise InputError("batch --cluster needs Dask's distributed package: pip install 'nnsos[cluster]'") from exc
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise InputError(f"batch --cluster: cannot reach a Dask scheduler at {address!r} ({exc})") from exc
    with client:
        futures = client.map(_one, files, [out_root] * len(files), [method] * len(files), [solver] * len(files),
                             pure=False)
        return client.gather(futures)


def run_batch(files: list[Path], out_root: Path, workers: int = 2, method: str | None = None,
              solver: str = "clarabel", cluster: str | None = None) -> list[dict]:
    """Verify every file (``workers`` local processes, or the Dask scheduler at ``cluster``) and write
    ``summary.json`` and ``summary.md`` in ``out_root``."""
    out_root.mkdir(parents=True, exist_ok=True)
    if cluster:
        rows = _on_cluster(cluster, files, out_root, method, solver)
    elif workers > 1 and len(files) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            rows = list(pool.map(_one, files, [out_root] * len(files), [method] * len(files), [solver] * len(files)))
    else:
        rows = [_one(f, out_root, method, solver) for f in files]
    (out_root / "summary.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    lines = ["| problem | method | verdict | time s | reason |", "|---|---|---|---|---|"]
    lines += [f"| {r['problem']} | {r['method']} | {r['verdict']} | {r['total_s']:.2f} | {r['reason'][:100]} |" for r in rows]
    (out_root / "summary.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return rows
