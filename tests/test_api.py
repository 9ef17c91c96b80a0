"""The Python API (``import nnsos``): loops from sympy, python-control, torch and arrays; verify, results, re-check."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import nnsos
from nnsos.api.result import _problem
from nnsos.errors import InputError
from nnsos.poly.polynomial import Polynomial

ROOT = Path(__file__).resolve().parents[1]
theta, omega, u = sp.symbols("theta omega u")
BOX = [[-0.6, 0.6], [-1.2, 1.2]]


def pendulum(sign: float = 1.0, saturation=(-2, 2)) -> nnsos.Loop:
    """The README's pendulum; ``sign = -1`` turns the controller into positive feedback (unstable)."""
    plant = nnsos.Plant.from_sympy([theta + 0.05 * omega, omega + 0.05 * (9.81 * sp.sin(theta) - 0.5 * omega + 10 * u)],
                                   [theta, omega], [u], input_saturation=saturation)
    ctrl = nnsos.Controller.from_arrays([[[-2.0 * sign, -0.6 * sign]], [[2.0]]], activations="tanh")
    return nnsos.Loop(plant, ctrl, name="pendulum")


def test_readme_example_runs_and_plots(tmp_path):
    """The README's Python block, run as written: certified LAS, region saved, plotted and re-checkable."""
    text = (ROOT / "README.md").read_text()
    code = re.search(r"<!-- readme-example -->\n```python\n(.*?)```", text, re.S).group(1)
    assert len(code.strip().splitlines()) <= 12
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.startswith("LAS - ")
    out = tmp_path / "results" / "pendulum"
    assert (out / "region.png").stat().st_size > 10_000 and (out / "problem.yaml").exists()
    data = json.loads((out / "result.json").read_text())
    assert data["verdict"] == "LAS" and data["source"]["document"]["plant"]["input_saturation"] == [-2.0, 2.0]
    check = subprocess.run([sys.executable, "-m", "nnsos.cli", "check", str(out / "result.json"), "--samples", "3000"],
                           capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert check.returncode == 0, check.stderr[-2000:]
    assert "check confirmed" in check.stderr


def test_verify_certifies_and_exposes_V_and_region_as_sympy():
    res = nnsos.verify(pendulum(), "iqc", box=BOX)
    assert res.verdict == "LAS" and res.certified
    data = res.json
    v_poly, q_poly = Polynomial.from_dict(data["lyapunov"]), Polynomial.from_dict(data["region"])
    pts = np.random.default_rng(0).uniform(-0.5, 0.5, size=(20, 2))
    v_sym = sp.lambdify([theta, omega], res.V)
    q_sym = sp.lambdify([theta, omega], res.region.lhs)
    for x in pts:
        assert v_sym(*x) == pytest.approx(v_poly(x), rel=1e-12, abs=1e-12)
        assert q_sym(*x) == pytest.approx(q_poly(x), rel=1e-12, abs=1e-12)
    assert float(res.region.rhs) == data["region"]["level"]
    assert res.check(samples=2000)["verdict"] == "confirmed"
    html = res._repr_html_()
    assert "<b>LAS</b>" in html and "region" in html
    assert repr(res) == "<nnsos.Result pendulum: LAS (iqc)>"
    fig = res.plot()
    assert fig.axes[0].get_xlabel() == "theta"


def test_positive_feedback_is_never_certified():
    """Flipping the controller's sign makes the upright pendulum unstable: no method may certify it."""
    for method in ("iqc", "sequential"):
        res = nnsos.verify(pendulum(sign=-1.0), method, box=BOX, sequential={"bounds_box": BOX, "max_iter": 2})
        assert res.verdict == "not_certified", (method, res.reason)
        assert res.V is None and res.region is None


def test_floats_reach_the_loop_exactly():
    """sympy floats are written with repr, so the verified plant has the user's doubles, not 15-digit ones."""
    c = 0.1 + 0.2  # 0.30000000000000004: 15 digits would print 0.3
    plant = nnsos.Plant.from_sympy([theta + c * omega, 0.5 * omega + u], [theta, omega], [u])
    assert "0.30000000000000004" in plant.section["dynamics"][0]
    loop = nnsos.Loop(plant, nnsos.Controller.from_arrays([[[-0.1, -0.2]], [[1.0]]], activations="relu"))
    prob = _problem(loop, "global", None, None, {})
    assert prob.loop.step(np.array([[0.0, 1.0]]))[0, 0] == c


def test_statespace_plant_composes_the_output_matrix():
    control = pytest.importorskip("control")
    a, b = [[1.0, 0.1], [0.0, 1.0]], [[0.0], [0.1]]
    sys_full = control.ss(a, b, np.eye(2), np.zeros((2, 1)), 0.1)
    sys_pos = control.ss(a, b, [[2.0, 0.0], [0.0, 1.0]], np.zeros((2, 1)), 0.1)
    ctrl = nnsos.Controller.from_arrays([[[-1.0, -1.5]], [[1.0]]], activations={"name": "saturation", "lo": -1, "hi": 1})
    full = nnsos.Loop(nnsos.Plant.from_statespace(sys_full, input_saturation=(-1, 1)), ctrl)
    pos = nnsos.Loop(nnsos.Plant.from_statespace(sys_pos), ctrl)
    assert full.document["controller"]["layers"][0]["W"] == [[-1.0, -1.5]]
    assert pos.document["controller"]["layers"][0]["W"] == [[-2.0, -1.5]]  # W C
    x = np.array([[0.3, -0.2]])
    step = _problem(full, "global", None, None, {}).loop.step(x)
    expect = np.array(a) @ x[0] + np.array(b)[:, 0] * np.clip(-0.3 + 0.3, -1, 1)
    assert np.allclose(step[0], expect, rtol=0, atol=1e-15)
    with pytest.raises(InputError, match="continuous-time"):
        nnsos.Plant.from_statespace(control.ss(a, b, np.eye(2), np.zeros((2, 1))))
    with pytest.raises(InputError, match="D must be zero"):
        nnsos.Plant.from_statespace(control.ss(a, b, np.eye(2), np.ones((2, 1)), 0.1))


def test_torch_controller_matches_arrays():
    torch = pytest.importorskip("torch")
    torch.manual_seed(1)
    net = torch.nn.Sequential(torch.nn.Linear(2, 5), torch.nn.Tanh(), torch.nn.Linear(5, 1)).double()
    from_torch = nnsos.Controller.from_torch(net)
    w = [net[0].weight.detach().numpy(), net[2].weight.detach().numpy()]
    b = [net[0].bias.detach().numpy(), net[2].bias.detach().numpy()]
    from_arrays = nnsos.Controller.from_arrays(w, b, "tanh")
    assert from_torch.section() == from_arrays.section()
    x = np.random.default_rng(0).normal(size=(50, 2))
    assert np.allclose(from_torch.network.forward(x), net(torch.tensor(x)).detach().numpy(), rtol=0, atol=1e-12)


def test_bad_input_is_one_line_input_error():
    loop = pendulum()
    with pytest.raises(InputError, match=r"analysis.sequential: unknown entry max_iterations"):
        nnsos.verify(loop, "sequential", sequential={"max_iterations": 3})
    with pytest.raises(InputError, match="apply to a Loop"):
        nnsos.verify(nnsos.load(ROOT / "problems" / "msd.yaml"), box=BOX)
    with pytest.raises(InputError, match="expected a Loop"):
        nnsos.verify(42)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="hidden layer"):
        nnsos.Controller.from_arrays([[[1.0, 0.0]], [[1.0]]], activations=["tanh", "relu"])
    with pytest.raises(InputError, match="analysis.method: expected one of global"):
        nnsos.verify(loop, "magic")


def test_problem_file_through_the_api_matches_the_cli(tmp_path):
    """A problem file verified through the API: the verdict the command line gives (msd: GAS)."""
    res = nnsos.verify(ROOT / "problems" / "msd.yaml")
    assert res.verdict == "GAS"
    path = res.save(tmp_path)
    assert json.loads(path.read_text())["source"]["file"].endswith("msd.yaml")
    assert not (tmp_path / "problem.yaml").exists()


@pytest.mark.timeout(600)
def test_tutorial_runs(tmp_path):
    """``examples/tutorial.py``: train, verify with Algorithm 1, plot, save, re-check."""
    res = subprocess.run([sys.executable, str(ROOT / "examples" / "tutorial.py"), str(tmp_path)], capture_output=True,
                         text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert res.returncode == 0, res.stderr[-2000:]
    assert "\nLAS - Algorithm 1" in res.stdout and "independent re-check: confirmed" in res.stdout
    assert (tmp_path / "tutorial_region.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "result.json").read_text())["verdict"] == "LAS"
