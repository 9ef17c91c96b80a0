"""Size guard (issue 14, item 4): programs too large for the memory end ``not_certified`` within seconds.

The CLI tests run ``nnsos`` in a subprocess under a 4 GB address-space limit (``ulimit -v 4000000``); without
the guard these loops are killed by the kernel or abort inside Clarabel.
"""
from __future__ import annotations

import json
import os
import pickle
import resource
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from nnsos.errors import InputError, ProgramTooLarge
from nnsos.poly.basis import MAX_MONOMIALS, monomial_count, monomials
from nnsos.solvers.base import SolverOptions, Status
from nnsos.solvers.mock_backend import MockBackend
from nnsos.sos import size
from nnsos.sos.program import SOSProgram

ROOT = Path(__file__).resolve().parents[1]
CAP = 4_000_000 * 1024  # ulimit -v 4000000 (KiB)
REFUSED = ("global", "local", "local-sdp-only", "reduced")  # quartic V by default: the crashes


def _capped() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (CAP, CAP))


def _cli(*args: str, env: dict | None = None, timeout: float = 60) -> tuple[subprocess.CompletedProcess, float]:
    environ = {k: v for k, v in os.environ.items() if k != size.ENV_VAR}
    environ.update({"OMP_NUM_THREADS": "1", **(env or {})})
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "nnsos.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          env=environ, preexec_fn=_capped, timeout=timeout)
    return proc, time.perf_counter() - t0


def _tanh_problem(path: Path) -> Path:
    """A 2x32 tanh controller (random weights, fixed seed) on a linear plant."""
    rng = np.random.default_rng(7)
    widths = [2, 32, 32]
    layers = [{"W": (rng.standard_normal((widths[i + 1], widths[i])) / np.sqrt(widths[i])).round(4).tolist(),
               "b": [0.0] * widths[i + 1], "activation": "tanh_approx"} for i in range(2)]
    layers.append({"W": (0.1 * rng.standard_normal((1, 32))).round(4).tolist(), "b": [0.0], "activation": "identity"})
    doc = {"name": "tanh2x32", "states": ["x1", "x2"], "plant": {"dynamics": ["x1 + 0.1*x2", "0.9*x2 + 0.1*u"]},
           "controller": {"layers": layers}, "analysis": {"method": "global", "box": [[-1, 1], [-1, 1]]}}
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


def _assert_refused(proc: subprocess.CompletedProcess, elapsed: float, out: Path, seconds: float = 10) -> dict:
    text = proc.stdout + proc.stderr
    assert proc.returncode == 1, text[-2000:]
    assert elapsed < seconds, f"took {elapsed:.1f} s"
    assert "Traceback" not in text
    assert "too large" in text
    result = json.loads((out / "result.json").read_text())
    assert "estimated memory" in result["reason"] and "--max-memory" in result["reason"]
    assert result["verdict"] == "not_certified"
    assert result["solver_status"] == "too_large"
    assert result["size"]["memory_bytes"] > result["size"]["limit_bytes"]
    return result


# ------------------------------------------------------------------ the loops, every method
@pytest.mark.parametrize("method", REFUSED)
def test_cubic_relu_loop_refused_under_4gb(method, tmp_path):
    proc, elapsed = _cli("verify", "problems/cubic_relu2.yaml", "--method", method, "--out", str(tmp_path))
    result = _assert_refused(proc, elapsed, tmp_path)
    assert "lyapunov_degree" in result["reason"]


def test_cubic_relu_loop_fits_algorithm_1_under_4gb(tmp_path):
    """Algorithm 1's quadratic V on the same loop is small: the guard lets it through and it certifies a region."""
    proc, _ = _cli("verify", "problems/cubic_relu2.yaml", "--method", "sequential", "--out", str(tmp_path), timeout=300)
    result = json.loads((tmp_path / "result.json").read_text())
    assert proc.returncode == 0 and result["verdict"] == "LAS", result["reason"]
    assert result["solver_status"] != "too_large"


def test_tanh_2x32_refused_under_4gb(tmp_path):
    spec = _tanh_problem(tmp_path / "tanh.yaml")
    proc, elapsed = _cli("verify", str(spec), "--out", str(tmp_path / "out"), timeout=300)
    # the loop's constraint sets for 64 tanh neurons take most of the time; the guard refuses ~1 s after them
    _assert_refused(proc, elapsed, tmp_path / "out", seconds=120)


def test_max_memory_option_sets_the_limit(tmp_path):
    """A tiny --max-memory refuses even the paper's small example; a malformed one is bad input (exit 2)."""
    proc, elapsed = _cli("example", "msd", "--max-memory", "1M", "--out", str(tmp_path))
    result = _assert_refused(proc, elapsed, tmp_path)
    assert result["size"]["limit_bytes"] == 2 ** 20
    bad, _ = _cli("example", "msd", "--max-memory", "lots", "--out", str(tmp_path))
    assert bad.returncode == 2 and "--max-memory" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("example,method", [("msd", "global"), ("sat_lqr", "local")])
def test_small_examples_unaffected(example, method, tmp_path):
    proc, _ = _cli("example", example, "--method", method, "--out", str(tmp_path), timeout=300)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]


# ------------------------------------------------------------------ the estimate
_MEASURE = textwrap.dedent("""
    import os, sys, threading, numpy as np
    from nnsos.poly.affine import AffinePoly
    from nnsos.poly.basis import monomials
    from nnsos.poly.polynomial import Polynomial
    from nnsos.sos.program import SOSProgram
    import clarabel
    page = os.sysconf("SC_PAGE_SIZE")
    rss = lambda: int(open("/proc/self/statm").read().split()[1]) * page
    peak, done = [0], threading.Event()
    def sample():  # the resident size while the program is built and solved, every millisecond
        while not done.is_set():
            peak[0] = max(peak[0], rss())
            done.wait(0.001)
    n, d = int(sys.argv[1]), int(sys.argv[2])
    basis = monomials(n, d)
    m = np.random.default_rng(0).standard_normal((basis.shape[0],) * 2)
    exps = (basis[:, None, :] + basis[None, :, :]).reshape(-1, n)
    p = Polynomial.from_terms(exps, (m @ m.T).reshape(-1))
    base = rss()
    watcher = threading.Thread(target=sample)
    watcher.start()
    prog = SOSProgram(n)
    prog.add_sos(AffinePoly.from_poly(p, 0), basis, "dense")
    est = prog.check_size()["memory_bytes"]
    status = prog.solve("clarabel").status.value
    done.set()
    watcher.join()
    print(max(peak[0], rss()) - base, est, status)
""")


@pytest.mark.parametrize("n,d", [(5, 3), (6, 3)])
def test_estimate_is_conservative(n, d):
    """Peak memory of a dense SOS program (56x56 and 84x84 Gram blocks), measured in a fresh process."""
    proc = subprocess.run([sys.executable, "-c", _MEASURE, str(n), str(d)], capture_output=True, text=True,
                          preexec_fn=_capped, timeout=120, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    measured, estimate, status = proc.stdout.split()
    assert status == "optimal"
    assert 0 < int(measured) < int(estimate)


def test_estimate_grows_with_the_square_of_the_svec_size():
    one = SOSProgram(3)
    one.sos_poly(monomials(3, 2), "a")  # 10x10: 55 svec scalars
    two = SOSProgram(3)
    two.sos_poly(monomials(3, 3), "b")  # 20x20: 210 svec scalars
    a, b = one.check_size(), two.check_size()
    assert a["psd_scalars"] == 55 and b["psd_scalars"] == 210 and b["largest_block"] == 20
    extra = lambda s: s["memory_bytes"] - size.BASE  # noqa: E731
    assert extra(b) >= size.HESSIAN * 210 ** 2 > extra(a)


def test_reservation_counts_before_the_block_exists(monkeypatch):
    monkeypatch.setenv(size.ENV_VAR, "100M")
    prog = SOSProgram(4)
    with pytest.raises(ProgramTooLarge, match=r"planning block 'decrease', up to 209x209.*> limit 100\.0 MB"):
        prog.reserve_block(monomial_count(4, 6, 1), "decrease")  # 209 monomials: ~29 GB by the model
    ok = SOSProgram(4)
    ok.reserve_block(monomial_count(4, 2, 1), "decrease")  # 14 monomials
    assert ok.check_size()["psd_blocks"] == 1
    ok.sos_poly(monomials(4, 1, 1), "decrease")  # the block replaces its reservation
    assert ok.check_size()["psd_blocks"] == 1 and ok.check_size()["largest_block"] == 4


def test_block_refused_before_its_affine_polynomial(monkeypatch):
    monkeypatch.setenv(size.ENV_VAR, "200M")
    prog = SOSProgram(4)
    prog.sos_poly(monomials(4, 2), "small")  # 15x15
    with pytest.raises(ProgramTooLarge, match="at block 'big', 126x126"):
        prog.sos_poly(monomials(4, 5), "big")  # 126x126: ~4 GB by the model
    assert [b.name for b in prog.blocks] == ["small"] and len(prog.gram_polys) == 1


def test_huge_monomial_list_refused_without_building_it():
    assert monomial_count(66, 10) > MAX_MONOMIALS
    t0 = time.perf_counter()
    with pytest.raises(ProgramTooLarge, match="monomials"):
        monomials(66, 10)
    assert time.perf_counter() - t0 < 0.1


# ------------------------------------------------------------------ limit, parsing, pickling
@pytest.mark.parametrize("text,value", [("4000000000", 4_000_000_000), ("4G", 4 * 2 ** 30), ("512m", 512 * 2 ** 20),
                                        ("1.5GiB", int(1.5 * 2 ** 30)), ("2T", 2 * 2 ** 40)])
def test_parse_bytes(text, value):
    assert size.parse_bytes(text) == value


@pytest.mark.parametrize("text", ["", "lots", "-4G", "0", "4X"])
def test_parse_bytes_rejects(text):
    with pytest.raises(InputError, match="expected a positive size"):
        size.parse_bytes(text)


def test_default_limit_is_a_fraction_of_the_available_memory(monkeypatch):
    monkeypatch.delenv(size.ENV_VAR, raising=False)
    limit, origin = size.memory_limit()
    avail = size.available_memory()
    assert avail is not None and limit is not None
    assert abs(limit - size.DEFAULT_FRACTION * avail) < 0.05 * avail and "available" in origin
    monkeypatch.setenv(size.ENV_VAR, "3G")
    assert size.memory_limit()[0] == 3 * 2 ** 30


def test_program_too_large_pickles_with_its_details():
    exc = ProgramTooLarge("too large: 209x209", {"largest_block": 209})
    back = pickle.loads(pickle.dumps(exc))
    assert str(back) == str(exc) and back.details == {"largest_block": 209}


def _refuse(alpha: float) -> float:
    raise ProgramTooLarge(f"too large at alpha {alpha}", {"alpha": alpha})


def test_refusal_crosses_the_worker_boundary():
    """Algorithm 1 evaluates problems in worker processes: the refusal arrives intact in the parent."""
    from nnsos.analysis.line_search import Evaluator

    with Evaluator(2) as pool, pytest.raises(ProgramTooLarge, match="too large at alpha") as info:
        pool.map(_refuse, [0.1, 0.2])
    assert info.value.details["alpha"] in (0.1, 0.2)


# ------------------------------------------------------------------ allocation failures become statuses
def _small_program() -> SOSProgram:
    from nnsos.poly.affine import AffinePoly
    from nnsos.poly.polynomial import Polynomial

    x, y = Polynomial.variables(2)
    prog = SOSProgram(2)
    prog.add_sos(AffinePoly.from_poly(x * x + y * y + 1, 0), monomials(2, 1), "p")
    return prog


def test_solver_memory_error_is_a_status():
    def respond(data, options):
        raise MemoryError("Unable to allocate 4.4 TiB for an array")

    with MockBackend.preset(respond):
        sol = _small_program().solve("mock")
    assert sol.status is Status.OUT_OF_MEMORY and sol.x is None
    assert "4.4 TiB" in sol.result.message and not sol.status.has_solution


def test_rust_panic_is_a_status_and_interrupts_pass_through():
    class PanicException(BaseException):  # what pyo3 raises for a Rust panic
        pass

    for exc, status in ((PanicException("memory allocation of 90722664648 bytes failed"), Status.OUT_OF_MEMORY),
                        (PanicException("index out of bounds"), Status.SOLVER_ERROR)):
        with MockBackend.preset(lambda data, options, e=exc: (_ for _ in ()).throw(e)):
            assert _small_program().solve("mock").status is status

    def interrupt(data, options):
        raise KeyboardInterrupt

    with MockBackend.preset(interrupt), pytest.raises(KeyboardInterrupt):
        MockBackend().solve(_small_program().to_conic()[0], SolverOptions())


def test_memory_error_in_presolve_is_a_status(monkeypatch):
    import nnsos.sos.solution as solution

    def presolve(*args, **kwargs):
        raise MemoryError("Unable to allocate 90.7 GiB")

    monkeypatch.setattr(solution, "presolve", presolve)
    with MockBackend.preset(lambda data, options: pytest.fail("the solver must not run")):
        sol = _small_program().solve("mock")
    assert sol.status is Status.OUT_OF_MEMORY and "90.7 GiB" in sol.result.message
