"""Feedforward neural-network controllers; implicit networks / RENs are re-exported from :mod:`nnsos.models.implicit`.

:class:`FeedForward` is the ``ell``-layer network of eq:OverallFFNeuralNet and eq:MatrixMultiplicationNeuralNet,
``phi(x) = f_{ell+1} o phi_ell o f_ell o ... o phi_1 o f_1(x)`` with ``f_i(z) = W_i z + b_i``; its hidden-layer
outputs are the lifting variables of eq:HiddenLayerNeuralNet. All affine maps are ``layers[0..ell]``; the
last, ``layers[ell]``, is the output layer and has identity activations (loaders append ``W = I`` when a
description ends with a nonlinearity). :class:`Layer` is one affine map with its per-neuron activations;
:meth:`FeedForward.to_implicit` writes the network as an :class:`~nnsos.models.implicit.ImplicitNetwork`;
:func:`assemble_network` builds one from the items that the torch and ONNX importers read.

:class:`~nnsos.models.implicit.ImplicitNetwork`, :class:`~nnsos.models.implicit.SolveError` and the shared
helpers (``as_array``, ``slope_range``, ``ActivationBank``, ``ActivationSpec``) are defined in
:mod:`nnsos.models.implicit` and re-exported here, so ``from nnsos.models.networks import ImplicitNetwork``
keeps working.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from nnsos.errors import DimensionError, InputError, expect_shape
from nnsos.models import enclosures  # noqa: F401  (registers "tanh", "softplus", "sigmoid", "arctan", ...)
from nnsos.models.activations import Activation
from nnsos.models.implicit import (ActivationBank, ActivationSpec, ActivationSpecs, ImplicitNetwork, as_array,
                                   neuron_activations)
from nnsos.models.implicit import SolveError, slope_range  # noqa: F401  (re-exported: public names of this module)


def activation_spec(act: Activation) -> dict:
    """The ``make_activation`` specification ``{"name": ..., **params}`` of ``act``."""
    return {"name": act.name, **act.params()}


@dataclass(frozen=True, eq=False)
class Layer:
    """Affine map ``W z + b`` followed by one activation per neuron; build validated ones with :meth:`build`."""

    W: np.ndarray
    b: np.ndarray
    activations: tuple[Activation, ...]

    @classmethod
    def build(cls, name: str, W: object, b: object = None,
              activation: ActivationSpecs = "identity") -> "Layer":
        """Validated layer; ``activation`` is one specification for the layer or a list with one per neuron."""
        W = as_array(f"{name}.W", W, 2)
        b = np.zeros(W.shape[0]) if b is None else as_array(f"{name}.b", b, 1)
        expect_shape(f"{name}.b", b.shape, (W.shape[0],))
        acts = neuron_activations(name, activation, W.shape[0])
        W.setflags(write=False)
        b.setflags(write=False)
        return cls(W, b, acts)

    def spec(self) -> dict | list[dict]:
        """Activation specification: one mapping when all neurons agree, else one per neuron."""
        specs = [activation_spec(a) for a in self.activations]
        return specs[0] if all(s == specs[0] for s in specs) else specs

    @property
    def is_affine(self) -> bool:
        """All neurons are identities."""
        return all(a.is_identity for a in self.activations)


def with_output_layer(layers: list[Layer]) -> list[Layer]:
    """Append an identity output layer ``W = I`` when the last layer has a nonlinearity (exact)."""
    if layers and not layers[-1].is_affine:
        n = layers[-1].W.shape[0]
        layers = layers + [Layer.build(f"layers[{len(layers)}]", np.eye(n))]
    return layers


def assemble_network(items: Sequence[tuple[str, Any]]) -> "FeedForward":
    """A :class:`FeedForward` from importer items in order: ``("linear", (W, b))`` (``b`` may be ``None``) and
    ``("act", activation)`` (an :class:`Activation`, or ``None`` for the identity, which is skipped).

    An activation applies to the neurons of the preceding linear item; an identity map ``W = I`` is inserted
    between two activations in a row, and an identity output layer is appended after a final activation (both
    exact). The first item that is not skipped must be linear.
    """
    layers: list[Layer] = []
    for kind, payload in items:
        if kind == "linear":
            W, b = payload
            layers.append(Layer.build(f"layers[{len(layers)}]", W, b))
        elif payload is not None:
            if not layers:
                raise InputError("the network must start with a Linear layer before any activation")
            if not layers[-1].is_affine:  # two activations in a row: insert an identity map between them
                layers.append(Layer.build(f"layers[{len(layers)}]", np.eye(layers[-1].W.shape[0])))
            layers[-1] = Layer.build(f"layers[{len(layers) - 1}]", layers[-1].W, layers[-1].b, payload)
    if not layers:
        raise InputError("the network has no Linear layer")
    return FeedForward(with_output_layer(layers))


class FeedForward:
    """Feedforward network of eq:OverallFFNeuralNet; ``layers[-1]`` is the affine output layer.

    Parameters
    ----------
    layers
        Layers with consistent shapes: ``layers[i].W`` has shape ``(n_i, n_{i-1})``.
    """

    def __init__(self, layers: Sequence[Layer]) -> None:
        layers = list(layers)
        if not layers:
            raise InputError("layers: expected at least the output layer, got none")
        for i in range(1, len(layers)):
            expect_shape(f"layers[{i}].W", layers[i].W.shape, (layers[i].W.shape[0], layers[i - 1].W.shape[0]))
        if not layers[-1].is_affine:
            raise InputError(f"layers[{len(layers) - 1}].activation: the output layer is affine; expected "
                             f"identity, got {layers[-1].spec()}")
        self.layers = tuple(layers)
        self._banks = [ActivationBank(layer.activations) for layer in self.layers[:-1]]

    n_inputs = property(lambda self: self.layers[0].W.shape[1], doc="Input dimension ``n``.")
    n_outputs = property(lambda self: self.layers[-1].W.shape[0], doc="Output dimension ``p``.")
    widths = property(lambda self: [layer.W.shape[0] for layer in self.layers[:-1]], doc="Hidden widths.")

    def _batch(self, x: object) -> tuple[np.ndarray, bool]:
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        x2 = np.atleast_2d(x)
        if x2.ndim != 2 or x2.shape[1] != self.n_inputs:
            raise DimensionError(f"x: expected shape (N, {self.n_inputs}) or ({self.n_inputs},), got {x.shape}")
        return x2, single

    def _propagate(self, x: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
        pre, post, z = [], [], x
        for layer, bank in zip(self.layers[:-1], self._banks):
            v = z @ layer.W.T + layer.b
            z = bank.forward(v)
            pre.append(v)
            post.append(z)
        return pre, post, z @ self.layers[-1].W.T + self.layers[-1].b

    def forward(self, x: object) -> np.ndarray:
        """Control ``u = phi(x)`` for ``x`` of shape ``(N, n)`` (or ``(n,)``); shape ``(N, p)`` (or ``(p,)``)."""
        x, single = self._batch(x)
        u = self._propagate(x)[2]
        return u[0] if single else u

    __call__ = forward

    def hidden(self, x: object) -> list[np.ndarray]:
        """Hidden-layer outputs ``lambda_1, ..., lambda_ell`` (eq:HiddenLayerNeuralNet), one ``(N, n_i)`` each."""
        x, single = self._batch(x)
        return [z[0] if single else z for z in self._propagate(x)[1]]

    def pre_activations(self, x: object) -> list[np.ndarray]:
        """Hidden-layer pre-activations ``W_i lambda_{i-1} + b_i``."""
        x, single = self._batch(x)
        return [v[0] if single else v for v in self._propagate(x)[0]]

    def aux_values(self, x: object) -> list[np.ndarray]:
        """Lifting-variable values of each hidden layer's activations (shape ``(N, n_aux_i)``)."""
        x, single = self._batch(x)
        out = [bank.aux_values(v) for bank, v in zip(self._banks, self._propagate(x)[0])]
        return [a[0] if single else a for a in out]

    def jacobian_at(self, x0: object) -> np.ndarray:
        """``d phi / d x`` at ``x0``, shape ``(p, n)``, from the activations' (one-sided) derivatives."""
        x0 = as_array("x0", x0, 1)
        expect_shape("x0", x0.shape, (self.n_inputs,))
        jac, z = np.eye(self.n_inputs), x0[None, :]
        for layer, bank in zip(self.layers[:-1], self._banks):
            v = z @ layer.W.T + layer.b
            jac = bank.derivative(v)[0][:, None] * (layer.W @ jac)
            z = bank.forward(v)
        return self.layers[-1].W @ jac

    def to_implicit(self) -> "ImplicitNetwork":
        """The same map as a stateless :class:`ImplicitNetwork` with strictly block-lower-triangular ``D11``."""
        hidden, out = self.layers[:-1], self.layers[-1]
        sizes = [layer.W.shape[0] for layer in hidden]
        offs = np.cumsum([0] + sizes)
        n_phi = int(offs[-1])
        D11, D12 = np.zeros((n_phi, n_phi)), np.zeros((n_phi, self.n_inputs))
        D21 = np.zeros((self.n_outputs, n_phi))
        for i, layer in enumerate(hidden):
            rows = slice(offs[i], offs[i + 1])
            if i == 0:
                D12[rows] = layer.W
            else:
                D11[rows, offs[i - 1]:offs[i]] = layer.W
        D22 = out.W if not hidden else np.zeros((self.n_outputs, self.n_inputs))
        if hidden:
            D21[:, offs[-2]:offs[-1]] = out.W
        acts = [a for layer in hidden for a in layer.activations]
        b_v = np.concatenate([layer.b for layer in hidden]) if hidden else np.zeros(0)
        return ImplicitNetwork(acts, D11=D11, D12=D12, D21=D21, D22=D22, b_v=b_v, b_u=out.b)

    # ------------------------------------------------------------------ loaders and writers
    @classmethod
    def from_dict(cls, data: dict) -> "FeedForward":
        """From ``{"layers": [{"W": [[...]], "b": [...], "activation": "relu"}, ...]}``.

        ``b`` defaults to zeros, ``activation`` to identity; it is a name, a mapping ``{"name": ..., **params}``
        or a list with one per neuron. The last entry is the output layer (an identity output layer is
        appended if it has a nonlinearity).
        """
        if not isinstance(data, dict) or set(data) != {"layers"} or not isinstance(data["layers"], list):
            raise InputError(f"network: expected a mapping with the single key 'layers' (a list), got {data!r:.80}")
        layers = []
        for i, entry in enumerate(data["layers"]):
            if not isinstance(entry, dict) or "W" not in entry or set(entry) - {"W", "b", "activation"}:
                raise InputError(f"layers[{i}]: expected keys W, b (optional), activation (optional), got "
                                 f"{sorted(entry) if isinstance(entry, dict) else entry!r}")
            act = entry.get("activation", "identity")
            layers.append(Layer.build(f"layers[{i}]", entry["W"], entry.get("b"), act))
        return cls(with_output_layer(layers))

    def to_dict(self) -> dict:
        """Inverse of :meth:`from_dict` (plain lists, JSON-ready)."""
        return {"layers": [{"W": l.W.tolist(), "b": l.b.tolist(), "activation": l.spec()} for l in self.layers]}

    @classmethod
    def from_npz(cls, path: str | Path, activation: ActivationSpec | None = None) -> "FeedForward":
        """From an ``.npz`` archive with arrays ``W0, b0, ..., W{ell}, b{ell}`` (``layers[ell]`` the output).

        The ``b{i}`` are optional (zeros). An optional 0-d string array ``activations`` holds JSON: a list
        with one entry per layer, each a :meth:`from_dict` activation entry. Without it, ``activation`` is used
        for every hidden layer and the output layer is affine. Read with ``allow_pickle=False``.
        """
        try:
            with np.load(Path(path), allow_pickle=False) as f:
                data = {k: f[k] for k in f.files}
            acts = json.loads(str(data["activations"])) if "activations" in data else None
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: cannot read the network archive: {exc}") from None
        n = sum(1 for k in data if k.startswith("W"))
        allowed = {f"W{i}" for i in range(n)} | {f"b{i}" for i in range(n)} | {"activations"}
        if n == 0 or set(data) - allowed:
            raise InputError(f"{path}: expected arrays W0..W{max(n - 1, 0)}, b0.. and 'activations', "
                             f"got {sorted(data)}")
        if acts is not None:
            if not isinstance(acts, list) or len(acts) != n:
                raise DimensionError(f"{path}: activations: expected a list of {n} entries, got {acts!r:.80}")
        elif activation is None:
            raise InputError(f"{path}: no 'activations' array; pass activation=... for the hidden layers")
        else:
            acts = [activation] * (n - 1) + ["identity"]
        return cls(with_output_layer([Layer.build(f"layers[{i}]", data[f"W{i}"], data.get(f"b{i}"), acts[i])
                                 for i in range(n)]))

    def to_npz(self, path: str | Path) -> None:
        """Write the :meth:`from_npz` layout."""
        arrays = {f"{k}{i}": getattr(l, k) for i, l in enumerate(self.layers) for k in ("W", "b")}
        np.savez(Path(path), activations=np.array(json.dumps([l.spec() for l in self.layers])), **arrays)

    @classmethod
    def from_csv_dir(cls, path: str | Path, activation: ActivationSpec) -> "FeedForward":
        """From ``W1.csv, W2.csv, ...`` (rows are output neurons, comma separated) and optional ``b{i}.csv``.

        ``activation`` applies to every hidden layer; the last matrix is the affine output layer (the layout of
        the pendulum benchmark of Yin et al. 2021, which has no biases).
        """
        path = Path(path)
        files: list[Path] = []
        while (path / f"W{len(files) + 1}.csv").is_file():
            files.append(path / f"W{len(files) + 1}.csv")
        if not files:
            raise InputError(f"{path}: expected weight files W1.csv, W2.csv, ..., found none")
        layers = []
        for i, wfile in enumerate(files):
            bfile = path / f"b{i + 1}.csv"
            try:
                W = np.loadtxt(wfile, delimiter=",", ndmin=2)
                b = np.loadtxt(bfile, delimiter=",", ndmin=1) if bfile.is_file() else None
            except ValueError as exc:
                raise InputError(f"{wfile.parent}: malformed weight file for layers[{i}]: {exc}") from None
            layers.append(Layer.build(f"layers[{i}]", W, b, activation if i < len(files) - 1 else "identity"))
        return cls(layers)
