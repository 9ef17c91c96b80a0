"""``nnsos check``: a saved certificate is re-checked from scratch, and tampering is caught."""
from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from problem_library import x_with_grams
from tamper import bump_multiplied

from nnsos.sos.certificate import check_certificate
from nnsos.check.identity import check_identity
from nnsos.check.recheck import recheck
from nnsos.check.serialize import certificate_to_dict
from nnsos.poly.basis import monomials
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.program import SOSProgram
from nnsos.sources import rebuild

FAST = ("--samples", "2000", "--starts", "3")  # tampered files: rejection must not depend on the sample count

LOCAL_YAML = """\
name: lin_local
states: [x1, x2]
inputs: [u]
plant:
  type: explicit
  dynamics: ["x1 + 0.1*x2", "1.05*x2 + 0.1*u"]
  input_saturation: [-1, 1]
controller:
  layers:
    - W: [[-1.0, -2.0]]
      b: [0.0]
      activation: identity
analysis:
  method: local
  region: ["1 - x1^2 - x2^2"]
  box: [[-2, 2], [-2, 2]]
  sublevel: bisection
  bisection_steps: 12
"""


def nnsos(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "nnsos.cli", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def msd_result(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("msd")
    res = nnsos("example", "msd", "--out", str(out))
    assert res.returncode == 0, res.stderr
    return out / "result.json"


def _tampered(src: Path, dst: Path, edit) -> Path:
    data = json.loads(src.read_text())
    edit(data)
    dst.write_text(json.dumps(data))
    return dst


def _grams(node: dict, acc: list) -> list:
    """Every Gram leaf, and every member of a ``gram_times`` family as ``{"block", "Q"}`` (its ``Q`` the
    node's own list, so that editing it edits the certificate)."""
    if node["op"] == "gram":
        acc.append(node["gram"])
    if node["op"] == "gram_times":
        acc += [{"block": b, "Q": q} for b, q in zip(node["blocks"], node["Q"])]
    for child in node.get("terms", []) + ([node["term"]] if "term" in node else []):
        _grams(child, acc)
    return acc


def _decrease(data: dict) -> dict:
    return data["certificate"]["decrease"]["constraints"][0]


def test_certificate_is_serialized(msd_result):
    data = json.loads(msd_result.read_text())
    cert = data["certificate"]["decrease"]
    assert cert["vars"][:2] == ["q", "qdot"] and cert["nvars"] == len(cert["vars"])
    con = _decrease(data)
    assert con["kind"] == "sos" and len(con["remainder"]["Q"]) == len(con["remainder"]["basis"])
    blocks = [g["block"] for g in _grams(con["expr"], [])]
    assert "P" in blocks and sum(b.startswith("sigma") for b in blocks) >= 10


def test_check_confirms_msd(msd_result, tmp_path):
    rep_file = tmp_path / "check.json"
    res = nnsos("check", str(msd_result), "--out", str(rep_file))
    assert res.returncode == 0, res.stderr
    assert "confirmed" in res.stderr
    rep = json.loads(rep_file.read_text())
    assert rep["verdict"] == "confirmed" and rep["sound"] is True
    assert rep["identities"] and all(i["sound"] for i in rep["identities"])
    assert rep["binding"]["checked"] and rep["binding"]["ok"]
    bound = rep["loop_binding"]["decrease"]
    assert bound["binding"]["ok"] and bound["binding"]["loop_max_difference"] == 0.0
    assert bound["graph"]["ok"] and bound["graph"]["n_samples"] == 20_000
    assert rep["simulation"]["n_samples"] == 20_000 and rep["simulation"]["violations"] == 0
    assert rep["falsification"]["violations"] == 0
    # the independent path reproduces the run's own certificate numbers
    run = json.loads(msd_result.read_text())["checks"]
    ident = rep["identities"][0]
    assert ident["residual_max"] == pytest.approx(run["residual_max"], rel=1e-6, abs=1e-14)
    assert ident["gram_min_eig"] == pytest.approx(run["gram_min_eig"], rel=1e-9)
    assert ident["margin_needed"] < ident["gram_min_eig"]


def _bump_remainder(symmetric: bool, delta: float):
    def edit(data):
        q = _decrease(data)["remainder"]["Q"]
        q[0][1] += delta
        if symmetric:
            q[1][0] += delta
    return edit


@pytest.mark.parametrize("symmetric,delta,why", [(True, 0.1, "does not cover the residual bound"),
                                                 (False, 1e-2, "not symmetric")])
def test_tampered_remainder_rejected(msd_result, tmp_path, symmetric, delta, why):
    bad = _tampered(msd_result, tmp_path / "r.json", _bump_remainder(symmetric, delta))
    res = nnsos("check", str(bad), "--out", str(tmp_path / "c.json"), *FAST)
    assert res.returncode == 1, res.stderr
    rep = json.loads((tmp_path / "c.json").read_text())
    assert rep["verdict"] == "rejected" and rep["sound"] is False and why in rep["reason"]


def test_indefinite_multiplier_rejected(msd_result, tmp_path):
    def edit(data):
        mult = next(g for g in _grams(_decrease(data)["expr"], []) if g["block"].startswith("sigma"))
        mult["Q"][0][0] = -abs(mult["Q"][0][0]) - 1.0

    bad = _tampered(msd_result, tmp_path / "m.json", edit)
    res = nnsos("check", str(bad), "--out", str(tmp_path / "c.json"), *FAST)
    assert res.returncode == 1, res.stderr
    rep = json.loads((tmp_path / "c.json").read_text())
    assert not rep["sound"] and "not proven PSD" in rep["reason"]


def test_tampered_lyapunov_falsified(msd_result, tmp_path):
    def edit(data):
        data["lyapunov"]["coefficients"][0] *= -1.0  # q^2 coefficient: V no longer decreases near q-axis

    bad = _tampered(msd_result, tmp_path / "v.json", edit)
    res = nnsos("check", str(bad), "--out", str(tmp_path / "c.json"), *FAST)
    assert res.returncode == 1, res.stderr
    rep = json.loads((tmp_path / "c.json").read_text())
    assert rep["sound"] is True  # the certificate itself is untouched ...
    assert not rep["binding"]["ok"]  # ... but it does not prove this V
    assert rep["simulation"]["violations"] > 0 and rep["falsification"]["violations"] > 0
    assert rep["falsification"]["worst_margin"] < 0


@pytest.mark.parametrize("content", ["{", "[1, 2]", "{\"verdict\": \"GAS\"}", ""])
def test_malformed_input_exit_2(tmp_path, content):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    res = nnsos("check", str(bad))
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert res.stderr.startswith("nnsos: error:")


def test_missing_file_and_malformed_certificate(msd_result, tmp_path):
    assert nnsos("check", str(tmp_path / "nope.json")).returncode == 2

    def edit(data):
        _decrease(data)["expr"]["terms"][0] = {"op": "bogus"}

    res = nnsos("check", str(_tampered(msd_result, tmp_path / "t.json", edit)))
    assert res.returncode == 2 and "unknown expression node" in res.stderr


def test_not_certified_nothing_to_check(tmp_path):
    res = nnsos("example", "counterexample", "--method", "local-sdp-only", "--out", str(tmp_path))
    assert res.returncode == 1
    res = nnsos("check", str(tmp_path / "result.json"), "--out", str(tmp_path / "c.json"))
    assert res.returncode == 1
    rep = json.loads((tmp_path / "c.json").read_text())
    assert rep["verdict"] == "rejected" and rep["reason"] == "nothing to check: verdict not_certified"


def test_local_result_region(tmp_path):
    problem = tmp_path / "lin.yaml"
    problem.write_text(LOCAL_YAML)
    res = nnsos("verify", str(problem), "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "out" / "result.json").read_text())
    assert set(data["certificate"]) == {"local_sdp", "sublevel"}
    rep = recheck(data, samples=3000, starts=5, rebuild=rebuild)
    assert rep["verdict"] == "confirmed", rep["reason"]
    assert len(rep["identities"]) == 2 and rep["binding"]["checked"] and rep["binding"]["level"]
    assert rep["binding"]["gamma"] >= data["region"]["level"]
    # claiming a larger region than the certified sublevel set is caught
    grown = copy.deepcopy(data)
    grown["region"]["level"] = 2.0 * data["region"]["level"]
    rep = recheck(grown, samples=3000, starts=5, rebuild=rebuild)
    assert rep["verdict"] == "rejected" and "exceeds the certified gamma" in rep["reason"]


def test_sequential_region(tmp_path):
    res = nnsos("example", "sat1d", "--method", "sequential", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    res = nnsos("check", str(tmp_path / "result.json"), "--out", str(tmp_path / "c.json"), *FAST)
    assert res.returncode == 0, res.stderr
    rep = json.loads((tmp_path / "c.json").read_text())
    assert rep["binding"]["lyapunov"] and rep["binding"]["region"]  # alpha itself is not bound ...
    grown = _tampered(tmp_path / "result.json", tmp_path / "g.json",
                      lambda d: d["region"].update(level=2.0 * d["region"]["level"]))
    rep = recheck(json.loads(grown.read_text()), samples=3000, starts=5, rebuild=rebuild)
    assert rep["verdict"] == "rejected"  # ... but a region beyond the true one (-2, 2) is falsified
    assert rep["simulation"]["violations"] > 0 and rep["falsification"]["violations"] > 0


def _small_program(sigma_q=(0.5, 0.25), rem_q=(0.5, 0.75)) -> tuple[SOSProgram, np.ndarray]:
    """Every constraint kind and leaf, at an exact point: z^2 + 2 - c - sigma(z) = nu^T Q nu, p = 1 + z, c >= 1/2."""
    prog = SOSProgram(1, ["z"])
    z = Polynomial.variable(1, 0)
    c = prog.scalar("c", nonneg=True)
    sigma, blk = prog.sos_poly(monomials(1, 1, 0), "sigma")
    rem = prog.add_sos(sigma * -1.0 + (z * z + 2.0) - c, monomials(1, 1, 0), "identity")
    p = prog.free_poly(monomials(1, 1, 0), "p")
    prog.add_zero(p - (z + 1.0), "exact")
    prog.add_nonneg(c - 0.5, "c_lb")
    if hasattr(sigma, "functional"):  # scalar functional of a polynomial (the sequential method's region size)
        prog.add_nonneg(3.0 - sigma.functional(sigma.exps, np.ones(sigma.exps.shape[0])), "size")
    x = x_with_grams(prog, {blk.id: np.diag(sigma_q), rem.id: np.diag(rem_q)})
    x[prog.variables[0].start] = 1.0
    x[[v.start for v in prog.variables if v.name == "p"][0] + np.arange(2)] = 1.0
    return prog, x


def test_every_kind_agrees_with_the_run_check():
    prog, x = _small_program()
    data = json.loads(json.dumps(certificate_to_dict(prog, x)))
    mine = [check_identity(con, data["nvars"], "small") for con in data["constraints"]]
    theirs = check_certificate(prog, x)
    assert [m["name"] for m in mine] == [c.name for c in prog.constraints]
    assert all(m["sound"] for m in mine) and theirs.sound
    assert {m["kind"] for m in mine} == {"sos", "zero", "nonneg"}
    # break each kind in turn
    for con, edit, why in [("exact", lambda n: n["terms"][0]["values"].__setitem__(0, 1.001), "rounding bound"),
                           ("c_lb", lambda n: n["terms"][0]["values"].__setitem__(0, 0.25), "not proven"),
                           ("identity", lambda n: n["terms"][2]["term"]["values"].__setitem__(0, -1.0),
                            "must be non-negative")]:
        bad = copy.deepcopy(data)
        entry = next(c for c in bad["constraints"] if c["name"] == con)
        edit(entry["expr"])
        rep = check_identity(entry, bad["nvars"], "small")
        assert not rep["sound"] and why in rep["reason"], (con, rep)


@pytest.mark.parametrize("sigma_q,rem_q", [((0.5, 0.0), (0.5, 1.0)), ((0.5, 1.0), (0.5, 0.0))])
def test_zero_gram_rows_are_not_a_defect(sigma_q, rem_q):
    """A zero row of a multiplier or remainder Gram adds nothing: PSD-ness and the margin live on the rest."""
    prog, x = _small_program(sigma_q, rem_q)
    data = json.loads(json.dumps(certificate_to_dict(prog, x)))
    reps = [check_identity(con, data["nvars"], "small") for con in data["constraints"]]
    assert all(r["sound"] for r in reps), [r["reason"] for r in reps]


SAT_YAML = LOCAL_YAML.replace("name: lin_local", "name: sat_gain").replace("[[-1.0, -2.0]]", "[[{k1}, {k2}]]")
LQR = (-1.87291616, -3.32088022)  # the paper's LQR gain of the saturated plant (examples/saturated.py)


def test_result_without_loop_rejected(msd_result, tmp_path):
    """result.json files from before certificates stated their loop cannot be bound: rejected, with the reason."""
    def edit(data):
        for cert in data["certificate"].values():
            del cert["loop"]

    bad = _tampered(msd_result, tmp_path / "old.json", edit)
    res = nnsos("check", str(bad), "--out", str(tmp_path / "c.json"), *FAST)
    assert res.returncode == 1, res.stderr
    rep = json.loads((tmp_path / "c.json").read_text())
    assert rep["sound"] is True and rep["verdict"] == "rejected"
    assert "decrease: certificate does not state its loop" in rep["reason"]


@pytest.fixture(scope="module")
def sat_result(tmp_path_factory) -> tuple[Path, Path]:
    """Loop A (LQR gain, local method) certified, and the problem file of loop B (the same plant, another gain)."""
    tmp = tmp_path_factory.mktemp("sat")
    file_a, file_b = tmp / "a.yaml", tmp / "b.yaml"
    file_a.write_text(SAT_YAML.format(k1=LQR[0], k2=LQR[1]))
    file_b.write_text(SAT_YAML.format(k1=1.2 * LQR[0], k2=LQR[1]))
    res = nnsos("verify", str(file_a), "--out", str(tmp / "out"))
    assert res.returncode == 0, res.stderr
    return tmp / "out" / "result.json", file_b


def test_sat_genuine_confirmed(sat_result, tmp_path):
    res = nnsos("check", str(sat_result[0]), "--out", str(tmp_path / "c.json"), *FAST)
    assert res.returncode == 0, res.stderr
    rep = json.loads((tmp_path / "c.json").read_text())
    assert rep["verdict"] == "confirmed" and set(rep["loop_binding"]) == {"local_sdp", "sublevel"}
    assert all(part["binding"]["ok"] for part in rep["loop_binding"].values())


def test_transplanted_certificate_rejected(sat_result, tmp_path):
    """Loop A's certificate with its source pointed at loop B: the identities still hold, the binding does not."""
    result, file_b = sat_result
    moved = _tampered(result, tmp_path / "moved.json", lambda d: d.update(source={"file": str(file_b)}))
    res = nnsos("check", str(moved), "--out", str(tmp_path / "c.json"), *FAST)
    assert res.returncode == 1, res.stderr
    rep = json.loads((tmp_path / "c.json").read_text())
    assert rep["sound"] is True and rep["verdict"] == "rejected"
    step1 = rep["loop_binding"]["local_sdp"]
    assert not step1["binding"]["ok"] and "differs from the loop's" in step1["binding"]["reason"]
    assert not step1["graph"]["ok"] and "true loop samples violate" in step1["graph"]["reason"]


@pytest.mark.parametrize("in_entry", [True, False], ids=["entry-and-tree", "tree-only"])
def test_changed_constraint_polynomial_rejected(sat_result, tmp_path, in_entry):
    """One coefficient of one g_i changed (in the loop entry and consistently in the tree, or in the tree only)."""
    def edit(data):
        cert = data["certificate"]["local_sdp"]
        k = next(i for i, t in enumerate(cert["loop"]["g_tags"]) if ":g" in t and len(cert["loop"]["g"][i]["coefficients"]) > 1)
        old = copy.deepcopy(cert["loop"]["g"][k])
        if in_entry:
            cert["loop"]["g"][k]["coefficients"][0] += 0.05
        assert sum(bump_multiplied(c["expr"], old, 0.05) for c in cert["constraints"]) > 0

    bad = _tampered(sat_result[0], tmp_path / "g.json", edit)
    rep = recheck(json.loads(bad.read_text()), samples=2000, starts=3, rebuild=rebuild)
    assert rep["verdict"] == "rejected"
    why = rep["loop_binding"]["local_sdp"]["binding"]["reason"]
    assert ("differs from the loop's" if in_entry else "node decrease") in why, why


IQC_YAML = """\
name: tanh_iqc
states: [x]
plant:
  dynamics: ["0.5*x + u"]
controller:
  layers:
    - {W: [[1.0]], b: [0.0], activation: tanh}
    - {W: [[-0.2]], b: [0.0]}
analysis:
  method: iqc
  box: [[-2, 2]]
"""


def test_iqc_region_level_is_bound(tmp_path):
    """The iqc ellipse {V <= gamma}: nnsos check binds the level to the gamma of the box identities' c_k (gamma - V)."""
    problem = tmp_path / "iqc.yaml"
    problem.write_text(IQC_YAML)
    res = nnsos("verify", str(problem), "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "out" / "result.json").read_text())
    assert data["verdict"] == "LAS", data["reason"]
    rep = recheck(data, samples=3000, starts=5, rebuild=rebuild)
    assert rep["verdict"] == "confirmed" and rep["binding"]["checked"] and rep["binding"]["level"], rep["reason"]
    grown = copy.deepcopy(data)
    grown["region"]["level"] = 1.5 * data["region"]["level"]
    rep = recheck(grown, samples=3000, starts=5, rebuild=rebuild)
    assert rep["verdict"] == "rejected" and "exceeds the certified gamma" in rep["reason"]
