"""Import PyTorch controllers into :class:`~nnsos.models.networks.FeedForward`.

Supported modules of an ``nn.Sequential`` (nested ones are flattened): ``Linear``, ``ReLU``, ``LeakyReLU``
(slope in ``[0, 1)``), ``Hardtanh`` (and its subclass ``ReLU6``), ``Identity``, ``Tanh``, ``Sigmoid``,
``Softplus`` (``beta = 1``), and the two modules defined here, :class:`TanhApprox` (eq:tanhSAapprox) and
:class:`SoftplusApprox` (eq:softplusSAapprox), which map to the exact semialgebraic activations. ``Tanh``,
``Sigmoid`` and ``Softplus`` map to the true functions of :mod:`nnsos.models.smooth` (enclosures exact at the
equilibrium). torch's ``Softplus`` returns ``x`` above its ``threshold``, which differs from softplus by at most
``log(1 + e^-threshold)`` (``2.1e-9`` for the default 20); the imported activation is the true softplus, and
thresholds below 20 are refused.

torch is imported lazily: ``import nnsos.models.torch_import`` works without it, and the functions raise
:class:`~nnsos.errors.InputError` asking for ``pip install torch==2.13.0``. Weight files are read with
``torch.load(..., weights_only=True)`` only. ONNX files (e.g. from ``torch.onnx.export``) are read by
:mod:`nnsos.models.onnx_import`, which maps the same modules to the same activations.
"""
from __future__ import annotations

import functools
import pickle
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from nnsos.errors import InputError
from nnsos.models.activations import Activation, LeakyReLU, ReLU, Saturation
from nnsos.models.activations import SoftplusApprox as SpA
from nnsos.models.activations import TanhApprox as TaA
from nnsos.models.enclosures import C_SP, C_TANH
from nnsos.models.networks import FeedForward, assemble_network
from nnsos.models.smooth import Sigmoid, Softplus, Tanh

__all__ = ["SoftplusApprox", "TanhApprox", "from_torch", "from_state_dict", "load_state_dict_file"]
SOFTPLUS_THRESHOLD = 20.0
"""Smallest torch Softplus threshold imported as the true softplus."""


def _torch() -> Any:
    try:
        import torch
    except ImportError:
        raise InputError("PyTorch import needs torch: pip install torch==2.13.0") from None
    return torch


@functools.cache
def _modules() -> dict[str, type]:
    """The torch modules :class:`TanhApprox` and :class:`SoftplusApprox`, built on first use."""
    module: Any = _torch().nn.Module

    class TanhApprox(module):
        """``c x / sqrt(1 + (c x)^2)`` (eq:tanhSAapprox)."""

        def __init__(self, c_tanh: float = C_TANH) -> None:
            super().__init__()
            self.c_tanh = float(c_tanh)

        def forward(self, x):
            cx = self.c_tanh * x
            return cx / (1 + cx * cx).sqrt()

        def extra_repr(self) -> str:
            return f"c_tanh={self.c_tanh}"

    class SoftplusApprox(module):
        """``x / 2 + sqrt(c_sp + x^2 / 4)`` (eq:softplusSAapprox)."""

        def __init__(self, c_sp: float = C_SP) -> None:
            super().__init__()
            self.c_sp = float(c_sp)

        def forward(self, x):
            return x / 2 + (self.c_sp + x * x / 4).sqrt()

        def extra_repr(self) -> str:
            return f"c_sp={self.c_sp}"

    return {"TanhApprox": TanhApprox, "SoftplusApprox": SoftplusApprox}


def __getattr__(name: str) -> type:
    if name in ("TanhApprox", "SoftplusApprox"):
        return _modules()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _activation(kind: str, params: Mapping[str, Any], where: str) -> Activation | None:
    """The nnsos activation for a torch-style ``kind`` (``None`` for identity)."""
    p = dict(params)
    act: Activation | None
    if kind == "softplus":
        if p.pop("beta", 1.0) != 1.0:
            raise InputError(f"{where}: Softplus with beta != 1 is not supported; fold beta into the weights")
        t = float(p.pop("threshold", 20.0))
        # torch returns x for x > threshold, log(1 + e^-t) away from softplus (module docstring)
        if not t >= SOFTPLUS_THRESHOLD:
            raise InputError(f"{where}: Softplus threshold {t} is below {SOFTPLUS_THRESHOLD:g}: torch's output "
                             f"would differ from softplus by up to log(1 + e^-{t:g})")
        act = Softplus()
    else:
        makers: dict[str, Callable[..., Activation | None]] = {
            "relu": ReLU, "identity": lambda: None, "tanh": Tanh, "sigmoid": Sigmoid,
            "tanhapprox": TaA, "softplusapprox": SpA,
            "leakyrelu": lambda negative_slope=0.01: LeakyReLU(float(negative_slope)),
            "hardtanh": lambda min_val=-1.0, max_val=1.0: Saturation(float(min_val), float(max_val))}
        if kind not in makers:
            raise InputError(f"{where}: unsupported layer type {kind!r}; supported: linear, "
                             f"{', '.join(sorted(makers))}, softplus")
        try:
            act = makers[kind](**p)
        except TypeError as exc:
            raise InputError(f"{where}: invalid parameters {params}: {exc}") from None
        p = {}
    if p:
        raise InputError(f"{where}: unknown parameters {sorted(p)}")
    return act


def _numpy(t: Any) -> np.ndarray:
    """A tensor (or array-like) as a float64 array."""
    return np.asarray(t.detach().cpu().double().numpy() if hasattr(t, "detach") else t, dtype=float)


def _kind(name: str) -> str:
    return name.lower().replace("_", "")


def from_torch(model: Any) -> FeedForward:
    """Convert an ``nn.Sequential`` (float weights, copied as float64) into a :class:`FeedForward`."""
    torch = _torch()
    nn = torch.nn
    if not isinstance(model, nn.Sequential):
        raise InputError(f"from_torch: expected an nn.Sequential, got {type(model).__name__}")
    own = _modules()
    kinds = [(nn.Linear, "linear"), (nn.ReLU, "relu"), (nn.LeakyReLU, "leakyrelu"), (nn.Hardtanh, "hardtanh"),
             (nn.Identity, "identity"), (nn.Tanh, "tanh"), (nn.Sigmoid, "sigmoid"), (nn.Softplus, "softplus"),
             (own["TanhApprox"], "tanhapprox"), (own["SoftplusApprox"], "softplusapprox")]
    param_names = {"leakyrelu": ("negative_slope",), "hardtanh": ("min_val", "max_val"),
                   "softplus": ("beta", "threshold"), "tanhapprox": ("c_tanh",), "softplusapprox": ("c_sp",)}
    items: list[tuple[str, Any]] = []

    def walk(seq: Any, prefix: str) -> None:
        for name, mod in seq.named_children():
            where = f"module {prefix}{name} ({type(mod).__name__})"
            kind = next((k for cls, k in kinds if isinstance(mod, cls)), None)
            if isinstance(mod, nn.Sequential):
                walk(mod, f"{prefix}{name}.")
            elif kind is None:
                raise InputError(f"{where}: unsupported; supported are Linear, ReLU, LeakyReLU, Hardtanh, "
                                 "Identity, Tanh, Sigmoid, Softplus, TanhApprox, SoftplusApprox")
            elif kind == "linear":
                items.append(("linear", (_numpy(mod.weight), None if mod.bias is None else _numpy(mod.bias))))
            else:
                params = {k: getattr(mod, k) for k in param_names.get(kind, ())}
                items.append(("act", _activation(kind, params, where)))

    walk(model, "")
    return assemble_network(items)


def from_state_dict(state_dict: Mapping[str, Any], architecture: Sequence[str | Mapping] | Any,
                    prefix: str = "") -> FeedForward:
    """Build from a state dict and an architecture description.

    Parameters
    ----------
    state_dict
        Tensors or arrays keyed like an ``nn.Sequential``: ``f"{prefix}{i}.weight"``, ``f"{prefix}{i}.bias"``.
    architecture
        An ``nn.Sequential`` to load the state into, or a list whose entry ``i`` describes module ``i``: a name
        (``"linear"``, ``"relu"``, ``"leaky_relu"``, ``"hardtanh"``, ``"identity"``, ``"tanh"``, ``"sigmoid"``,
        ``"softplus"``, ``"tanh_approx"``, ``"softplus_approx"``; torch class names also work) or a mapping
        ``{"type": name, **torch-style params}`` (e.g. ``{"type": "leaky_relu", "negative_slope": 0.1}``).
    prefix
        Prefix of the keys (e.g. ``"net."``).
    """
    if not isinstance(architecture, (list, tuple)):
        torch = _torch()
        if not isinstance(architecture, torch.nn.Module):
            raise InputError(f"architecture: expected a list of layer descriptions or an nn.Module, got "
                             f"{type(architecture).__name__}")
        architecture.load_state_dict({k[len(prefix):]: v for k, v in state_dict.items() if k.startswith(prefix)})
        return from_torch(architecture)
    used: set[str] = set()
    items: list[tuple[str, Any]] = []
    for i, entry in enumerate(architecture):
        spec = {"type": entry} if isinstance(entry, str) else dict(entry)
        if "type" not in spec:
            raise InputError(f"architecture[{i}]: expected a name or a mapping with 'type', got {entry!r}")
        kind = _kind(str(spec.pop("type")))
        if kind != "linear":
            items.append(("act", _activation(kind, spec, f"architecture[{i}]")))
            continue
        wkey, bkey = f"{prefix}{i}.weight", f"{prefix}{i}.bias"
        if wkey not in state_dict:
            raise InputError(f"architecture[{i}] is linear but the state dict has no {wkey!r}")
        used |= {wkey, bkey}
        items.append(("linear", (_numpy(state_dict[wkey]), _numpy(state_dict[bkey]) if bkey in state_dict else None)))
    extra = sorted(k for k in state_dict if k.startswith(prefix) and k not in used)
    if extra:
        raise InputError(f"state dict entries not used by the architecture: {extra}")
    return assemble_network(items)


def load_state_dict_file(path: str | Path, architecture: Sequence[str | Mapping] | Any,
                         prefix: str = "") -> FeedForward:
    """Load a state dict saved with ``torch.save`` (read with ``weights_only=True``) and build the network."""
    torch = _torch()
    try:
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise InputError(f"{path}: refused to load, it is not a plain weights file (weights_only=True): "
                         f"{str(exc).splitlines()[0]}") from None
    if not isinstance(state, Mapping):
        raise InputError(f"{path}: expected a state dict (a mapping of tensors), got {type(state).__name__}")
    return from_state_dict(state, architecture, prefix)
