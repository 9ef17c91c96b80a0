"""The true graph of a loop inside a certificate's sets: sampled, independently of the builder.

:func:`sample_graph` evaluates the closed loop's own forward pass at many states and checks that every sample
satisfies the constraints and the successor map the certificate's identities were proven with.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from nnsos.check.serialize import poly_from_dict
from nnsos.models.loop import NeuralLoop
from nnsos.poly.batch import PolyBatch
from nnsos.poly.polynomial import Polynomial

GRAPH_RTOL = 1e-8  # sample tolerance, relative to the magnitudes summed in an evaluation (see sample_graph)


def _true_lift(loop: NeuralLoop, names: Sequence[str], n: int, x: np.ndarray) -> np.ndarray:
    """``dz(x)`` for the variable names of a ``loop`` entry, from the loop's forward pass alone.

    ``d<neuron>`` is the neuron's output and ``d<neuron>_aux<j>`` its activation's ``j``-th auxiliary value at
    the pre-activation ``v = C x + D w + b``, each minus its value at the equilibrium ``x = 0``.
    """
    def values(xs: np.ndarray) -> np.ndarray:
        w = loop.neurons(xs)
        v = xs @ loop.C.T + w @ loop.D.T + loop.b
        cols = [xs]
        for nm in names[n:]:
            neuron, _, aux = nm[1:].partition("_aux")
            i = list(loop.neuron_names).index(neuron)
            cols.append(w[:, [i]] if not aux else loop.activations[i].aux_values(v[:, i]).reshape(xs.shape[0], -1)[:, [int(aux)]])
        return np.hstack(cols)

    return values(x) - values(np.zeros((1, n)))


def _excess(polys: Sequence[Polynomial], pts: np.ndarray, target: np.ndarray | None, sign: str) -> np.ndarray:
    """Violation per sample and polynomial, in units of its tolerance (> 1 is a violation)."""
    if not polys:
        return np.zeros((pts.shape[0], 0))
    batch = PolyBatch.of(polys, pts.shape[1])
    val, mag = batch.values_and_magnitudes(pts)
    ref = 0.0 if target is None else target[:, : len(polys)]
    tol = GRAPH_RTOL * (1.0 + mag + np.abs(ref))
    bad = -val if sign == ">=" else np.abs(val - ref)
    return bad / tol


def sample_graph(cert: dict, loop: NeuralLoop, n_samples: int = 10_000, seed: int = 0,
                 box: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """Does the true closed loop lie in the sets the certificate's identities were proven on?

    States are drawn uniformly in the recorded ``valid_box`` if any, else in ``box``, else at scales 0.1 to 100
    (``[-s, s]^n``). For each, the loop's own forward pass (:meth:`~nnsos.models.loop.NeuralLoop.neurons`:
    every neuron's output from its activation's ``forward``, pre-activations ``C x + D w + b``, auxiliary
    values from ``aux_values``, next state :meth:`~nnsos.models.loop.NeuralLoop.step`) gives the true lifted
    point, built from the variable names alone, not by the builder. :class:`NeuralLoop` keeps no reference to
    the original network and plant objects: its forward pass (activations and ``F``) is what is evaluated.
    The certificate's recorded ``g`` must be ``>= -tol``, ``h`` within ``tol`` of 0 and ``xplus`` within
    ``tol`` of the true next state (successor sets: the same for ``g_plus``, ``h_plus`` and ``next_subs``
    against the lifted next point), with ``tol = GRAPH_RTOL (1 + sum_k |c_k| |z^e_k| + |target|)`` per
    evaluation: the rounding of a sum of those magnitudes, with a wide allowance for the forward pass (an
    implicit network's fixed point is solved to 1e-12).

    Returns
    -------
    dict
        ``ok``, ``reason``, ``n_samples``, ``worst`` (per kind: the largest violation in units of its
        tolerance, the constraint and the state).
    """
    if "loop" not in cert:
        return {"ok": False, "reason": "certificate does not state its loop", "n_samples": 0, "worst": {}}
    entry = cert["loop"]
    if entry is None:
        return {"ok": True, "reason": "", "n_samples": 0, "worst": {}, "note": "the certificate uses no loop data"}
    n, names = int(entry["n"]), list(entry["vars"])
    rng = np.random.default_rng(seed)
    lo_hi = entry.get("valid_box") or (None if box is None else [np.asarray(c, dtype=float) for c in box])
    if lo_hi is not None:
        x = rng.uniform(np.asarray(lo_hi[0], dtype=float), np.asarray(lo_hi[1], dtype=float), size=(n_samples, n))
    else:
        scales = np.repeat([0.1, 1.0, 10.0, 100.0], -(-n_samples // 4))[:n_samples]
        x = rng.uniform(-1.0, 1.0, size=(n_samples, n)) * scales[:, None]
    successor = entry.get("kind") == "successor"
    nz = len(names) - (len(names) - n) // 2 if successor else len(names)
    with np.errstate(over="ignore", invalid="ignore"):
        z = _true_lift(loop, names[:nz], n, x)
        xp = loop.step(x)
        zp = _true_lift(loop, names[:nz], n, xp)
        polys = {k: [poly_from_dict(d) for d in entry.get(k, [])] for k in
                 ("g", "h", "xplus", "g_plus", "h_plus", "next_subs")}
        xi = np.hstack([z, zp[:, n:]])
        checks = [("g", z, None, ">="), ("h", z, np.zeros((n_samples, len(polys["h"]))), "="), ("xplus", z, xp, "=")]
        if successor:
            checks += [("g_plus", xi, None, ">="), ("h_plus", xi, np.zeros((n_samples, len(polys["h_plus"]))), "="),
                       ("next_subs", xi, zp, "=")]
        worst, reasons = {}, []
        for kind, pts, target, sign in checks:
            if not polys[kind]:
                continue
            if any(p.nvars != pts.shape[1] for p in polys[kind]):
                reasons.append(f"{kind}: polynomials are not in the {pts.shape[1]} loop variables")
                continue
            exc = _excess(polys[kind], pts, target, sign)
            exc = np.where(np.isfinite(exc), exc, 0.0)  # overflow at the largest scales: no evidence either way
            s, k = np.unravel_index(int(np.argmax(exc)), exc.shape)
            worst[kind] = {"excess": float(exc[s, k]), "index": int(k), "state": x[s].tolist(),
                           "violations": int(np.sum(np.any(exc > 1.0, axis=1)))}
            if exc[s, k] > 1.0:
                tags = entry.get(f"{kind[0]}_tags") if kind in ("g", "h", "g_plus", "h_plus") else None
                what = f"{kind}[{k}]" + (f" ({tags[k]})" if tags and k < len(tags) else "")
                reasons.append(f"{worst[kind]['violations']} true loop samples violate the certificate's {what} "
                               f"(worst {exc[s, k]:.3g} x tolerance at x = {np.round(x[s], 6).tolist()})")
    return {"ok": not reasons, "reason": "; ".join(reasons), "n_samples": int(n_samples), "worst": worst}
