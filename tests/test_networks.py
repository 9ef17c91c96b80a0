"""Feedforward and implicit networks: graph encodings, torch parity, loaders, validation, well-posedness."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nnsos.errors import DimensionError, InputError, WellPosednessError
from nnsos.models.activations import Identity, SoftplusApprox, TanhApprox, make_activation
from nnsos.models.networks import FeedForward, ImplicitNetwork, Layer, SolveError
from nnsos.poly.polynomial import Polynomial

SPECS = ["relu", {"name": "leaky_relu", "slope": 0.1}, "hardtanh", "softplus_approx", {"name": "tanh_approx",
         "c_tanh": 1.171}, "tanh", "softplus", "sigmoid", "arctan", "identity", "sigmoid_approx", "arctan_approx",
         "sin", "cos", "tanh_delta", "softplus_delta"]
TORCH_SPECS = [s for s in SPECS if not any(k in str(s) for k in ("arctan", "sigmoid_", "delta", "sin", "cos"))]
MONOTONE_SPECS = ["relu", {"name": "leaky_relu", "slope": 0.1}, "hardtanh", "softplus_approx", "tanh", "softplus",
                  "sigmoid", "identity", {"name": "tanh_approx", "c_tanh": 0.9}]
PENDULUM = Path("/work/shared/benchmarks/pendulum-yin2021")
SETTINGS = settings(max_examples=40, deadline=None)


def random_net(seed: int, n: int, widths: list[int], per_neuron: bool, p: int = 2) -> FeedForward:
    rng = np.random.default_rng(seed)
    sizes, layers = [n] + widths + [p], []
    for i in range(len(sizes) - 1):
        act = ("identity" if i == len(sizes) - 2 else
               [SPECS[k] for k in rng.integers(len(SPECS), size=sizes[i + 1])] if per_neuron
               else SPECS[rng.integers(len(SPECS))])
        layers.append({"W": rng.normal(size=(sizes[i + 1], sizes[i])).tolist(),
                       "b": rng.normal(size=sizes[i + 1]).tolist(), "activation": act})
    return FeedForward.from_dict({"layers": layers})


nets = st.builds(random_net, st.integers(0, 2**31), st.integers(1, 4), st.lists(st.integers(1, 5), max_size=3),
                 st.booleans())


def _graph_residuals(net: FeedForward, x: np.ndarray) -> tuple[float, float]:
    """Worst relative (inequality, equality) residual of all neuron graphs at the forward pass of ``x``."""
    lam, aux = net.hidden(x), net.aux_values(x)
    n_vars = net.n_inputs + sum(l.shape[0] + a.shape[0] for l, a in zip(lam, aux))
    point = np.concatenate([x] + [np.concatenate([l, a]) for l, a in zip(lam, aux)])
    z = Polynomial.variables(n_vars)
    prev, pos, worst_g, worst_h = list(range(net.n_inputs)), net.n_inputs, np.inf, 0.0
    for layer in net.layers[:-1]:
        y_idx = list(range(pos, pos + layer.W.shape[0]))
        pos += layer.W.shape[0]
        cur = []
        for i, act in enumerate(layer.activations):
            coefs = np.zeros(n_vars)
            coefs[prev] = layer.W[i]
            aux_vars = z[pos:pos + act.n_aux]
            pos += act.n_aux
            g = act.graph(Polynomial.linear(coefs, layer.b[i]), z[y_idx[i]], aux_vars)
            for poly in g.ineq + g.redundant:
                worst_g = min(worst_g, poly(point) / (poly.abs_coefs()(np.abs(point)) + 1e-300))
            for poly in g.eq:
                worst_h = max(worst_h, abs(poly(point)) / (poly.abs_coefs()(np.abs(point)) + 1e-300))
            cur.append(y_idx[i])
        prev = cur
    return worst_g, worst_h


@SETTINGS
@given(net=nets, seed=st.integers(0, 2**31), scale=st.sampled_from([0.1, 1.0, 30.0]))
def test_forward_pass_satisfies_graph_constraints(net, seed, scale):
    x = np.random.default_rng(seed).normal(size=net.n_inputs) * scale
    g, h = _graph_residuals(net, x)
    assert g >= -1e-9 and h <= 1e-9


@SETTINGS
@given(net=nets, seed=st.integers(0, 2**31))
def test_implicit_conversion_and_jacobian(net, seed):
    x = np.random.default_rng(seed).normal(size=(5, net.n_inputs))
    imp = net.to_implicit()
    assert imp.structure == "explicit" and imp.augmented_state_dim == net.n_inputs
    np.testing.assert_allclose(imp.forward(x), net.forward(x), rtol=1e-12, atol=1e-12)
    x0, h = x[0], 1e-6
    fd = np.column_stack([(net(x0 + h * e) - net(x0 - h * e)) / (2 * h) for e in np.eye(net.n_inputs)])
    jac = net.jacobian_at(x0)
    assert jac.shape == (net.n_outputs, net.n_inputs)
    pre = np.concatenate(net.pre_activations(x0)) if net.widths else np.zeros(0)
    if np.all(np.abs(np.concatenate([pre, pre - 1, pre + 1])) > 1e-4):  # away from the piecewise-linear kinks
        np.testing.assert_allclose(jac, fd, atol=1e-5 * (1 + np.abs(fd).max()))


def _torch_module(torch, spec):
    from nnsos.models import torch_import as ti
    act = make_activation(spec)
    nn = torch.nn
    return {"relu": nn.ReLU, "leaky_relu": lambda: nn.LeakyReLU(0.1), "saturation": nn.Hardtanh,
            "softplus_approx": lambda: ti.SoftplusApprox(act.c_sp), "tanh_approx": lambda: ti.TanhApprox(act.c_tanh),
            "tanh": nn.Tanh, "softplus": nn.Softplus, "sigmoid": nn.Sigmoid, "identity": nn.Identity}[act.name]()


@SETTINGS
@given(seed=st.integers(0, 2**31), n=st.integers(1, 4), widths=st.lists(st.integers(1, 6), min_size=1, max_size=3),
       specs=st.lists(st.sampled_from(TORCH_SPECS), min_size=3, max_size=3))
def test_forward_matches_torch(seed, n, widths, specs):
    torch = pytest.importorskip("torch")
    from nnsos.models.torch_import import from_torch
    rng = np.random.default_rng(seed)
    sizes, mods = [n] + widths + [2], []
    for i in range(len(sizes) - 1):
        lin = torch.nn.Linear(sizes[i], sizes[i + 1]).double()
        with torch.no_grad():
            lin.weight.copy_(torch.tensor(rng.normal(size=(sizes[i + 1], sizes[i]))))
            lin.bias.copy_(torch.tensor(rng.normal(size=sizes[i + 1])))
        mods.append(lin)
        if i < len(sizes) - 2:
            mods.append(_torch_module(torch, specs[i]))
    model = torch.nn.Sequential(*mods)
    x = rng.normal(size=(16, n)) * 3
    net = from_torch(model)
    expected = model(torch.tensor(x)).detach().numpy()
    np.testing.assert_allclose(net.forward(x), expected, rtol=1e-10, atol=1e-8)  # torch softplus: x above 20
    xt = torch.tensor(x[0], requires_grad=True)
    np.testing.assert_allclose(net.jacobian_at(x[0]), torch.autograd.functional.jacobian(model, xt).numpy(),
                               rtol=1e-7, atol=1e-8)


def test_torch_state_dict_file_and_architecture(tmp_path):
    torch = pytest.importorskip("torch")
    from nnsos.models.torch_import import TanhApprox as TorchTanhApprox
    from nnsos.models.torch_import import from_torch, load_state_dict_file
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Linear(2, 4), torch.nn.LeakyReLU(0.2), torch.nn.Linear(4, 3),
                                TorchTanhApprox(0.7), torch.nn.Linear(3, 1), torch.nn.Tanh()).double()
    torch.save(model.state_dict(), tmp_path / "w.pt")
    arch = ["linear", {"type": "LeakyReLU", "negative_slope": 0.2}, "linear", {"type": "tanh_approx", "c_tanh": 0.7},
            "Linear", "tanh"]
    x = np.random.default_rng(1).normal(size=(8, 2))
    ref = model(torch.tensor(x)).detach().numpy()
    for net in (load_state_dict_file(tmp_path / "w.pt", arch), load_state_dict_file(tmp_path / "w.pt", model),
                from_torch(model)):
        np.testing.assert_allclose(net.forward(x), ref, rtol=1e-12, atol=1e-14)
        assert [l.activations[0].name for l in net.layers] == ["leaky_relu", "tanh_approx", "tanh", "identity"]
    with pytest.raises(InputError, match="not used by the architecture"):
        load_state_dict_file(tmp_path / "w.pt", arch[:4])
    with pytest.raises(InputError, match="unsupported layer type 'gelu'"):
        load_state_dict_file(tmp_path / "w.pt", ["linear", "gelu", "linear", "relu", "linear", "tanh"])
    with pytest.raises(InputError, match=r"module 1 \(GELU\): unsupported"):
        from_torch(torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.GELU()))
    torch.save({"w": object()}, tmp_path / "evil.pt")
    with pytest.raises(InputError, match="weights_only=True"):
        load_state_dict_file(tmp_path / "evil.pt", arch)
    torch.save(torch.zeros(3), tmp_path / "tensor.pt")
    with pytest.raises(InputError, match="expected a state dict"):
        load_state_dict_file(tmp_path / "tensor.pt", arch)


def test_torch_is_optional(monkeypatch):
    import subprocess
    code = "import sys, nnsos.models.torch_import; assert 'torch' not in sys.modules"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    from nnsos.models import torch_import
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(InputError, match=r"pip install torch==2\.13\.0"):
        torch_import.load_state_dict_file("missing.pt", ["linear"])
    weights = {"0.weight": np.eye(2), "2.weight": np.ones((1, 2))}
    net = torch_import.from_state_dict(weights, ["linear", "relu", "linear"])
    assert net.forward(np.array([1.0, -1.0])) == pytest.approx([1.0])


def _monotone_d11(rng, n: int) -> np.ndarray:
    """Dense D11 with 2I - D11 - D11^T = P + P^T > 0."""
    g = rng.normal(size=(n, n))
    p = g @ g.T / n + 0.05 * np.eye(n) + (lambda k: k - k.T)(rng.normal(size=(n, n)))
    return np.eye(n) - p / max(1.0, np.abs(p).max())


@SETTINGS
@given(seed=st.integers(0, 2**31), n_phi=st.integers(1, 6), nx=st.integers(0, 2))
def test_implicit_forward_solve_satisfies_equations(seed, n_phi, nx):
    rng = np.random.default_rng(seed)
    n, p = 2, 1
    mats = {"A": rng.normal(size=(nx, nx)), "B1": rng.normal(size=(nx, n_phi)), "B2": rng.normal(size=(nx, n)),
            "C1": rng.normal(size=(n_phi, nx)), "D12": rng.normal(size=(n_phi, n)), "C2": rng.normal(size=(p, nx)),
            "D21": rng.normal(size=(p, n_phi)), "D22": rng.normal(size=(p, n)), "b_v": rng.normal(size=n_phi),
            "b_x": rng.normal(size=nx), "b_u": rng.normal(size=p)}
    acts = [MONOTONE_SPECS[k] for k in rng.integers(len(MONOTONE_SPECS), size=n_phi)]
    net = ImplicitNetwork(acts, D11=_monotone_d11(rng, n_phi), **mats)
    assert net.structure in ("monotone", "explicit") and net.augmented_state_dim == n + nx
    xp, x = rng.normal(size=(20, nx)) * 3, rng.normal(size=(20, n)) * 3
    w = net.solve(xp, x)
    v = xp @ net.C1.T + w @ net.D11.T + x @ net.D12.T + net.b_v
    np.testing.assert_allclose(net.pre_activations(xp, x), v, atol=1e-12)
    x_aug = np.hstack([x, xp])  # eq:ImplicitNN with x~ = [x; x_phi]
    np.testing.assert_allclose(x_aug @ net.augmented_input_matrix.T + w @ net.D11.T + net.b_v, v, atol=1e-12)
    assert np.all(np.abs(w - net.bank.forward(v)) <= 1e-9 * (1 + np.abs(w)))
    xp_next, u = net.step(xp, x)
    np.testing.assert_allclose(xp_next, xp @ net.A.T + w @ net.B1.T + x @ net.B2.T + net.b_x, atol=1e-10)
    np.testing.assert_allclose(u, xp @ net.C2.T + w @ net.D21.T + x @ net.D22.T + net.b_u, atol=1e-10)
    single = net.step(xp[0], x[0])
    np.testing.assert_allclose(single[1], u[0], atol=1e-10)


def test_mass_spring_damper_implicit_network():
    """The paper's implicit network of section sec:ImplicitSpringMassDamper (backward Euler + softplus control)."""
    ts, k, m, d1, d2, c_sp = 0.05, 0.5, 1.0, 0.1, 0.5, np.log(2) ** 2
    k_hat = 2 * np.sqrt(c_sp + 0.25) * np.array([-0.0714, -0.742])
    D11 = np.zeros((5, 5))
    D11[0, 1], D11[2, 1] = ts, d1
    D11[1] = [-ts * k / m, 0, -ts * d2 / m, ts / m, -ts / m]
    D11[3, :2] = D11[4, :2] = k_hat
    acts = [Identity(), Identity(), TanhApprox(1.0), SoftplusApprox(c_sp), SoftplusApprox(c_sp)]
    net = ImplicitNetwork(acts, D11=D11, D12=np.eye(5, 2), D21=np.eye(2, 5), b_v=[0, -ts / m, 0, 1, -1])
    assert net.well_posed() == "monotone"
    assert np.linalg.eigvalsh(2 * np.eye(5) - D11 - D11.T).min() > 0  # the paper's condition
    x = np.random.default_rng(0).normal(size=(200, 2)) * 20
    w = net.solve(None, x)
    x_next, u = w[:, :2], w[:, 3] - w[:, 4] - 1
    assert np.all(np.abs(u) <= 1)
    np.testing.assert_allclose(x_next[:, 0], x[:, 0] + ts * x_next[:, 1], atol=1e-10)
    damping = TanhApprox(1.0).forward(d1 * x_next[:, 1])
    np.testing.assert_allclose(x_next[:, 1], x[:, 1] + ts / m * (-k * x_next[:, 0] - d2 * damping + u), atol=1e-10)
    np.testing.assert_allclose(net.forward(x), x_next, atol=1e-12)


def test_ill_posed_networks_are_rejected():
    with pytest.raises(WellPosednessError, match=r"min eigenvalue -2 <= 0"):
        ImplicitNetwork("relu", D11=[[2.0]], D12=[[1.0]], D21=[[1.0]])
    d11 = 0.5 * np.array([[0.0, 1.0], [1.0, 0.0]])  # fine for slopes <= 1, not for slope 3
    assert ImplicitNetwork("tanh", D11=d11, D12=np.ones((2, 1)), D21=np.ones((1, 2))).structure == "monotone"
    with pytest.raises(WellPosednessError, match=r"slope bounds \[3.0, 3.0\]\) has min eigenvalue -1"):
        ImplicitNetwork({"name": "tanh_approx", "c_tanh": 3.0}, D11=d11, D12=np.ones((2, 1)), D21=np.ones((1, 2)))
    explicit = ImplicitNetwork("relu", D11=[[0, 0, 5.0], [0, 0, 0], [0, 7.0, 0]], D12=np.ones((3, 1)),
                               D21=np.ones((1, 3)))
    assert explicit.structure == "explicit"  # strictly lower triangular after a permutation
    slow = ImplicitNetwork("tanh", D11=_monotone_d11(np.random.default_rng(3), 4), D12=np.ones((4, 1)),
                           D21=np.ones((1, 4)), max_iter=1)
    with pytest.raises(SolveError, match="did not converge in 1 iterations"):
        slow.solve(None, [[3.0]])
    with pytest.raises(InputError, match=r"has 1 states; use step"):
        ImplicitNetwork("relu", A=[[0.5]], D11=[[0.0]], D12=[[1.0]], D21=[[1.0]]).forward([[1.0]])


def test_shape_and_value_errors():
    good = {"W": np.ones((5, 5)).tolist(), "activation": "relu"}
    with pytest.raises(DimensionError, match=r"^layers\[1\]\.W: expected shape \(5, 5\), got \(5, 4\)$"):
        FeedForward.from_dict({"layers": [good, {"W": np.ones((5, 4)).tolist()}, {"W": np.ones((1, 5)).tolist()}]})
    with pytest.raises(DimensionError, match=r"layers\[0\]\.b: expected shape \(5,\), got \(4,\)"):
        FeedForward.from_dict({"layers": [{**good, "b": [0.0] * 4}]})
    with pytest.raises(DimensionError, match=r"layers\[0\]\.activation: expected 5 activations \(one per neuron\)"):
        FeedForward.from_dict({"layers": [{**good, "activation": ["relu", "tanh"]}]})
    bad = np.ones((5, 5))
    bad[1, 0] = np.nan
    with pytest.raises(InputError, match=r"layers\[0\]\.W\[1, 0\]: expected a finite number, got nan"):
        FeedForward.from_dict({"layers": [{**good, "W": bad.tolist()}]})
    with pytest.raises(InputError, match=r"layers\[0\]: expected keys"):
        FeedForward.from_dict({"layers": [{**good, "bias": [0.0] * 5}]})
    with pytest.raises(InputError, match=r"unknown name 'swish'"):
        FeedForward.from_dict({"layers": [{**good, "activation": "swish"}]})
    net = FeedForward.from_dict({"layers": [good]})
    assert len(net.layers) == 2 and net.layers[-1].is_affine  # identity output layer appended
    with pytest.raises(DimensionError, match=r"x: expected shape \(N, 5\) or \(5,\), got \(3, 4\)"):
        net.forward(np.ones((3, 4)))
    with pytest.raises(InputError, match="the output layer is affine"):
        FeedForward([Layer.build("layers[0]", np.ones((2, 2)), activation="relu")])
    with pytest.raises(DimensionError, match=r"ImplicitNetwork\.B1: expected shape \(1, 2\), got \(1, 3\)"):
        ImplicitNetwork("relu", A=[[0.5]], B1=np.ones((1, 3)), D11=np.zeros((2, 2)), D12=np.ones((2, 1)),
                        D21=np.ones((1, 2)))
    with pytest.raises(InputError, match=r"ImplicitNetwork\.D12\[0, 0\]: expected a finite number, got inf"):
        ImplicitNetwork("relu", D11=[[0.0]], D12=[[np.inf]], D21=[[1.0]])


@SETTINGS
@given(net=nets)
def test_dict_and_npz_round_trip(net):
    import tempfile
    x = np.linspace(-2, 2, 3 * net.n_inputs).reshape(3, net.n_inputs)
    again = FeedForward.from_dict(net.to_dict())
    np.testing.assert_array_equal(again.forward(x), net.forward(x))
    with tempfile.TemporaryDirectory() as tmp:
        net.to_npz(Path(tmp) / "net.npz")
        loaded = FeedForward.from_npz(Path(tmp) / "net.npz")
    np.testing.assert_array_equal(loaded.forward(x), net.forward(x))
    assert [l.spec() for l in loaded.layers] == [l.spec() for l in net.layers]


def test_npz_without_activations(tmp_path):
    np.savez(tmp_path / "raw.npz", W0=np.ones((3, 2)), W1=np.ones((1, 3)), b1=np.array([0.5]))
    with pytest.raises(InputError, match="pass activation="):
        FeedForward.from_npz(tmp_path / "raw.npz")
    net = FeedForward.from_npz(tmp_path / "raw.npz", activation="relu")
    assert net.forward(np.array([1.0, -3.0])) == pytest.approx([0.5])
    np.savez(tmp_path / "odd.npz", W0=np.ones((3, 2)), scale=np.ones(1))
    with pytest.raises(InputError, match="expected arrays W0"):
        FeedForward.from_npz(tmp_path / "odd.npz", activation="relu")


@pytest.mark.skipif(not PENDULUM.is_dir(), reason="pendulum benchmark weights not present")
@pytest.mark.parametrize("folder, act", [("relu32", "relu"), ("tanh32", "tanh"),
                                         ("leaky_relu32", {"name": "leaky_relu", "slope": 0.01})])
def test_pendulum_csv_weights(folder, act):
    net = FeedForward.from_csv_dir(PENDULUM / folder, act)
    assert (net.n_inputs, net.widths, net.n_outputs) == (2, [32, 32], 1)
    assert net.forward(np.zeros(2)) == pytest.approx([0.0])
    x = np.array([[0.3, -0.2], [1.0, 2.0]])
    W = [np.loadtxt(PENDULUM / folder / f"W{i}.csv", delimiter=",", ndmin=2) for i in (1, 2, 3)]
    phi = make_activation(act).forward
    np.testing.assert_allclose(net.forward(x), phi(phi(x @ W[0].T) @ W[1].T) @ W[2].T, rtol=1e-13)


def test_csv_dir_missing(tmp_path):
    with pytest.raises(InputError, match="W1.csv"):
        FeedForward.from_csv_dir(tmp_path, "relu")
