"""Train the paper's 2-5-5-1 ReLU network on the MPC data and move the equilibrium to the origin.

Section "MPC Imitation": a ReLU network with two hidden layers of five neurons is fitted (Adam,
Kingma and Ba) to samples of ``u_MPC``; then the output layer is adjusted by the LP
``eq:LocallyLinearStableSystemTubeBasedMPCRemoveOffsetOptimizationProblem``::

    minimise ||W3_new - W3||_inf + ||b3_new - b3||_inf   s.t.   W3_new lambda_0 + b3_new = 0

with ``lambda_0`` the last hidden layer's output at ``x = 0``, so that ``phi(0) = 0``.

PyTorch is imported lazily; without it :func:`train` raises :class:`~nnsos.errors.InputError`.
"""
from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linprog

from nnsos.errors import InputError
from nnsos.examples.mpc.data import MPCData, cache_dir, settings_hash

WEIGHT_NAMES = ("W1", "b1", "W2", "b2", "W3", "b3")


def _torch():
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise InputError("training the MPC imitation network needs PyTorch: pip install torch==2.13.0") from exc
    return torch


@dataclass
class TrainSettings:
    """Training settings (all of them enter the cache key).

    Attributes
    ----------
    epochs
        Passes over the data (the default 2000 follows the prototype; tests use fewer).
    hidden
        Hidden layer widths (the paper: two layers of five ReLU neurons).
    batch_size
        Mini-batch size; ``0`` for full-batch gradient steps.
    lr
        Adam learning rate.
    seed
        Seed of the initialisation and of the mini-batch order (``torch.manual_seed`` in a forked RNG).
    """

    epochs: int = 2000
    hidden: tuple[int, ...] = (5, 5)
    batch_size: int = 2048
    lr: float = 3e-3
    seed: int = 0

    def key(self, data_key: str) -> str:
        """Cache key of these settings trained on the data set ``data_key``."""
        return settings_hash({"kind": "mpc-train", "data": data_key, **asdict(self)})


@dataclass
class TrainedNet:
    """Trained weights (numpy, float64; ``W`` of shape ``(out, in)``) and bookkeeping."""

    weights: dict[str, np.ndarray]
    mse: float
    seconds: float
    loaded: bool
    key: str
    path_pt: Path
    path_npz: Path


def forward(weights: dict[str, np.ndarray], x: np.ndarray, last_hidden: bool = False) -> np.ndarray:
    """The network ``phi(x)`` (``(M,)`` for one output) or, with ``last_hidden``, the last hidden layer."""
    z = np.atleast_2d(np.asarray(x, dtype=float))
    n_layers = sum(1 for k in weights if k.startswith("W"))
    for i in range(1, n_layers):
        z = np.maximum(z @ weights[f"W{i}"].T + weights[f"b{i}"], 0.0)
    if last_hidden:
        return z
    out = z @ weights[f"W{n_layers}"].T + weights[f"b{n_layers}"]
    return out[:, 0] if out.shape[1] == 1 else out


def _model(torch, settings: TrainSettings):
    layers, width = [], 2
    for h in settings.hidden:
        layers += [torch.nn.Linear(width, h), torch.nn.ReLU()]
        width = h
    layers.append(torch.nn.Linear(width, 1))
    return torch.nn.Sequential(*layers).double()


def _state_to_numpy(state: dict) -> dict[str, np.ndarray]:
    linear = sorted({k.split(".")[0] for k in state}, key=int)
    out = {}
    for i, idx in enumerate(linear, start=1):
        out[f"W{i}"] = state[f"{idx}.weight"].detach().cpu().numpy().astype(float)
        out[f"b{i}"] = state[f"{idx}.bias"].detach().cpu().numpy().astype(float)
    return out


def train(data: MPCData, settings: TrainSettings | None = None, cache: str | os.PathLike | None = None) -> TrainedNet:
    """Fit the ReLU network to ``(data.x, data.u)`` with Adam (MSE loss); cached by data and settings.

    Saves ``train-<key>.pt`` (``torch.save`` of the state dict) and ``train-<key>.npz`` (weights
    ``W1, b1, W2, b2, W3, b3``, the MSE and the training time) in the cache directory.
    """
    settings = settings or TrainSettings()
    if settings.epochs < 1:
        raise InputError(f"train.epochs: expected at least 1, got {settings.epochs}")
    key = settings.key(data.key)
    root = cache_dir(cache)
    path_pt, path_npz = root / f"train-{key}.pt", root / f"train-{key}.npz"
    if path_npz.exists():
        with np.load(path_npz) as z:
            weights = {k: z[k] for k in z.files if k[0] in "Wb" and k[1:].isdigit()}
            return TrainedNet(weights, float(z["mse"]), float(z["seconds"]), True, key, path_pt, path_npz)
    torch = _torch()
    t0 = time.perf_counter()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(settings.seed)
        model = _model(torch, settings)
        opt = torch.optim.Adam(model.parameters(), lr=settings.lr)
        x = torch.as_tensor(data.x, dtype=torch.float64)
        y = torch.as_tensor(data.u, dtype=torch.float64)[:, None]
        m = len(x)
        bs = settings.batch_size if 0 < settings.batch_size < m else m
        for _ in range(settings.epochs):
            order = torch.randperm(m) if bs < m else None
            for start in range(0, m, bs):
                idx = order[start:start + bs] if order is not None else slice(None)
                opt.zero_grad()
                loss = torch.mean((model(x[idx]) - y[idx]) ** 2)
                loss.backward()
                opt.step()
        state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    seconds = time.perf_counter() - t0
    weights = _state_to_numpy(state)
    mse = float(np.mean((forward(weights, data.x) - data.u) ** 2))
    torch.save(state, path_pt)
    tmp = path_npz.with_suffix(".tmp.npz")
    arrays: dict[str, Any] = {**weights, "mse": mse, "seconds": seconds, "epochs": settings.epochs}
    np.savez(tmp, **arrays)
    tmp.replace(path_npz)
    return TrainedNet(weights, mse, seconds, False, key, path_pt, path_npz)


def remove_offset(weights: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Adjust the output layer so that ``phi(0) = 0`` (eq:LocallyLinearStableSystemTubeBasedMPCRemoveOffsetOptimizationProblem).

    Solves ``min ||W3_new - W3||_inf + ||b3_new - b3||_inf s.t. W3_new lambda_0 + b3_new = 0`` with HiGHS
    (norms of the entries, auxiliary bounds ``t_W, t_b``); afterwards ``b3_new`` is reset to
    ``-W3_new lambda_0`` in float64 so the equilibrium holds to rounding (the LP's equality tolerance is ~1e-9).

    Returns
    -------
    weights, info
        The adjusted weights (a copy) and ``{"lp_objective", "dW3_inf", "db3_inf", "phi0_before",
        "phi0_after", "seconds"}``.
    """
    t0 = time.perf_counter()
    n_layers = sum(1 for k in weights if k.startswith("W"))
    w_key, b_key = f"W{n_layers}", f"b{n_layers}"
    w3, b3 = weights[w_key], weights[b_key]
    lam0 = forward(weights, np.zeros((1, weights["W1"].shape[1])), last_hidden=True)[0]
    p, nh = w3.shape
    nw = p * nh
    nv = nw + p + 2  # vec(W3_new), b3_new, t_W, t_b
    c = np.zeros(nv)
    c[-2:] = 1.0
    rows, rhs = [], []
    for j in range(nw + p):
        t_col = nv - 2 if j < nw else nv - 1
        ref = w3.ravel()[j] if j < nw else b3[j - nw]
        for sign in (1.0, -1.0):
            r = np.zeros(nv)
            r[j], r[t_col] = sign, -1.0
            rows.append(r)
            rhs.append(sign * ref)
    a_eq = np.zeros((p, nv))
    for i in range(p):
        a_eq[i, i * nh:(i + 1) * nh] = lam0
        a_eq[i, nw + i] = 1.0
    res = linprog(c, A_ub=np.array(rows), b_ub=np.array(rhs), A_eq=a_eq, b_eq=np.zeros(p),
                  bounds=[(None, None)] * (nw + p) + [(0, None)] * 2, method="highs")
    if res.status != 0:
        raise RuntimeError(f"output-layer LP failed: {res.message}")
    w_new = res.x[:nw].reshape(p, nh)
    b_new = -(w_new @ lam0)
    out = {k: v.copy() for k, v in weights.items()}
    out[w_key], out[b_key] = w_new, b_new
    info = {"lp_objective": float(res.fun), "dW3_inf": float(np.abs(w_new - w3).max()),
            "db3_inf": float(np.abs(b_new - b3).max()),
            "phi0_before": float(np.abs(w3 @ lam0 + b3).max()),
            "phi0_after": float(np.abs(forward(out, np.zeros((1, weights["W1"].shape[1])))).max()),
            "seconds": time.perf_counter() - t0}
    return out, info
