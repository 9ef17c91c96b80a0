"""nnsos: sum-of-squares stability verification of neural-network-based controllers.

The Python API (:mod:`nnsos.api`) is available at the top level and imported on first use, so that
``import nnsos`` stays cheap::

    import nnsos
    loop = nnsos.Loop(nnsos.Plant.from_sympy(...), nnsos.Controller.from_torch(net))
    result = nnsos.verify(loop, "sequential", box=[[-1, 1], [-1, 1]])
    result.plot()
"""
from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING, Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy: one thread per process on shared machines

if TYPE_CHECKING:
    from nnsos.api import Controller, Loop, Plant, Result, load, verify

__all__ = ["Plant", "Controller", "Loop", "Result", "verify", "load"]


def __getattr__(name: str) -> Any:
    """The API's names, imported from :mod:`nnsos.api` when first used."""
    if name in __all__:
        return getattr(importlib.import_module("nnsos.api"), name)
    raise AttributeError(f"module 'nnsos' has no attribute {name!r}")
