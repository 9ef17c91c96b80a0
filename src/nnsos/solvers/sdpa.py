"""Export of the conic standard form in SDPA sparse format, for debugging with other SDP tools."""
from __future__ import annotations

import numpy as np

from nnsos.solvers.standard_form import ConicData, svec_indices


def _sdpa_positions(data: ConicData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For every variable: SDPA block number, 1-based row and column in the block, and entry scaling."""
    blk, row, col, scale = [], [], [], []
    number = 1
    for count in (data.n_free, data.n_nonneg):
        if count:
            blk.append(np.full(count, number))
            row.append(np.arange(1, count + 1))
            col.append(np.arange(1, count + 1))
            scale.append(np.ones(count))
            number += 1
    for s in data.psd_sizes:
        r, c = svec_indices(s)
        blk.append(np.full(r.size, number))
        row.append(r + 1)
        col.append(c + 1)
        scale.append(np.where(r == c, 1.0, 1.0 / np.sqrt(2.0)))
        number += 1
    cat = lambda parts, dt: np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)  # noqa: E731
    return cat(blk, int), cat(row, int), cat(col, int), cat(scale, float)


def write_sdpa(data: ConicData, path: str) -> None:
    """Export in SDPA sparse format, for debugging with other SDP tools.

    Our ``min c@x s.t. A@x = b, x in K`` is SDPA's *dual* problem ``max F_0 . Y s.t. F_i . Y = c_i,
    Y >= 0`` with ``Y`` the block-diagonal matrix of ``x``, SDPA's ``c`` our ``b``, ``F_i`` row ``i`` of
    ``A`` arranged in the block structure of ``K`` (off-diagonal svec entries scaled by ``1/sqrt(2)``), and
    ``F_0 = -C``. A free variable is split as the difference of two diagonal LP entries.
    """
    blocks = []
    if data.n_free:
        blocks.append(-2 * data.n_free)
    if data.n_nonneg:
        blocks.append(-data.n_nonneg)
    blocks.extend(data.psd_sizes)
    blk, row, col, scale = _sdpa_positions(data)
    lines = [f"* nnsos export: {data.m} rows, {data.n} variables, objective constant {data.c0:.17g}", str(data.m),
             str(len(blocks)), " ".join(str(s) for s in blocks), " ".join(f"{v:.17g}" for v in data.b)]
    a = data.A.tocoo()
    free = np.arange(data.n) < data.n_free
    entries = [(np.zeros(np.count_nonzero(data.c), dtype=int), np.flatnonzero(data.c), -data.c[data.c != 0])]
    entries.append((a.row + 1, a.col, a.data))
    for mat_idx, cols, vals in entries:
        for k, j, val in zip(mat_idx, cols, vals):
            lines.append(f"{k} {blk[j]} {row[j]} {col[j]} {val * scale[j]:.17g}")
            if free[j]:
                lines.append(f"{k} {blk[j]} {row[j] + data.n_free} {col[j] + data.n_free} {-val:.17g}")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
