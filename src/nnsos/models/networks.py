"""Neural-network controllers: feedforward networks and implicit networks / RENs.

:class:`FeedForward` is the ``ell``-layer network of eq:OverallFFNeuralNet and eq:MatrixMultiplicationNeuralNet,
``phi(x) = f_{ell+1} o phi_ell o f_ell o ... o phi_1 o f_1(x)`` with ``f_i(z) = W_i z + b_i``; its hidden-layer
outputs are the lifting variables of eq:HiddenLayerNeuralNet. All affine maps are ``layers[0..ell]``; the
last, ``layers[ell]``, is the output layer and has identity activations (loaders append ``W = I`` when a
description ends with a nonlinearity).

:class:`ImplicitNetwork` is the REN of eq:RENdescription (with internal state ``x_phi``); without a state it
is the implicit network eq:ImplicitNN. Its forward pass solves ``w = phi(C1 x_phi + D11 w + D12 x + b_v)``,
which is guaranteed to have a unique solution when ``D11`` is acyclic (strictly lower triangular up to a
permutation: solved exactly, level by level) or when ``2I - D11 B - B D11^T`` is positive definite for
``B = diag(beta)``, ``beta_i`` an upper bound on the slope of the monotone activation ``phi_i`` (Revay et al.,
"Lipschitz bounded equilibrium networks"; ``B = I`` gives the paper's condition ``2I - D11 - D11^T > 0``).
The latter case is solved by Peaceman-Rachford splitting, which converges for every such network.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import scipy.linalg as sla

from nnsos.errors import DimensionError, InputError, NNSOSError, WellPosednessError, expect_shape
from nnsos.models import enclosures  # noqa: F401  (registers "tanh", "softplus", "sigmoid", "arctan", ...)
from nnsos.models.activations import (Activation, Identity, LeakyReLU, ReLU, Saturation, SoftplusApprox,
                                      TanhApprox, make_activation)

ActivationSpec = str | dict | Activation


class SolveError(NNSOSError, RuntimeError):
    """The forward solve of an implicit network did not reach its tolerance."""


def as_array(name: str, value: object, ndim: int) -> np.ndarray:
    """``value`` copied into a finite float array with ``ndim`` dimensions; errors name the entry."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected an array of numbers, got {type(value).__name__}") from None
    if a.ndim != ndim:
        raise DimensionError(f"{name}: expected a {ndim}-D array, got shape {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        raise InputError(f"{name}[{', '.join(map(str, bad[0]))}]: expected a finite number, got {a[tuple(bad[0])]}")
    return a


def activation_spec(act: Activation) -> dict:
    """The ``make_activation`` specification ``{"name": ..., **params}`` of ``act``."""
    return {"name": act.name, **act.params()}


def slope_range(act: Activation) -> tuple[float, float] | None:
    """Bounds ``(lo, hi)`` on the slope of ``act``, or ``None`` when unknown."""
    own = getattr(act, "slope_range", None)
    if own is not None:
        return own
    table = {Identity: (1.0, 1.0), ReLU: (0.0, 1.0), Saturation: (0.0, 1.0), SoftplusApprox: (0.0, 1.0)}
    if isinstance(act, LeakyReLU):
        return act.slope, 1.0
    if isinstance(act, TanhApprox):
        return 0.0, act.c_tanh
    return table.get(type(act))


class ActivationBank:
    """Per-neuron activations applied column-wise to batches ``(N, n)``; equal activations share one call."""

    def __init__(self, activations: Sequence[Activation]) -> None:
        self.activations = tuple(activations)
        groups: dict[tuple, list[int]] = {}
        for i, act in enumerate(self.activations):
            groups.setdefault((type(act), json.dumps(act.params(), sort_keys=True, default=str)), []).append(i)
        self._groups = [(self.activations[idx[0]], np.asarray(idx)) for idx in groups.values()]
        self.aux_offsets = np.cumsum([0] + [a.n_aux for a in self.activations])

    def _map(self, method: str, v: np.ndarray) -> np.ndarray:
        out = np.empty_like(v)
        for act, idx in self._groups:
            out[:, idx] = getattr(act, method)(v[:, idx])
        return out

    def forward(self, v: np.ndarray) -> np.ndarray:
        """Outputs ``phi_i(v[:, i])``."""
        return self._map("forward", v)

    def derivative(self, v: np.ndarray) -> np.ndarray:
        """Slopes ``phi_i'(v[:, i])``."""
        return self._map("derivative", v)

    def aux_values(self, v: np.ndarray) -> np.ndarray:
        """Lifting-variable values, shape ``(N, total n_aux)``, neuron by neuron."""
        out = np.empty((v.shape[0], int(self.aux_offsets[-1])))
        for act, idx in self._groups:
            if act.n_aux:
                vals = act.aux_values(v[:, idx]).reshape(v.shape[0], idx.size, act.n_aux)
                for j, i in enumerate(idx):
                    out[:, self.aux_offsets[i]:self.aux_offsets[i + 1]] = vals[:, j]
        return out


@dataclass(frozen=True, eq=False)
class Layer:
    """Affine map ``W z + b`` followed by one activation per neuron; build validated ones with :meth:`build`."""

    W: np.ndarray
    b: np.ndarray
    activations: tuple[Activation, ...]

    @classmethod
    def build(cls, name: str, W: object, b: object = None,
              activation: ActivationSpec | Sequence[ActivationSpec] = "identity") -> "Layer":
        """Validated layer; ``activation`` is one specification for the layer or a list with one per neuron."""
        W = as_array(f"{name}.W", W, 2)
        b = np.zeros(W.shape[0]) if b is None else as_array(f"{name}.b", b, 1)
        expect_shape(f"{name}.b", b.shape, (W.shape[0],))
        if isinstance(activation, (list, tuple)) and len(activation) != W.shape[0]:
            raise DimensionError(f"{name}.activation: expected {W.shape[0]} activations (one per neuron), "
                                 f"got {len(activation)}")
        try:
            acts = (tuple(make_activation(a) for a in activation) if isinstance(activation, (list, tuple))
                    else (make_activation(activation),) * W.shape[0])
        except InputError as exc:
            raise InputError(f"{name}.{exc}") from None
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


def _with_output(layers: list[Layer]) -> list[Layer]:
    """Append an identity output layer ``W = I`` when the last layer has a nonlinearity (exact)."""
    if layers and not layers[-1].is_affine:
        n = layers[-1].W.shape[0]
        layers = layers + [Layer.build(f"layers[{len(layers)}]", np.eye(n))]
    return layers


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
        return cls(_with_output(layers))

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
        return cls(_with_output([Layer.build(f"layers[{i}]", data[f"W{i}"], data.get(f"b{i}"), acts[i])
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
        files = []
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


def _levels(D11: np.ndarray) -> list[np.ndarray] | None:
    """Topological levels of the dependency graph ``i <- j`` (``D11[i, j] != 0``); ``None`` if cyclic."""
    dep = D11 != 0
    done = np.zeros(D11.shape[0], dtype=bool)
    levels = []
    while not done.all():
        ready = ~done & ~(dep & ~done[None, :]).any(axis=1)
        if not ready.any():
            return None
        levels.append(np.flatnonzero(ready))
        done |= ready
    return levels


class ImplicitNetwork:
    """REN of eq:RENdescription: ``x_phi+ = A x_phi + B1 w + B2 x + b_x``, ``v = C1 x_phi + D11 w + D12 x + b_v``,
    ``u = C2 x_phi + D21 w + D22 x + b_u``, ``w_i = phi_i(v_i)`` (eq:RENActivationFunction).

    Parameters
    ----------
    activations
        One specification for all ``n_phi`` neurons, or a list with one per neuron.
    D11, D12, D21
        Required, shapes ``(n_phi, n_phi)``, ``(n_phi, n)``, ``(p, n_phi)``.
    D22, A, B1, B2, C1, C2, b_x, b_v, b_u
        Optional (zeros). The state dimension is ``A.shape[0]`` (0 without ``A``: the implicit network
        eq:ImplicitNN).
    tol, max_iter
        Relative residual tolerance and iteration limit of the Peaceman-Rachford solve.

    Raises
    ------
    WellPosednessError
        When neither sufficient condition of the module docstring holds (see :meth:`well_posed`).
    """

    def __init__(self, activations: ActivationSpec | Sequence[ActivationSpec], *, D11: object, D12: object,
                 D21: object, D22: object = None, A: object = None, B1: object = None, B2: object = None,
                 C1: object = None, C2: object = None, b_x: object = None, b_v: object = None, b_u: object = None,
                 tol: float = 1e-12, max_iter: int = 10_000) -> None:
        D11 = as_array("ImplicitNetwork.D11", D11, 2)
        D12 = as_array("ImplicitNetwork.D12", D12, 2)
        D21 = as_array("ImplicitNetwork.D21", D21, 2)
        nphi, n, p = D11.shape[0], D12.shape[1], D21.shape[0]
        nx = 0 if A is None else as_array("ImplicitNetwork.A", A, 2).shape[0]
        shapes = {"A": (nx, nx), "B1": (nx, nphi), "B2": (nx, n), "C1": (nphi, nx), "D11": (nphi, nphi),
                  "D12": (nphi, n), "C2": (p, nx), "D21": (p, nphi), "D22": (p, n)}
        given = {"A": A, "B1": B1, "B2": B2, "C1": C1, "D11": D11, "D12": D12, "C2": C2, "D21": D21, "D22": D22}
        for key, shape in shapes.items():
            value = np.zeros(shape) if given[key] is None else as_array(f"ImplicitNetwork.{key}", given[key], 2)
            expect_shape(f"ImplicitNetwork.{key}", value.shape, shape)
            value.setflags(write=False)
            setattr(self, key, value)
        for key, size, value in (("b_x", nx, b_x), ("b_v", nphi, b_v), ("b_u", p, b_u)):
            vec = np.zeros(size) if value is None else as_array(f"ImplicitNetwork.{key}", value, 1)
            expect_shape(f"ImplicitNetwork.{key}", vec.shape, (size,))
            vec.setflags(write=False)
            setattr(self, key, vec)
        self.bank = ActivationBank(Layer.build("ImplicitNetwork", np.zeros((nphi, 0)), None, activations).activations)
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.n_states, self.n_neurons, self.n_inputs, self.n_outputs = nx, nphi, n, p
        self._levels = _levels(self.D11)
        if self._levels is not None:
            self._level_banks = [ActivationBank([self.activations[i] for i in idx]) for idx in self._levels]
        self.structure = self.well_posed()

    @property
    def activations(self) -> tuple[Activation, ...]:
        """Per-neuron activations."""
        return self.bank.activations

    @property
    def augmented_state_dim(self) -> int:
        """Dimension of the augmented state ``x~ = [x; x_phi]`` of the closed loop (fig:RENTransformation)."""
        return self.n_inputs + self.n_states

    @property
    def augmented_input_matrix(self) -> np.ndarray:
        """``[D12, C1]``, the map from ``x~ = [x; x_phi]`` into the pre-activations (eq:ImplicitNN)."""
        return np.hstack([self.D12, self.C1])

    def well_posed(self) -> str:
        """Which sufficient condition for a unique solution ``w`` holds.

        Returns
        -------
        str
            ``"explicit"`` (``D11`` acyclic) or ``"monotone"`` (``2I - D11 B - B D11^T > 0`` with ``B`` the
            diagonal of activation slope bounds, or ``B = I`` when all slopes are at most 1).

        Raises
        ------
        WellPosednessError
            With the smallest eigenvalue found, when neither holds.
        """
        if self._levels is not None:
            return "explicit"
        slopes = [slope_range(a) for a in self.activations]
        unknown = [i for i, s in enumerate(slopes) if s is None or s[0] < 0 or s[1] <= 0]
        if unknown:
            raise WellPosednessError(f"implicit network: D11 is cyclic and neurons {unknown} have no known "
                                     "monotone slope bound, so well-posedness cannot be shown")
        beta = np.array([s[1] for s in slopes])
        lam_min = -np.inf
        for scale in [beta] + ([np.ones_like(beta)] if np.all(beta <= 1) else []):
            Wt = self.D11 * scale[None, :]
            lam = float(np.linalg.eigvalsh(2 * np.eye(self.n_neurons) - Wt - Wt.T)[0])
            if lam > 1e-9:
                self._scale, self._lam = scale, lam
                self._lu = sla.lu_factor(2 * np.eye(self.n_neurons) - Wt)
                return "monotone"
            lam_min = max(lam_min, lam)
        raise WellPosednessError("implicit network is not shown to be well posed: D11 is cyclic (not strictly "
                                 "lower triangular up to a permutation) and 2I - D11 B - B D11^T (B = diag of "
                                 f"slope bounds {np.round(beta, 6).tolist()}) has min eigenvalue {lam_min:.6g} <= 0")

    def _batches(self, x_phi: object, x: object) -> tuple[np.ndarray, np.ndarray, bool]:
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        x2 = np.atleast_2d(x)
        if x2.ndim != 2 or x2.shape[1] != self.n_inputs:
            raise DimensionError(f"x: expected shape (N, {self.n_inputs}) or ({self.n_inputs},), got {x.shape}")
        xp = np.zeros((x2.shape[0], self.n_states)) if x_phi is None else np.atleast_2d(np.asarray(x_phi, float))
        expect_shape("x_phi", xp.shape, (x2.shape[0], self.n_states))
        return xp, x2, single

    def _solve(self, xp: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(w, v)`` for batches; ``v = C1 x_phi + D11 w + D12 x + b_v``."""
        c = xp @ self.C1.T + x @ self.D12.T + self.b_v
        w = np.zeros_like(c)
        if self._levels is not None:
            for idx, bank in zip(self._levels, self._level_banks):
                w[:, idx] = bank.forward(c[:, idx] + w @ self.D11[idx].T)
            return w, c + w @ self.D11.T
        # Peaceman-Rachford for w~ = w / beta (step 1): 0 in (I - W~) w~ - c + df(w~) with W~ = D11 B,
        # prox_f = phi / beta (slope in [0, 1]) and resolvent (2I - W~)^-1 (x + c) of the affine part
        scale, u, res = self._scale, c.copy(), np.inf
        for _ in range(self.max_iter):
            z = self.bank.forward(u) / scale
            r = 2 * z - u
            u = 2 * sla.lu_solve(self._lu, (r + c).T).T - r
            w = z * scale
            gap = np.abs(w - self.bank.forward(c + w @ self.D11.T)) / (1 + np.abs(w))
            res = float(np.max(gap, initial=0.0))
            if res <= self.tol:
                return w, c + w @ self.D11.T
        raise SolveError(f"implicit network: Peaceman-Rachford solve did not converge in {self.max_iter} "
                         f"iterations (relative residual {res:.3g} > tol {self.tol:.3g}; monotonicity margin "
                         f"{self._lam:.3g}); raise max_iter or check the scaling of D11")

    def solve(self, x_phi: object, x: object) -> np.ndarray:
        """Neuron outputs ``w`` of eq:RENActivationFunction for state ``x_phi`` (``None``: zeros), input ``x``."""
        xp, x2, single = self._batches(x_phi, x)
        w = self._solve(xp, x2)[0]
        return w[0] if single else w

    def pre_activations(self, x_phi: object, x: object) -> np.ndarray:
        """Pre-activations ``v`` at the solution."""
        xp, x2, single = self._batches(x_phi, x)
        v = self._solve(xp, x2)[1]
        return v[0] if single else v

    def step(self, x_phi: object, x: object) -> tuple[np.ndarray, np.ndarray]:
        """``(x_phi+, u)`` of eq:RENSSdescription."""
        xp, x2, single = self._batches(x_phi, x)
        w = self._solve(xp, x2)[0]
        xp_next = xp @ self.A.T + w @ self.B1.T + x2 @ self.B2.T + self.b_x
        u = xp @ self.C2.T + w @ self.D21.T + x2 @ self.D22.T + self.b_u
        return (xp_next[0], u[0]) if single else (xp_next, u)

    def forward(self, x: object) -> np.ndarray:
        """Output ``u`` of a stateless network (eq:ImplicitNN with ``x~ = x``)."""
        if self.n_states:
            raise InputError(f"ImplicitNetwork.forward: the network has {self.n_states} states; use step(x_phi, x)")
        return self.step(None, x)[1]
