"""Plants, controllers and closed loops for the Python API, held in problem-file form.

Each object holds the section of a problem document (:mod:`nnsos.io.problem_file`) that it stands for, so a
loop built in Python is validated by the same code as a problem file, can be saved as ``problem.yaml`` and is
rebuilt from its document by ``nnsos check``. sympy expressions are printed once, with every float written
exactly (``repr``), and parsed again by the problem-file loader: the verified loop is the document's.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from nnsos.errors import InputError
from nnsos.models.networks import FeedForward, Layer

__all__ = ["Plant", "Controller", "Loop"]


def _names(symbols: Sequence[Any], what: str) -> list[str]:
    """Variable names of sympy symbols or strings."""
    names = [s if isinstance(s, str) else getattr(s, "name", None) for s in symbols]
    if not names or not all(isinstance(n, str) and n.isidentifier() for n in names):
        raise InputError(f"{what}: expected a non-empty list of sympy symbols or identifiers, got {symbols!r:.80}")
    return [str(n) for n in names]


def exact_text(expr: Any) -> str:
    """A sympy expression as text, with floats printed so that they read back exactly (``repr`` of the double)."""
    import sympy
    from sympy.printing.str import StrPrinter

    class _Exact(StrPrinter):
        def _print_Float(self, e: Any) -> str:
            return repr(float(e))

    if isinstance(expr, str):
        return expr
    return _Exact().doprint(sympy.sympify(expr))


def _pair(value: Any, what: str) -> list[float]:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or arr[0] >= arr[1]:
        raise InputError(f"{what}: expected (lo, hi) with lo < hi, got {value!r:.60}")
    return [float(arr[0]), float(arr[1])]


@dataclass
class Plant:
    """A discrete-time plant ``x+ = f(x, u)``, optionally with the input saturated to ``[lo, hi]``.

    Build one with :meth:`from_sympy` or :meth:`from_statespace`. ``output`` is the matrix ``C`` of ``y = C x``
    when the controller reads a measured output instead of the state (python-control plants).
    """

    states: list[str]
    inputs: list[str]
    section: dict
    output: np.ndarray | None = None

    @classmethod
    def from_sympy(cls, dynamics: Sequence[Any], states: Sequence[Any], inputs: Sequence[Any] = ("u",),
                   input_saturation: tuple[float, float] | None = None, lift_products: bool = False) -> "Plant":
        """A plant from sympy expressions (or strings) of the successor state.

        Parameters
        ----------
        dynamics
            One expression per state: ``x+_i`` in the states and inputs, with ``+ - * /``, integer powers and
            ``sin cos tanh exp sqrt sigmoid`` (lifted exactly, see the README's "Plant functions").
        states, inputs
            sympy symbols (or names) of the states and inputs.
        input_saturation
            ``(lo, hi)``: the plant receives ``clip(u, lo, hi)``.
        lift_products
            Lift a one-variable product of functions whole (problem-file ``plant.lift_products``).
        """
        section: dict = {"type": "explicit", "dynamics": [exact_text(e) for e in dynamics]}
        if lift_products:
            section["lift_products"] = True
        if input_saturation is not None:
            section["input_saturation"] = _pair(input_saturation, "input_saturation")
        return cls(_names(states, "states"), _names(inputs, "inputs"), section)

    @classmethod
    def from_statespace(cls, system: Any, input_saturation: tuple[float, float] | None = None,
                        states: Sequence[str] | None = None, inputs: Sequence[str] | None = None) -> "Plant":
        """A plant from a discrete-time python-control ``StateSpace`` ``x+ = A x + B u, y = C x``.

        The controller reads ``y``: its first layer is composed with ``C`` (exact). ``D`` must be zero (a
        controller reading ``u`` through ``y`` would be an algebraic loop); a continuous-time system is refused
        (discretise it first, e.g. ``control.c2d``).
        """
        dt = getattr(system, "dt", None)
        if not all(hasattr(system, m) for m in "ABCD"):
            raise InputError(f"from_statespace: expected a python-control StateSpace, got {type(system).__name__}")
        if dt is None or dt is False or (not isinstance(dt, bool) and dt == 0):
            raise InputError("from_statespace: the system is continuous-time (dt = 0); discretise it first, "
                             "e.g. control.c2d(sys, ts)")
        a, b, c, d = (np.atleast_2d(np.asarray(getattr(system, m), dtype=float)) for m in "ABCD")
        if np.any(d != 0):
            raise InputError("from_statespace: D must be zero (the controller reads y = C x)")
        names = list(states) if states is not None else [f"x{i + 1}" for i in range(a.shape[0])]
        ins = list(inputs) if inputs is not None else (["u"] if b.shape[1] == 1 else [f"u{j + 1}" for j in range(b.shape[1])])
        if len(names) != a.shape[0] or len(ins) != b.shape[1]:
            raise InputError(f"from_statespace: {a.shape[0]} states and {b.shape[1]} inputs, got names {names} "
                             f"and {ins}")
        terms = [[f"{float(coef)!r}*{v}" for coef, v in zip(np.concatenate([a[i], b[i]]), names + ins) if coef != 0]
                 for i in range(a.shape[0])]
        plant = cls.from_sympy([" + ".join(t) if t else "0" for t in terms], names, ins, input_saturation)
        plant.output = None if c.shape == (a.shape[0],) * 2 and np.array_equal(c, np.eye(a.shape[0])) else c
        return plant


@dataclass
class Controller:
    """A feedforward controller network ``u = W_L phi(... phi(W_1 x + b_1) ...) + b_L``.

    Build one with :meth:`from_torch`, :meth:`from_onnx` or :meth:`from_arrays`.
    """

    network: FeedForward

    @classmethod
    def from_torch(cls, module: Any) -> "Controller":
        """From a torch ``nn.Sequential`` (``Linear``, ``ReLU``, ``LeakyReLU``, ``Hardtanh``, ``Tanh``, ``Sigmoid``,
        ``Softplus``, ``Identity``; see :mod:`nnsos.models.torch_import`)."""
        from nnsos.models.torch_import import from_torch

        return cls(from_torch(module))

    @classmethod
    def from_onnx(cls, path: str | Path) -> "Controller":
        """From an ONNX file (Gemm, MatMul + Add and the activations of :mod:`nnsos.models.onnx_import`)."""
        from nnsos.models.onnx_import import from_onnx

        return cls(from_onnx(Path(path)))

    @classmethod
    def from_arrays(cls, weights: Sequence[Any], biases: Sequence[Any] | None = None,
                    activations: str | dict | Sequence[Any] = "relu") -> "Controller":
        """From weight matrices and biases, one per layer; the last layer is the affine output layer.

        ``activations`` is one activation for all hidden layers, or one per hidden layer (a name such as
        ``"tanh"``, ``"relu"``, ``{"name": "leaky_relu", "slope": 0.1}``, or a list with one per neuron).
        """
        biases = list(biases) if biases is not None else [None] * len(weights)
        if len(biases) != len(weights) or not weights:
            raise InputError(f"from_arrays: expected as many bias vectors as weight matrices, got {len(biases)} "
                             f"and {len(weights)}")
        hidden = len(weights) - 1
        acts = list(activations) if isinstance(activations, (list, tuple)) else [activations] * hidden
        if len(acts) != hidden:
            raise InputError(f"from_arrays: expected {hidden} activations (one per hidden layer), got {len(acts)}")
        layers = [Layer.build(f"layers[{i}]", w, b, acts[i] if i < hidden else "identity")
                  for i, (w, b) in enumerate(zip(weights, biases))]
        return cls(FeedForward(layers))

    def section(self, output: np.ndarray | None = None) -> dict:
        """The problem-file ``controller`` section (inline layers); ``output`` composes the first layer with ``C``."""
        layers = []
        for i, lay in enumerate(self.network.layers):
            w = lay.W @ output if i == 0 and output is not None else lay.W
            layers.append({"W": w.tolist(), "b": lay.b.tolist(),
                           "activation": "identity" if i == len(self.network.layers) - 1 else lay.spec()})
        return {"layers": layers}


@dataclass
class Loop:
    """The closed loop ``x+ = f(x, sat(pi(x)))`` of a plant and a controller.

    Parameters
    ----------
    plant, controller
        The parts; the controller's inputs must match the plant's states (or its outputs ``y = C x``).
    name
        Names the default output folder and the report.
    description
        A line for the report.
    """

    plant: Plant
    controller: Controller
    name: str = "loop"
    description: str = ""
    document: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """The problem document of the loop (without its analysis section)."""
        self.document = {"name": self.name, "description": self.description, "states": list(self.plant.states),
                         "inputs": list(self.plant.inputs), "plant": copy.deepcopy(self.plant.section),
                         "controller": self.controller.section(self.plant.output)}

    def with_analysis(self, analysis: dict) -> dict:
        """The whole problem document with the given ``analysis`` section."""
        return {**copy.deepcopy(self.document), "analysis": analysis}
