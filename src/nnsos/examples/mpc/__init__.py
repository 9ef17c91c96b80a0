"""The paper's MPC imitation example (section "MPC Imitation"), end to end.

Stages, each cached under ``results/.cache/mpc/`` (or ``cache_dir``) and run only when its cache is missing:

1. the tube MPC of ``eq:LocallyLinearStableSystemTubeBasedMPCOptimizationProblem``
   (:mod:`~nnsos.examples.mpc.tube`; the design itself takes ~0.1 s and is always recomputed, its
   feasible-set polygon is cached);
2. 62,500 grid samples of ``u_MPC``, infeasible ones dropped (:mod:`~nnsos.examples.mpc.data`);
3. a 2-5-5-1 ReLU network trained with Adam (:mod:`~nnsos.examples.mpc.train`);
4. the output-layer LP ``eq:LocallyLinearStableSystemTubeBasedMPCRemoveOffsetOptimizationProblem``.

:func:`mpc_loop` closes the loop ``x+ = A x + B sat(phi(x))`` (``eq:LocallyStableLinearSystemOpenLoopDefinition``,
saturation as the paper's pair of ReLU neurons); :func:`nnsos.check.simulation.empirical_roa` estimates its region of
attraction by simulation.
"""
from __future__ import annotations

import json
import os
import time

import numpy as np

from nnsos.examples.mpc.data import DataSettings, cache_dir as _cache_dir, load_or_generate, settings_hash
from nnsos.examples.mpc.train import TrainSettings, forward, remove_offset, train
from nnsos.examples.mpc.tube import A_PLANT, B_PLANT, TubeMPC, tube_mpc
from nnsos.models.builders import feedforward_loop
from nnsos.models.networks import FeedForward, Layer
from nnsos.models.loop import NeuralLoop
from nnsos.poly.polynomial import Polynomial

__all__ = ["build_mpc_network", "mpc_loop", "feasible_set_cached", "tube_mpc", "TubeMPC",
           "DataSettings", "TrainSettings", "forward"]


def feasible_set_cached(mpc: TubeMPC, tube_kwargs: dict, cache: str | os.PathLike | None = None,
                        n_dirs: int = 360) -> tuple[np.ndarray, float, np.ndarray, bool]:
    """The MPC feasible set (ray-shooting polygon, shoelace area, ``[max|x1|, max|x2|]``), cached.

    Returns ``(polygon, area, extent, loaded)``.
    """
    key = settings_hash({"kind": "mpc-feasible-set", "tube": tube_kwargs, "n_dirs": n_dirs})
    path = _cache_dir(cache) / f"feasible-{key}.npz"
    if path.exists():
        with np.load(path) as z:
            return z["polygon"], float(z["area"]), z["extent"], True
    polygon, area = mpc.feasible_set(n_dirs)
    extent = mpc.feasible_extent()
    np.savez(path, polygon=polygon, area=area, extent=extent)
    return polygon, area, extent, False


def build_mpc_network(cache_dir: str | os.PathLike | None = None, epochs: int = 2000, samples_grid: int = 250,
                      seed: int = 0, **train_kwargs) -> dict:
    """Run (or load) every stage of the MPC imitation and return the adjusted network.

    Parameters
    ----------
    cache_dir
        Cache directory (default ``$NNSOS_MPC_CACHE`` or ``results/.cache/mpc``).
    epochs
        Adam epochs (the prototype: 2000).
    samples_grid
        Points per axis of the sample lattice (250 gives the paper's 62,500 samples).
    seed
        Seed of the data shuffle and of the training.
    **train_kwargs
        Further :class:`~nnsos.examples.mpc.train.TrainSettings` fields (``batch_size``, ``lr``, ``hidden``).

    Returns
    -------
    dict
        ``W1, b1, W2, b2, W3, b3`` (numpy, float64, ``W`` of shape ``(out, in)``; ``W3, b3`` after the LP,
        so ``phi(0) = 0``) and ``meta``: ``timings`` (seconds per stage), ``loaded`` (which stages came from the
        cache), ``K``, ``v_max``, ``n_Xf``, ``E_generators``, ``feasible_polygon``, ``feasible_area``,
        ``feasible_extent``, ``n_samples``, ``n_feasible``, ``mse`` (trained), ``mse_adjusted`` (after the LP),
        ``lp`` (see :func:`~nnsos.examples.mpc.train.remove_offset`), ``weights_trained``, ``A_lin_eigenvalues``
        and the cache ``keys``.
    """
    timings: dict[str, float] = {}
    loaded: dict[str, bool] = {}
    tube_kwargs: dict = {}
    t0 = time.perf_counter()
    mpc = tube_mpc(**tube_kwargs)
    timings["tube_design"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    polygon, area, extent, loaded["feasible_set"] = feasible_set_cached(mpc, tube_kwargs, cache_dir)
    timings["feasible_set"] = time.perf_counter() - t0
    dset = DataSettings(grid=samples_grid, seed=seed, tube=tube_kwargs)
    data = load_or_generate(dset, cache_dir, mpc)
    timings["data"], loaded["data"] = data.seconds, data.loaded
    t0 = time.perf_counter()
    net = train(data, TrainSettings(epochs=epochs, seed=seed, **train_kwargs), cache_dir)
    timings["train"] = net.seconds if not net.loaded else time.perf_counter() - t0
    loaded["train"] = net.loaded
    weights, lp = remove_offset(net.weights)
    timings["lp"] = lp["seconds"]
    mse_adj = float(np.mean((forward(weights, data.x) - data.u) ** 2))
    eig = np.sort(np.linalg.eigvals(mpc_loop(weights).linearization()))[::-1]
    meta = {"timings": timings, "loaded": loaded, "K": mpc.K[0].copy(), "v_max": mpc.v_max,
            "n_Xf": len(mpc.Xf_h), "E_generators": mpc.E_generators.shape[1], "feasible_polygon": polygon,
            "feasible_area": area, "feasible_extent": extent, "n_samples": data.n_samples,
            "n_feasible": data.n_feasible, "mse": net.mse, "mse_adjusted": mse_adj, "lp": lp,
            "weights_trained": net.weights, "A_lin_eigenvalues": eig,
            "keys": {"data": data.key, "train": net.key}}
    return {**weights, "meta": meta}


def mpc_loop(weights: dict[str, np.ndarray], name: str = "mpc") -> NeuralLoop:
    """The closed loop ``x+ = A x + B sat(phi(x))`` in neuron form (paper's two ReLU saturation neurons).

    ``weights`` holds ``W1, b1, ..., Wk, bk`` (``W`` of shape ``(out, in)``, ReLU hidden layers, affine last
    layer), e.g. the output of :func:`build_mpc_network`.
    """
    n_layers = sum(1 for k in weights if k.startswith("W") and k[1:].isdigit())
    layers = [Layer.build(f"W{i}", np.atleast_2d(np.asarray(weights[f"W{i}"], dtype=float)),
                          np.atleast_1d(np.asarray(weights[f"b{i}"], dtype=float)),
                          "relu" if i < n_layers else "identity") for i in range(1, n_layers + 1)]
    ctrl = FeedForward(layers)
    x1, x2, u = Polynomial.variables(3)
    plant = [x1 * float(A_PLANT[0, 0]) + x2 * float(A_PLANT[0, 1]),
             x2 * float(A_PLANT[1, 1]) + u * float(B_PLANT[1, 0])]
    return feedforward_loop(plant, ctrl, ["x1", "x2"], saturation=(-1.0, 1.0), saturation_form="relu_pair",
                            name=name)


def _summary(result: dict) -> str:  # pragma: no cover - convenience for the command line
    meta = result["meta"]
    keep = {k: v for k, v in meta.items() if k not in ("feasible_polygon", "weights_trained")}
    return json.dumps(keep, indent=1, default=lambda o: np.asarray(o).tolist())
