"""The Python API: build a loop from sympy, python-control, torch, ONNX or numpy, verify it, look at the result.

Example
-------
>>> import sympy as sp, nnsos
>>> x1, x2, u = sp.symbols("x1 x2 u")
>>> plant = nnsos.Plant.from_sympy([x1 + 0.1 * x2, x2 + 0.1 * (sp.sin(x1) + u)], [x1, x2], [u])
>>> ctrl = nnsos.Controller.from_arrays([[[-3.0, -2.0]], [[1.0]]], [[0.0], [0.0]], "tanh")
>>> result = nnsos.verify(nnsos.Loop(plant, ctrl), "iqc", box=[[-2, 2], [-2, 2]])  # doctest: +SKIP
"""
from nnsos.api.loop import Controller, Loop, Plant
from nnsos.api.result import Result, load, verify

__all__ = ["Plant", "Controller", "Loop", "Result", "verify", "load"]
