"""Rigorous pre-activation bounds of an explicit network over a box of states (for valid redundant cuts).

:func:`interval_bounds` encloses every neuron's pre-activation ``v_i = C_i x + D_i w + b_i`` for all states in a
box. Plain interval arithmetic over the whole box is loose after the first layer (on the MPC network the
saturation neurons get ``[-13, 15]`` for true ranges of width 3), so the box is split into cells, interval
arithmetic runs on every cell at once (vectorised), and the cells' enclosures are joined: the result converges to
the true range as the cells shrink and is an enclosure for any cell size.

Each neuron's interval is widened by ``pad (1 + |v|)`` before it propagates, which covers the floating-point
rounding of the sums (relative ``1e-16`` per term), so the enclosure is valid in exact arithmetic.

The bounds feed :meth:`~nnsos.models.activations.Activation.cuts` (e.g. the ReLU chord) through
:func:`nnsos.models.semialgebraic.build_loop_sets` (``bounds_box``). Such cuts hold only for states in the box,
so an analysis that uses them must prove its region lies inside the box (Algorithm 1 does, see
:mod:`nnsos.analysis.sequential_sdp`).
"""
from __future__ import annotations

import numpy as np

from nnsos.errors import InputError
from nnsos.models.loop import NeuralLoop


def evaluation_order(d: np.ndarray) -> list[int]:
    """A neuron order in which every neuron comes after the neurons it reads (``D[i, j] != 0``).

    Raises :class:`~nnsos.errors.InputError` if ``D`` has a cycle (an implicit network: its neurons have no
    explicit forward pass to bound).
    """
    n = d.shape[0]
    deps = [set(np.flatnonzero(d[i])) for i in range(n)]
    order: list[int] = []
    done: set[int] = set()
    while len(order) < n:
        ready = [i for i in range(n) if i not in done and deps[i] <= done]
        if not ready:
            raise InputError("neuron bounds (bounds_box) need an explicit network; this loop's neurons depend on "
                             "each other in a cycle (an implicit network)")
        order += ready
        done.update(ready)
    return order


def interval_bounds(loop: NeuralLoop, lo: np.ndarray, hi: np.ndarray, max_cells: int = 40_000,
                    pad: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Enclosures ``[v_lo, v_hi]`` of every neuron's pre-activation for states in the box ``[lo, hi]``.

    Parameters
    ----------
    loop
        The closed loop (explicit network; activations with an
        :meth:`~nnsos.models.activations.Activation.output_range`: monotone ones, or ones that override it).
    lo, hi
        Corners of the state box, ``lo < hi`` elementwise.
    max_cells
        Upper bound on the number of cells (``floor(max_cells^(1/n))`` per axis).
    pad
        Relative widening of each neuron's interval (covers rounding).
    """
    lo, hi = np.asarray(lo, dtype=float).reshape(-1), np.asarray(hi, dtype=float).reshape(-1)
    if lo.shape != (loop.n,) or hi.shape != (loop.n,):
        raise InputError(f"bounds_box: expected two corners of length {loop.n} (the state), got {lo.size} and {hi.size}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
        raise InputError(f"bounds_box: expected finite corners with lo < hi, got lo={lo.tolist()}, hi={hi.tolist()}")
    k = max(1, int(np.floor(max_cells ** (1.0 / loop.n) + 1e-9)))
    edges = [np.linspace(a, b, k + 1) for a, b in zip(lo, hi)]
    cell_lo = np.stack(np.meshgrid(*[e[:-1] for e in edges], indexing="ij"), -1).reshape(-1, loop.n)
    cell_hi = np.stack(np.meshgrid(*[e[1:] for e in edges], indexing="ij"), -1).reshape(-1, loop.n)
    m, n_w = cell_lo.shape[0], loop.n_w
    w_lo, w_hi = np.zeros((m, n_w)), np.zeros((m, n_w))
    v_lo, v_hi = np.zeros((m, n_w)), np.zeros((m, n_w))
    c_pos, c_neg = np.maximum(loop.C, 0.0), np.minimum(loop.C, 0.0)
    d_pos, d_neg = np.maximum(loop.D, 0.0), np.minimum(loop.D, 0.0)
    for i in evaluation_order(loop.D):
        a = loop.b[i] + cell_lo @ c_pos[i] + cell_hi @ c_neg[i] + w_lo @ d_pos[i] + w_hi @ d_neg[i]
        b = loop.b[i] + cell_hi @ c_pos[i] + cell_lo @ c_neg[i] + w_hi @ d_pos[i] + w_lo @ d_neg[i]
        v_lo[:, i] = a - pad * (1.0 + np.abs(a))
        v_hi[:, i] = b + pad * (1.0 + np.abs(b))
        try:
            w_lo[:, i], w_hi[:, i] = loop.activations[i].output_range(v_lo[:, i], v_hi[:, i])
        except InputError as exc:
            raise InputError(f"bounds_box: {exc}") from None
    return v_lo.min(axis=0), v_hi.max(axis=0)
