"""Import feedforward controllers from ONNX models into :class:`~nnsos.models.networks.FeedForward`.

The graph must be one chain of nodes from its single input (shape ``[n]`` or ``[batch, n]``, ``n`` static) to its
single output; every other node input is a constant (an initializer, a ``Constant`` node or an ``Identity`` of
one). Supported operators (default domain):

* affine: ``Gemm`` (``transB``, ``alpha``, ``beta``, optional ``C``; the chain's value is ``A`` with
  ``transA = 0``), ``MatMul`` by a constant matrix (``x @ M``, or ``M @ x`` for a 1-D ``x``) and ``Add`` of a
  constant (either operand order). Consecutive affine nodes are composed into one affine map: a ``Gemm`` (with
  ``alpha = beta = 1``) or a ``MatMul`` followed by ``Add`` copies the weights exactly, a longer composition
  multiplies them out in float64 (rounded; the network imported, and verified, is the composed one);
* activations, mapped as :mod:`nnsos.models.torch_import` maps the torch modules: ``Relu``, ``LeakyRelu``
  (``alpha`` in ``[0, 1)``), ``Tanh``, ``Sigmoid``, ``Softplus`` (the true functions of :mod:`nnsos.models.smooth`)
  and ``Clip`` (``min``/``max`` as inputs or, before opset 11, attributes): both bounds give the saturation,
  ``min = 0`` alone ReLU, another one-sided bound the rewriting ``max(v, lo) = lo + relu(v - lo)``,
  ``min(v, hi) = hi - relu(hi - v)`` (shifts composed into the neighbouring affine maps), no bound the identity.
  The pattern ``Where(Greater(x, t), x, Softplus(x))`` that ``torch.onnx.export(..., dynamo=True)`` writes for
  ``nn.Softplus`` is read as softplus for ``t >= 20``, the rule of
  :data:`~nnsos.models.torch_import.SOFTPLUS_THRESHOLD`;
* shape only: ``Identity``, ``Flatten``, ``Reshape``, ``Squeeze``, ``Unsqueeze``, as long as the result is again
  ``[n]`` or ``[batch, n]`` with the same batch.

Anything else is refused with an :class:`~nnsos.errors.InputError` naming the node and its operator. Weights of any
floating type are copied as float64 (exact). ``onnx`` is imported lazily: without it :func:`from_onnx` raises an
:class:`~nnsos.errors.InputError` asking for ``pip install onnx==1.23.2``.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nnsos.errors import InputError
from nnsos.models.activations import Activation, LeakyReLU, ReLU, Saturation
from nnsos.models.networks import FeedForward, assemble_network
from nnsos.models.smooth import Sigmoid, Softplus, Tanh
from nnsos.models.torch_import import SOFTPLUS_THRESHOLD

__all__ = ["SUPPORTED", "from_onnx"]
SUPPORTED = ("Gemm", "MatMul", "Add", "Relu", "LeakyRelu", "Tanh", "Sigmoid", "Softplus", "Clip", "Identity",
             "Flatten", "Reshape", "Squeeze", "Unsqueeze", "Constant")
"""The operators :func:`from_onnx` reads (``MatMul`` and ``Add`` with a constant operand)."""
ACTIVATIONS: dict[str, Callable[[], Activation]] = {"Relu": ReLU, "Tanh": Tanh, "Sigmoid": Sigmoid,
                                                   "Softplus": Softplus}
"""The parameterless activation operators and their nnsos activations (the true functions, as torch import)."""
Dim = int | str  # a static size, or the name of the symbolic batch size


def _onnx() -> Any:
    try:
        import onnx
    except ImportError:
        raise InputError("ONNX import needs onnx: pip install onnx==1.23.2 (or pip install -e .[onnx])") from None
    return onnx


def _load(source: Any) -> Any:
    """The checked ``ModelProto`` of a path, the bytes of a model, or a ``ModelProto``."""
    onnx = _onnx()
    decode_error = importlib.import_module("google.protobuf.message").DecodeError
    if isinstance(source, onnx.ModelProto):
        model, what = source, "ONNX model"
    else:
        what = "ONNX model" if isinstance(source, (bytes, bytearray)) else str(source)
        try:
            model = (onnx.load_from_string(bytes(source)) if isinstance(source, (bytes, bytearray))
                     else onnx.load(Path(source)))
        except (OSError, ValueError, decode_error) as exc:
            raise InputError(f"{what}: cannot read the ONNX model: {type(exc).__name__}: {exc}") from None
    try:
        onnx.checker.check_model(model)
    except onnx.checker.ValidationError as exc:
        raise InputError(f"{what}: not a valid ONNX model: {str(exc).strip().splitlines()[0]}") from None
    return model


def _where(node: Any, index: int) -> str:
    return f"ONNX node {node.name or f'#{index}'!r} (op {node.op_type})"


def _attrs(node: Any) -> dict[str, Any]:
    helper = _onnx().helper
    return {a.name: helper.get_attribute_value(a) for a in node.attribute}


def _constant_value(node: Any, where: str) -> np.ndarray:
    """The value of a ``Constant`` node."""
    onnx = _onnx()
    attrs = _attrs(node)
    if len(attrs) != 1 or next(iter(attrs)) not in ("value", "value_float", "value_floats", "value_int", "value_ints"):
        raise InputError(f"{where}: expected one numeric 'value' attribute, got {sorted(attrs)}")
    value = next(iter(attrs.values()))
    return onnx.numpy_helper.to_array(value) if isinstance(value, onnx.TensorProto) else np.array(value)


def _softplus_patterns(nodes: list[Any], consts: dict[str, np.ndarray]) -> list[Any]:
    """``nodes`` with each ``Where(Greater(x, t), x, Softplus(x))`` (torch's thresholded softplus) as one
    ``Softplus`` node named like the original one; ``t`` below :data:`SOFTPLUS_THRESHOLD` is refused."""
    producer = {out: node for node in nodes for out in node.output}
    uses: dict[str, int] = {}
    for node in nodes:
        for name in node.input:
            uses[name] = uses.get(name, 0) + 1
    dropped, replaced = set(), {}
    for node in nodes:
        if node.op_type != "Where" or len(node.input) != 3:
            continue
        cond, _, soft = (producer.get(name) for name in node.input)
        if (cond is None or soft is None or cond.op_type != "Greater" or soft.op_type != "Softplus"
                or list(cond.input)[:1] != [node.input[1]] or list(soft.input) != [node.input[1]]
                or cond.input[1] not in consts or uses[node.input[0]] != 1 or uses[node.input[2]] != 1):
            continue
        t = consts[cond.input[1]]
        if t.size != 1 or not float(t.reshape(-1)[0]) >= SOFTPLUS_THRESHOLD:
            raise InputError(f"{_where(node, nodes.index(node))}: torch's Softplus with threshold {t.tolist()} (x "
                             f"where x > threshold): below {SOFTPLUS_THRESHOLD:g} it differs from softplus by up "
                             "to log(1 + e^-threshold)")
        dropped |= {id(cond), id(soft)}
        replaced[id(node)] = _onnx().helper.make_node("Softplus", [node.input[1]], [node.output[0]], name=soft.name)
    return [replaced.get(id(node), node) for node in nodes if id(node) not in dropped]


def _rows(dims: tuple[Dim, ...]) -> Dim:
    return 1 if len(dims) == 1 else dims[0]


def _size(dims: tuple[Dim, ...] | list[Dim]) -> tuple[tuple[str, ...], int]:
    """The number of elements as the symbolic sizes and the product of the static ones."""
    return tuple(sorted(d for d in dims if isinstance(d, str))), int(np.prod([d for d in dims if isinstance(d, int)]))


def _merged(dims: tuple[Dim, ...], where: str) -> Dim:
    """The size of ``dims`` merged into one; a symbolic batch merges only with 1s."""
    symbols, size = _size(dims)
    if not symbols:
        return size
    if len(symbols) > 1 or size != 1:
        raise InputError(f"{where}: merges the batch dimension with others (shape {list(dims)})")
    return symbols[0]


class _Chain:
    """The chain's current value (name, shape) and the network items read so far.

    Affine nodes accumulate in ``pending`` (``W`` and ``b``, either ``None`` for ``I`` and ``0``); an activation
    closes it into a ``linear`` item.
    """

    def __init__(self, name: str, dims: tuple[Dim, ...]) -> None:
        self.name, self.dims = name, dims
        self.items: list[tuple[str, Any]] = []
        self.pending: tuple[np.ndarray | None, np.ndarray | None] | None = None

    @property
    def n(self) -> int:
        """Features of the current value."""
        return int(self.dims[-1])

    def affine(self, W: np.ndarray | None, b: np.ndarray | None) -> None:
        """Compose ``z -> W z + b`` after the pending affine map."""
        if self.pending is not None:
            W0, b0 = self.pending
            shifted = b0 if W is None or b0 is None else W @ b0
            b = shifted if b is None else b if shifted is None else shifted + b
            W = W0 if W is None else W if W0 is None else W @ W0
        self.pending = (W, b)
        if W is not None:
            self.dims = self.dims[:-1] + (W.shape[0],)

    def activation(self, act: Activation) -> None:
        W, b = self.pending or (None, None)
        self.items += [("linear", (np.eye(self.n) if W is None else W, b)), ("act", act)]
        self.pending = None

    def shape(self, dims: tuple[Dim, ...], where: str) -> None:
        """A shape-only node: the result must be ``[n]`` or ``[batch, n]`` with the same batch."""
        if not (len(dims) in (1, 2) and dims[-1] == self.n and _rows(dims) == _rows(self.dims)):
            raise InputError(f"{where}: turns shape {list(self.dims)} into {list(dims)}; expected [{self.n}] or "
                             f"[batch, {self.n}] with the same batch")
        self.dims = dims

    def network(self) -> FeedForward:
        W, b = self.pending or (None, None)
        return assemble_network(self.items + [("linear", (np.eye(self.n) if W is None else W, b))])


class _Reader:
    """Walks the graph's nodes in their (topological) order, one handler per operator."""

    def __init__(self, graph: Any) -> None:
        onnx = _onnx()
        self.consts = {t.name: onnx.numpy_helper.to_array(t) for t in graph.initializer}
        inputs = [v for v in graph.input if v.name not in self.consts]
        if len(inputs) != 1 or len(graph.output) != 1:
            raise InputError(f"ONNX graph: expected one input and one output, got inputs "
                             f"{[v.name for v in inputs]} and outputs {[v.name for v in graph.output]}")
        self.chain = _Chain(inputs[0].name, _input_dims(inputs[0]))
        self.data = {inputs[0].name}  # every value computed from the input
        self.output = graph.output[0]
        self.handlers: dict[str, Callable[[Any, int, str], None]] = {
            "Gemm": self._gemm, "MatMul": self._matmul, "Add": self._add, "Clip": self._clip,
            "LeakyRelu": self._leaky_relu, "Identity": lambda node, k, where: None, "Flatten": self._flatten,
            "Reshape": self._reshape, "Squeeze": self._squeeze, "Unsqueeze": self._unsqueeze,
            **{op: self._activation for op in ACTIVATIONS}}

    def read(self, nodes: list[Any]) -> FeedForward:
        for i, node in enumerate(nodes):  # constants first: the softplus pattern needs its threshold
            if node.op_type == "Constant" and node.domain in ("", "ai.onnx"):
                self.consts[node.output[0]] = _constant_value(node, _where(node, i))
            elif node.op_type == "Identity" and node.input[0] in self.consts:
                self.consts[node.output[0]] = self.consts[node.input[0]]
        nodes = _softplus_patterns(nodes, self.consts)
        for i, node in enumerate(nodes):
            where = _where(node, i)
            if node.domain not in ("", "ai.onnx") or (node.op_type not in self.handlers and node.op_type != "Constant"):
                raise InputError(f"{where} is not supported; supported: {', '.join(SUPPORTED)} (MatMul and Add "
                                 "with a constant operand)")
            if node.output[0] in self.consts:
                continue
            own = [k for k, name in enumerate(node.input) if name in self.data]
            if not own:
                raise InputError(f"{where}: computes from constants only; only Constant and Identity may")
            if any(node.input[k] != self.chain.name for k in own) or len(own) > 1 or len(node.output) > 1:
                raise InputError(f"{where}: the graph branches (it reads {[node.input[k] for k in own]}, the "
                                 f"chain's value is {self.chain.name!r}); expected a single chain of nodes")
            self.handlers[node.op_type](node, own[0], where)
            self.chain.name = node.output[0]
            self.data.add(node.output[0])
        if self.output.name != self.chain.name:
            raise InputError(f"ONNX graph: the output {self.output.name!r} is not the end of the chain of nodes "
                             f"from the input ({self.chain.name!r})")
        declared = _declared_dims(self.output)
        if declared is not None and len(declared) == len(self.chain.dims) and declared[-1] not in (self.chain.n, None):
            raise InputError(f"ONNX graph: output {self.output.name!r} is declared with {declared[-1]} features, the "
                             f"nodes compute {self.chain.n}")
        return self.chain.network()

    # ------------------------------------------------------------------ helpers
    def _const(self, node: Any, slot: int, where: str, what: str, finite: bool = True) -> np.ndarray | None:
        """The constant input ``slot`` as a float array (``None`` if absent), finite unless ``finite`` is false."""
        if slot >= len(node.input) or not node.input[slot]:
            return None
        if node.input[slot] not in self.consts:
            raise InputError(f"{where}: {what} must be a constant (initializer or Constant node)")
        try:
            value = np.asarray(self.consts[node.input[slot]], dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{where}: {what} must be numeric") from None
        if not np.all(np.isfinite(value) if finite else ~np.isnan(value)):
            raise InputError(f"{where}: {what} has NaN{' or infinite' if finite else ''} entries")
        return value

    def _operand(self, node: Any, slot: int, where: str, what: str) -> np.ndarray:
        """The required constant input ``slot``."""
        value = self._const(node, slot, where, what)
        if value is None:
            raise InputError(f"{where}: missing {what}")
        return value

    def _ints(self, node: Any, slot: int, attr: str, where: str) -> list[int] | None:
        """Integer list from input ``slot`` (newer opsets) or attribute ``attr`` (older ones)."""
        value = self._const(node, slot, where, attr)
        if value is None:
            raw = _attrs(node).get(attr)
            return None if raw is None else [int(a) for a in raw]
        return [int(a) for a in value.reshape(-1)]

    def _axes(self, node: Any, rank: int, where: str, added: bool = False) -> list[int] | None:
        """Squeeze's (or, ``added``, Unsqueeze's) ``axes`` of a value of ``rank``, sorted and non-negative."""
        axes = self._ints(node, 1, "axes", where)
        if axes is None:
            return None
        rank += len(axes) if added else 0
        if not all(-rank <= a < rank for a in axes) or len(set(a % rank for a in axes)) != len(axes):
            raise InputError(f"{where}: axes {axes} out of range or repeated for rank {rank}")
        return sorted(a % rank for a in axes)

    # ------------------------------------------------------------------ affine nodes
    def _gemm(self, node: Any, k: int, where: str) -> None:
        attrs = _attrs(node)
        if k != 0 or attrs.get("transA", 0):
            raise InputError(f"{where}: the chain's value must be input A with transA = 0 (a batch of rows)")
        if len(self.chain.dims) != 2:
            raise InputError(f"{where}: input A has shape {list(self.chain.dims)}, expected [batch, {self.chain.n}]")
        B = self._operand(node, 1, where, "B")
        op_b = B.T if attrs.get("transB", 0) else B
        if B.ndim != 2 or op_b.shape[0] != self.chain.n:
            raise InputError(f"{where}: B has shape {list(B.shape)} (transB={attrs.get('transB', 0)}), expected "
                             f"{self.chain.n} rows of op(B) for the {self.chain.n} input features")
        alpha, beta = float(attrs.get("alpha", 1.0)), float(attrs.get("beta", 1.0))
        W = op_b.T if alpha == 1.0 else alpha * op_b.T
        C = self._const(node, 2, where, "C")
        self.chain.affine(W, None if C is None else beta * self._bias(C, W.shape[0], where, "C"))

    def _bias(self, c: np.ndarray, m: int, where: str, what: str) -> np.ndarray:
        """A constant added to every row of ``m`` features: shape ``[]``, ``[1]``, ``[m]``, ``[1, 1]`` or ``[1, m]``."""
        if c.ndim > 2 or (c.ndim == 2 and c.shape[0] != 1) or (c.ndim and c.shape[-1] not in (1, m)):
            raise InputError(f"{where}: {what} has shape {list(c.shape)}, expected [{m}] or [1, {m}] (the same for "
                             "every batch row) or a scalar")
        if c.ndim == 2 and len(self.chain.dims) == 1:  # [m] + [1, m] is [1, m]
            self.chain.dims = (1, self.chain.n)
        return np.broadcast_to(c.reshape(-1), (m,)).copy()

    def _matmul(self, node: Any, k: int, where: str) -> None:
        M = self._operand(node, 1 - k, where, "the other operand")
        if M.ndim != 2 or M.shape[0 if k == 0 else 1] != self.chain.n or (k == 1 and len(self.chain.dims) != 1):
            form = "x @ M with M of shape [n, m]" if k == 0 else "M @ x with x of shape [n] and M of shape [m, n]"
            raise InputError(f"{where}: expected {form} (n = {self.chain.n}), got the constant of shape "
                             f"{list(M.shape)} and the chain's value of shape {list(self.chain.dims)}")
        self.chain.affine(M.T if k == 0 else M, None)

    def _add(self, node: Any, k: int, where: str) -> None:
        c = self._operand(node, 1 - k, where, "the other operand")
        self.chain.affine(None, self._bias(c, self.chain.n, where, "the constant operand"))

    # ------------------------------------------------------------------ activations
    def _activation(self, node: Any, k: int, where: str) -> None:
        self.chain.activation(ACTIVATIONS[node.op_type]())

    def _leaky_relu(self, node: Any, k: int, where: str) -> None:
        try:
            self.chain.activation(LeakyReLU(float(_attrs(node).get("alpha", 0.01))))
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None

    def _clip(self, node: Any, k: int, where: str) -> None:
        attrs = _attrs(node)
        bounds = []
        for slot, name, absent in ((1, "min", -np.inf), (2, "max", np.inf)):
            value = self._const(node, slot, where, name, finite=False)
            if value is not None and value.size != 1:
                raise InputError(f"{where}: {name} must be a scalar, got shape {list(value.shape)}")
            bound = float(value.reshape(-1)[0]) if value is not None else float(attrs.get(name, absent))
            if np.isnan(bound) or bound == -absent:
                raise InputError(f"{where}: {name} = {bound} is not a bound")
            bounds.append(None if bound == absent else bound)
        lo, hi = bounds
        ones = np.ones(self.chain.n)
        if lo is not None and hi is not None:
            if not lo < hi:
                raise InputError(f"{where}: expected min < max, got min={lo}, max={hi}")
            self.chain.activation(Saturation(lo, hi))
        elif lo == 0.0:
            self.chain.activation(ReLU())
        elif lo is not None:  # max(v, lo) = lo + relu(v - lo)
            self.chain.affine(None, -lo * ones)
            self.chain.activation(ReLU())
            self.chain.affine(None, lo * ones)
        elif hi is not None:  # min(v, hi) = hi - relu(hi - v)
            self.chain.affine(-np.eye(self.chain.n), hi * ones)
            self.chain.activation(ReLU())
            self.chain.affine(-np.eye(self.chain.n), hi * ones)

    # ------------------------------------------------------------------ shape nodes
    def _flatten(self, node: Any, k: int, where: str) -> None:
        dims = self.chain.dims
        axis = int(_attrs(node).get("axis", 1)) % (len(dims) + 1)
        self.chain.shape((_merged(dims[:axis], where), _merged(dims[axis:], where)), where)

    def _reshape(self, node: Any, k: int, where: str) -> None:
        dims, target = self.chain.dims, self._ints(node, 1, "shape", where) or []
        keep = not _attrs(node).get("allowzero", 0)
        if keep and any(t == 0 for t in target[len(dims):]):
            raise InputError(f"{where}: shape {target} copies a dimension the input {list(dims)} does not have")
        out: list[Dim] = [dims[i] if t == 0 and keep else t for i, t in enumerate(target)]
        (symbols, total), (known_symbols, known) = _size(dims), _size([d for d in out if d != -1])
        missing = [d for d in symbols if d not in known_symbols]
        if out.count(-1) == 1 and known > 0 and total % known == 0 and len(missing) <= 1:
            if not missing:
                out[out.index(-1)] = total // known
            elif total == known:  # the -1 is the batch
                out[out.index(-1)] = missing[0]
        if -1 in out or any(d < 0 for d in out if isinstance(d, int)) or _size(out) != (symbols, total):
            raise InputError(f"{where}: shape {target} does not fit the input {list(dims)}")
        self.chain.shape(tuple(out), where)

    def _squeeze(self, node: Any, k: int, where: str) -> None:
        dims = self.chain.dims
        axes = self._axes(node, len(dims), where)
        axes = [i for i, d in enumerate(dims) if d == 1] if axes is None else axes
        if any(dims[a] != 1 for a in axes):
            raise InputError(f"{where}: squeezes axes {axes} of shape {list(dims)}, which are not all of size 1")
        self.chain.shape(tuple(d for i, d in enumerate(dims) if i not in axes), where)

    def _unsqueeze(self, node: Any, k: int, where: str) -> None:
        dims = list(self.chain.dims)
        axes = self._axes(node, len(dims), where, added=True)
        if not axes:
            raise InputError(f"{where}: expected the axes to insert")
        for a in axes:
            dims.insert(a, 1)
        self.chain.shape(tuple(dims), where)


def _declared_dims(value: Any) -> tuple[int | None, ...] | None:
    """The declared shape of a graph value (``None`` for a symbolic size), or ``None`` if there is none."""
    tensor = value.type.tensor_type
    if not tensor.HasField("shape"):
        return None
    return tuple(d.dim_value if d.HasField("dim_value") else None for d in tensor.shape.dim)


def _input_dims(value: Any) -> tuple[Dim, ...]:
    """The graph input's shape: ``[n]`` or ``[batch, n]`` with ``n`` static and a floating type."""
    onnx = _onnx()
    floats = {onnx.TensorProto.FLOAT, onnx.TensorProto.DOUBLE, onnx.TensorProto.FLOAT16, onnx.TensorProto.BFLOAT16}
    declared = _declared_dims(value)
    if value.type.tensor_type.elem_type not in floats or declared is None or len(declared) not in (1, 2) \
            or not declared[-1]:
        raise InputError(f"ONNX graph: input {value.name!r} must be a floating-point tensor of shape [n] or "
                         f"[batch, n] with n static, got {declared} of type {value.type.tensor_type.elem_type}")
    n, batch = int(declared[-1]), declared[0] if len(declared) == 2 else None
    if len(declared) == 1:
        return (n,)
    return (batch if batch else value.type.tensor_type.shape.dim[0].dim_param or "batch", n)


def from_onnx(source: str | Path | bytes | Any) -> FeedForward:
    """The feedforward network of an ONNX model (see the module docstring for what is read).

    Parameters
    ----------
    source
        A path of an ``.onnx`` file, the bytes of a model, or an ``onnx.ModelProto``.
    """
    model = _load(source)
    return _Reader(model.graph).read(list(model.graph.node))
