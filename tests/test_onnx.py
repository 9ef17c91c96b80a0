"""ONNX import (:mod:`nnsos.models.onnx_import`): torch.onnx.export round trips of the msd and MPC controllers, the
same verdict as torch import, refused operators (also on the command line), and hand-built graphs checked against
onnx's reference evaluator."""
from __future__ import annotations

import contextlib
import io
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

onnx = pytest.importorskip("onnx")
torch = pytest.importorskip("torch")

from onnx import TensorProto, helper, numpy_helper  # noqa: E402
from onnx.reference import ReferenceEvaluator  # noqa: E402

from nnsos.errors import InputError  # noqa: E402
from nnsos.examples import get_example, msd  # noqa: E402
from nnsos.io.problem_file import problem_from_dict  # noqa: E402
from nnsos.models.networks import FeedForward, Layer  # noqa: E402
from nnsos.models.onnx_import import from_onnx  # noqa: E402
from nnsos.models.torch_import import SoftplusApprox, TanhApprox, from_torch  # noqa: E402
from nnsos.problem import run_method  # noqa: E402

nn = torch.nn
ROOT = Path(__file__).resolve().parents[1]
RNG = np.random.default_rng(17)


# ---------------------------------------------------------------------- torch controllers and their export
def msd_weights() -> list[tuple[np.ndarray, np.ndarray]]:
    """The msd example's controller ``u = sp(K_hat x+ + 1) - sp(K_hat x+ - 1) - 1``, read off its loop."""
    loop = get_example("msd").loop
    return [(loop.D[3:5, :2], loop.b[3:5]), (np.array([[1.0, -1.0]]), np.array([-1.0]))]


def sequential(weights: list[tuple[np.ndarray, np.ndarray]], act: type) -> "nn.Sequential":
    mods: list = []
    for i, (w, b) in enumerate(weights):
        lin = nn.Linear(w.shape[1], w.shape[0]).double()
        with torch.no_grad():
            lin.weight.copy_(torch.tensor(w))
            lin.bias.copy_(torch.tensor(b))
        mods += [lin] + ([act()] if i < len(weights) - 1 else [])
    return nn.Sequential(*mods)


@pytest.fixture(scope="module")
def mpc_weights(tmp_path_factory) -> list[tuple[np.ndarray, np.ndarray]]:
    """The MPC example's 2-5-5-1 ReLU network, trained briefly into a fresh cache (about 4 s)."""
    from nnsos.examples.mpc import build_mpc_network

    net = build_mpc_network(cache_dir=tmp_path_factory.mktemp("mpc"), epochs=20, samples_grid=20, batch_size=128,
                            lr=1e-2)
    return [(net[f"W{i}"], net[f"b{i}"]) for i in (1, 2, 3)]


def export(module, n: int, dynamo: bool) -> bytes:
    """``module`` exported with a dynamic batch by the TorchScript (``dynamo=False``) or the dynamo exporter."""
    module.eval()
    x = torch.zeros(1, n, dtype=next(module.parameters()).dtype)
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():  # the dynamo exporter prints
        warnings.simplefilter("ignore", (DeprecationWarning, FutureWarning))  # torch's own, on the exporters
        if dynamo:
            pytest.importorskip("onnxscript")
            program = torch.onnx.export(module, (x,), dynamo=True, input_names=["x"], output_names=["u"],
                                        dynamic_shapes=({0: torch.export.Dim("batch")},))
            return program.model_proto.SerializeToString()
        buf = io.BytesIO()
        torch.onnx.export(module, (x,), buf, dynamo=False, input_names=["x"], output_names=["u"],
                          dynamic_axes={"x": {0: "batch"}, "u": {0: "batch"}})
        return buf.getvalue()


def assert_same_network(a: FeedForward, b: FeedForward) -> None:
    assert len(a.layers) == len(b.layers)
    for la, lb in zip(a.layers, b.layers):
        assert np.array_equal(la.W, lb.W) and np.array_equal(la.b, lb.b) and la.spec() == lb.spec()


def test_msd_weights_are_the_examples_controller():
    loop = get_example("msd").loop
    (w1, b1), (w2, b2) = msd_weights()
    net = FeedForward([Layer.build("h", w1, b1, {"name": "softplus_approx", "c_sp": msd.PARAMS["c_sp"]}),
                       Layer.build("o", w2, b2)])
    x = RNG.normal(size=(50, 2)) * 3
    assert np.max(np.abs(net(loop.neurons(x)[:, :2])[:, 0] - msd.control(loop, x))) < 1e-12


@pytest.mark.parametrize("dynamo", [False, True], ids=["torchscript", "dynamo"])
@pytest.mark.parametrize("which", ["msd", "mpc"])
def test_round_trip_equals_torch(which, dynamo, request, tmp_path):
    weights = msd_weights() if which == "msd" else request.getfixturevalue("mpc_weights")
    module = sequential(weights, nn.Softplus if which == "msd" else nn.ReLU)
    data = export(module, 2, dynamo)
    (tmp_path / "c.onnx").write_bytes(data)
    ref = from_torch(module)
    x = RNG.normal(size=(200, 2)) * 2  # |pre-activations| < 20: torch's Softplus is softplus there
    with torch.no_grad():
        u_torch = module(torch.tensor(x)).numpy()
    for source in (data, tmp_path / "c.onnx", str(tmp_path / "c.onnx"), onnx.load_from_string(data)):
        net = from_onnx(source)
        assert_same_network(net, ref)
        assert np.max(np.abs(net(x) - u_torch)) < 1e-9
    assert ref.layers[0].spec() == {"name": "softplus" if which == "msd" else "relu"}
    # float32 weights are copied exactly as float64, as by from_torch
    assert_same_network(from_onnx(export(module.float(), 2, dynamo)), from_torch(module.float()))


def test_same_verdict_as_torch_import(tmp_path):
    """The msd plant with the msd weights and ReLU: GAS both through ``controller.onnx`` and torch import."""
    module = sequential(msd_weights(), nn.ReLU)
    (tmp_path / "ctrl.onnx").write_bytes(export(module, 2, dynamo=False))
    doc = yaml.safe_load((ROOT / "problems" / "msd.yaml").read_text())
    doc["controller"] = {"onnx": "ctrl.onnx"}
    via_onnx = problem_from_dict(doc, tmp_path)
    layers = from_torch(module).to_dict()["layers"]
    del layers[-1]["activation"]  # the output layer's identity is implied
    doc["controller"] = {"layers": layers}
    via_torch = problem_from_dict(doc, tmp_path)
    results = [run_method(p) for p in (via_onnx, via_torch)]
    assert [r.verdict for r in results] == ["GAS", "GAS"], [r.reason for r in results]
    x = RNG.normal(size=(50, 2))
    assert np.array_equal(via_onnx.loop.step(x), via_torch.loop.step(x))


@pytest.mark.parametrize("dynamo", [False, True], ids=["torchscript", "dynamo"])
@pytest.mark.parametrize("approx", [TanhApprox, SoftplusApprox])
def test_nnsos_approximations_are_refused(approx, dynamo):
    """nnsos's own torch modules export to elementwise arithmetic, which is not read as an activation."""
    module = nn.Sequential(nn.Linear(2, 2), approx(), nn.Linear(2, 1)).double()
    with pytest.raises(InputError, match=r"^ONNX node '[^']+' \(op (Mul|Div)\) is not supported; supported: "
                                         r"Gemm, MatMul, Add, Relu"):
        from_onnx(export(module, 2, dynamo))


def test_refused_operator_on_the_command_line(tmp_path):
    module = nn.Sequential(nn.Linear(2, 2), TanhApprox(), nn.Linear(2, 1)).double()
    (tmp_path / "ctrl.onnx").write_bytes(export(module, 2, dynamo=False))
    doc = yaml.safe_load((ROOT / "problems" / "msd.yaml").read_text())
    doc["controller"] = {"onnx": "ctrl.onnx"}
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(doc))
    res = subprocess.run([sys.executable, "-m", "nnsos.cli", "verify", str(tmp_path / "p.yaml"), "--out",
                          str(tmp_path / "out")], capture_output=True, text=True)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().count("\n") == 0
    assert "controller.onnx: ONNX node '/1/Mul' (op Mul) is not supported" in res.stderr


def test_problem_file_entries(tmp_path):
    doc = yaml.safe_load((ROOT / "problems" / "msd.yaml").read_text())
    doc["controller"] = {"onnx": "ctrl.onnx", "activation": "relu"}
    with pytest.raises(InputError, match=r"^controller\.activation: applies only to controller\.file or "
                                         r"controller\.csv_dir; an ONNX network's operators give its activations"):
        problem_from_dict(doc, tmp_path)
    doc["controller"] = {"onnx": "ctrl.onnx"}
    with pytest.raises(InputError, match=r"^controller\.onnx: .*ctrl\.onnx' not found"):
        problem_from_dict(doc, tmp_path)
    (tmp_path / "ctrl.onnx").write_bytes(b"not a model")
    with pytest.raises(InputError, match=r"^controller\.onnx: .*cannot read the ONNX model"):
        problem_from_dict(doc, tmp_path)
    (tmp_path / "ctrl.onnx").write_bytes(export(sequential(msd_weights(), nn.ReLU)[:2], 2, dynamo=False))
    with pytest.raises(InputError, match=r"^plant\.B: expected shape \(2, 2\), got \(2, 1\)"):  # 2 outputs
        problem_from_dict(doc, tmp_path)


def test_without_onnx_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "onnx", None)
    with pytest.raises(InputError, match=r"^ONNX import needs onnx: pip install onnx==1\.23\.2"):
        from_onnx(b"")


# ---------------------------------------------------------------------- hand-built graphs
def model(nodes: list, inits: dict[str, object], shape: list | None = None, opset: int = 17,
          out_shape: list | None = None):
    """A float64 graph from ``x`` to ``u`` (the last node's output)."""
    graph = helper.make_graph(
        nodes, "g", [helper.make_tensor_value_info("x", TensorProto.DOUBLE, shape or ["batch", 2])],
        [helper.make_tensor_value_info(nodes[-1].output[0], TensorProto.DOUBLE, out_shape or [None, None])],
        [numpy_helper.from_array(np.asarray(v, dtype=np.int64 if k.startswith("shape") or k.startswith("axes")
                                            else float), k) for k, v in inits.items()])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])


def assert_matches_reference(m, n_in: int = 2, rank: int = 2) -> FeedForward:
    """The imported network agrees with onnx's reference evaluator on random inputs (batch or single)."""
    net = from_onnx(m)
    x = RNG.normal(size=(40, n_in)) * 3
    if rank == 2:
        expect = ReferenceEvaluator(m).run(None, {"x": x})[0]
    else:
        expect = np.stack([ReferenceEvaluator(m).run(None, {"x": xi})[0].reshape(-1) for xi in x])
    assert np.max(np.abs(net(x) - expect.reshape(len(x), -1))) < 1e-12
    return net


W1, B1 = RNG.normal(size=(3, 2)), RNG.normal(size=3)
W2, B2 = RNG.normal(size=(1, 3)), RNG.normal(size=1)


@pytest.mark.parametrize("bounds, spec", [((-0.5, 0.75), {"name": "saturation", "lo": -0.5, "hi": 0.75}),
                                          ((0.0, None), {"name": "relu"}), ((-0.5, None), {"name": "relu"}),
                                          ((None, 0.25), {"name": "relu"}), ((None, None), None)])
@pytest.mark.parametrize("form", ["inputs", "attributes"])
def test_clip(bounds, spec, form):
    """Clip is the saturation, or with one bound the exact relu rewriting, or with none the identity."""
    lo, hi = bounds
    if form == "inputs":
        clip = helper.make_node("Clip", ["h", "lo" if lo is not None else "", "hi" if hi is not None else ""],
                                ["c"], name="clip")
        inits = {k: v for k, v in (("lo", lo), ("hi", hi)) if v is not None}
    else:
        clip = helper.make_node("Clip", ["h"], ["c"], name="clip",
                                **{k: v for k, v in (("min", lo), ("max", hi)) if v is not None})
        inits = {}
    m = model([helper.make_node("Gemm", ["x", "W1", "B1"], ["h"], transB=1), clip,
               helper.make_node("Gemm", ["c", "W2", "B2"], ["u"], transB=1)],
              {"W1": W1, "B1": B1, "W2": W2, "B2": B2, **inits}, opset=17 if form == "inputs" else 10)
    net = assert_matches_reference(m)
    assert [layer.spec() for layer in net.layers[:-1]] == ([spec] if spec else [])
    if lo is not None and hi is not None:
        assert np.array_equal(net.layers[0].W, W1) and np.array_equal(net.layers[1].W, W2)


def test_gemm_attributes_and_composition():
    """transB = 0, alpha, beta and a [1, m] C; consecutive affine nodes are one layer."""
    B, C = RNG.normal(size=(2, 3)), RNG.normal(size=(1, 3))
    m = model([helper.make_node("Gemm", ["x", "B", "C"], ["h"], name="g", alpha=0.5, beta=2.0, transB=0),
               helper.make_node("Relu", ["h"], ["r"]),
               helper.make_node("Gemm", ["r", "W2"], ["a"], transB=1),  # no C
               helper.make_node("Gemm", ["a", "S", "T"], ["u"], alpha=3.0)], {"B": B, "C": C, "W2": W2, "S": [[2.0]],
                                                                             "T": [0.25]})
    net = assert_matches_reference(m)
    assert len(net.layers) == 2 and net.layers[0].spec() == {"name": "relu"}
    assert np.array_equal(net.layers[0].W, 0.5 * B.T) and np.array_equal(net.layers[0].b, 2.0 * C[0])
    assert np.allclose(net.layers[1].W, 6.0 * W2, rtol=1e-15) and net.layers[1].b.tolist() == [0.25]


@pytest.mark.parametrize("order", ["x@M+c", "c+x@M", "(x+d)@M+c"])
def test_matmul_add_with_constant_node(order):
    """MatMul and Add of an initializer or a Constant node, either operand order, composed into one layer."""
    shift = [helper.make_node("Add", ["d", "x"], ["xd"])] if order.startswith("(") else []
    matmul = helper.make_node("MatMul", ["xd" if shift else "x", "M"], ["h"])
    bias = helper.make_node("Constant", [], ["c"], value=numpy_helper.from_array(B1))
    add = helper.make_node("Add", ["c", "h"] if order == "c+x@M" else ["h", "c"], ["a"])
    m = model(shift + [matmul, bias, add, helper.make_node("Tanh", ["a"], ["t"]),
                       helper.make_node("Sigmoid", ["t"], ["s"]), helper.make_node("MatMul", ["s", "M2"], ["u"])],
              {"M": W1.T, "M2": W2.T, "d": [0.5, -0.25]})
    net = assert_matches_reference(m)
    assert np.array_equal(net.layers[0].W, W1)
    if shift:
        assert np.allclose(net.layers[0].b, B1 + W1 @ [0.5, -0.25], rtol=1e-15, atol=1e-15)
    else:
        assert np.array_equal(net.layers[0].b, B1)
    assert [layer.spec() for layer in net.layers] == [{"name": "tanh"}, {"name": "sigmoid"}, {"name": "identity"}]


def test_single_vector_input_and_shape_nodes():
    """A ``[2]`` input: M @ x, Unsqueeze/Flatten/Reshape/Squeeze keep the one row; softplus, leaky relu."""
    m = model([helper.make_node("MatMul", ["M", "x"], ["h"]), helper.make_node("Add", ["h", "c"], ["a"]),
               helper.make_node("Unsqueeze", ["a", "axes0"], ["a2"]), helper.make_node("Softplus", ["a2"], ["s"]),
               helper.make_node("Flatten", ["s"], ["f"]), helper.make_node("Gemm", ["f", "W2", "B2"], ["g"], transB=1),
               helper.make_node("LeakyRelu", ["g"], ["l"], alpha=0.25),
               helper.make_node("Reshape", ["l", "shape"], ["r"]),
               helper.make_node("Identity", ["r"], ["i"]), helper.make_node("Unsqueeze", ["i", "axes0"], ["i2"]),
               helper.make_node("Squeeze", ["i2", "axes0"], ["u"])],
              {"M": W1, "c": B1, "axes0": [0], "W2": W2, "B2": B2, "shape": [-1]}, shape=[2], out_shape=[1])
    net = assert_matches_reference(m, rank=1)
    assert [layer.spec() for layer in net.layers] == [{"name": "softplus"}, {"name": "leaky_relu", "slope": 0.25},
                                                      {"name": "identity"}]


def test_thresholded_softplus_pattern():
    """``Where(x > t, x, softplus(x))``: softplus for ``t >= 20`` (torch import's rule), refused below."""
    def where_model(t: float):
        return model([helper.make_node("Gemm", ["x", "W1", "B1"], ["h"], transB=1),
                      helper.make_node("Softplus", ["h"], ["sp"], name="sp"),
                      helper.make_node("Greater", ["h", "t"], ["big"]),
                      helper.make_node("Where", ["big", "h", "sp"], ["s"], name="where"),
                      helper.make_node("Gemm", ["s", "W2", "B2"], ["u"], transB=1)],
                     {"W1": W1, "B1": B1, "W2": W2, "B2": B2, "t": t})
    net = from_onnx(where_model(20.0))
    assert net.layers[0].spec() == {"name": "softplus"} and np.array_equal(net.layers[0].W, W1)
    with pytest.raises(InputError, match=r"^ONNX node 'where' \(op Where\): torch's Softplus with threshold 5\.0"):
        from_onnx(where_model(5.0))


@pytest.mark.parametrize("nodes, inits, pattern", [
    ([helper.make_node("Gemm", ["x", "W", "B1"], ["u"], name="g", transB=1)], {"W": RNG.normal(size=(3, 4))},
     r"^ONNX node 'g' \(op Gemm\): B has shape \[3, 4\] \(transB=1\), expected 2 rows of op\(B\)"),
    ([helper.make_node("Gemm", ["x", "W", "C"], ["u"], name="g", transB=1)], {"W": W1, "C": np.ones((2, 3))},
     r"^ONNX node 'g' \(op Gemm\): C has shape \[2, 3\], expected \[3\] or \[1, 3\]"),
    ([helper.make_node("Gemm", ["W", "x"], ["u"], name="g")], {"W": np.ones((2, 2))},
     r"^ONNX node 'g' \(op Gemm\): the chain's value must be input A"),
    ([helper.make_node("MatMul", ["x", "M"], ["u"], name="mm")], {"M": np.ones((3, 1))},
     r"^ONNX node 'mm' \(op MatMul\): expected x @ M with M of shape \[n, m\] \(n = 2\)"),
    ([helper.make_node("Relu", ["x"], ["r"], name="r"), helper.make_node("Tanh", ["x"], ["t"], name="t"),
      helper.make_node("Add", ["r", "t"], ["u"], name="a")], {},
     r"^ONNX node 't' \(op Tanh\): the graph branches"),
    ([helper.make_node("Relu", ["x"], ["r"], name="r"), helper.make_node("Add", ["r", "r"], ["u"], name="a")], {},
     r"^ONNX node 'a' \(op Add\): the graph branches"),
    ([helper.make_node("Mul", ["x", "B1"], ["u"], name="/1/Mul")], {"B1": [2.0]},
     r"^ONNX node '/1/Mul' \(op Mul\) is not supported; supported: Gemm, MatMul, Add, Relu, LeakyRelu, Tanh, "
     r"Sigmoid, Softplus, Clip, Identity, Flatten, Reshape, Squeeze, Unsqueeze, Constant \(MatMul and Add with"),
    ([helper.make_node("Reshape", ["x", "shape"], ["u"], name="rs")], {"shape": [-1]},
     r"^ONNX node 'rs' \(op Reshape\): shape \[-1\] does not fit the input \['batch', 2\]"),
    ([helper.make_node("Flatten", ["x"], ["u"], name="fl", axis=0)], {},
     r"^ONNX node 'fl' \(op Flatten\): merges the batch dimension"),
    ([helper.make_node("LeakyRelu", ["x"], ["u"], name="lr", alpha=1.5)], {},
     r"^ONNX node 'lr' \(op LeakyRelu\): leaky_relu\.slope: expected a value in \[0, 1\)"),
    ([helper.make_node("Clip", ["x", "lo", "hi"], ["u"], name="cl")], {"lo": 1.0, "hi": 1.0},
     r"^ONNX node 'cl' \(op Clip\): expected min < max"),
    ([helper.make_node("Relu", ["x"], ["r"]), helper.make_node("Relu", ["x"], ["u"], name="second")], {},
     r"^ONNX node 'second' \(op Relu\): the graph branches"),
], ids=["gemm-B", "gemm-C", "gemm-operand", "matmul-shape", "branch", "twice", "mul", "reshape-batch",
        "flatten-batch", "leaky-slope", "clip-empty", "two-readers"])
def test_refused_graphs(nodes, inits, pattern):
    with pytest.raises(InputError, match=pattern):
        from_onnx(model(nodes, {"B1": B1, **inits}))


def test_graph_interface_is_checked():
    m = model([helper.make_node("Relu", ["x"], ["u"])], {}, shape=["batch", "n"])
    with pytest.raises(InputError, match=r"^ONNX graph: input 'x' must be a floating-point tensor of shape \[n\] "
                                         r"or \[batch, n\] with n static"):
        from_onnx(m)
    m = model([helper.make_node("Relu", ["x"], ["u"])], {}, out_shape=["batch", 3])
    with pytest.raises(InputError, match=r"^ONNX graph: output 'u' is declared with 3 features, the nodes compute 2"):
        from_onnx(m)
    with pytest.raises(InputError, match=r"cannot read the ONNX model"):
        from_onnx(b"\x08\x07garbage")
    identity = from_onnx(model([helper.make_node("Identity", ["x"], ["u"])], {}))
    assert np.array_equal(identity(np.eye(2)), np.eye(2))
