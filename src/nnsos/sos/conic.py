"""Coefficient matching: the reduction *SOS program -> conic standard form*.

:func:`assemble` stacks every identity of an :class:`~nnsos.sos.program.SOSProgram` (one row per monomial
coefficient) into :class:`~nnsos.solvers.standard_form.ConicData`, ordering the decision vector as the
standard form's cones (free, non-negative, PSD blocks in ``svec`` storage; a ``1 x 1`` Gram block is a
non-negative scalar, so it goes to the non-negative cone: thousands of scalar multipliers are not thousands of
PSD cones). It returns a :class:`ConicMap`
whose :meth:`~ConicMap.to_program` inverts it. Presolve and the solvers work on the standard form alone
(:mod:`nnsos.solvers.standard_form`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nnsos.solvers.standard_form import ConicData
from nnsos.sos.program import SOSProgram


@dataclass
class ConicMap:
    """Inverse data of :func:`assemble`: ``x_program[perm] = x_conic``."""

    perm: np.ndarray
    ndec: int

    def to_program(self, x_conic: np.ndarray) -> np.ndarray:
        """Map a conic solution back to the program's decision vector."""
        x = np.zeros(self.ndec)
        x[self.perm] = x_conic
        return x


def assemble(program: SOSProgram) -> tuple[ConicData, ConicMap]:
    """Reduce an :class:`SOSProgram` to :class:`ConicData` (one sparse stack, no per-coefficient loop)."""
    a, b, _ = program.equality_rows()
    c, c0 = program.objective_vector()
    groups: dict[str, list[np.ndarray]] = {"free": [], "nonneg": [], "psd": []}
    for var in program.variables:
        kind = "nonneg" if var.kind == "psd" and var.side == 1 else var.kind  # 1x1 Gram blocks are scalars >= 0
        groups[kind].append(np.arange(var.start, var.start + var.length))
    psd_sizes = [block.size for block in program.blocks if block.size > 1]
    perm = np.concatenate([np.concatenate(g) if g else np.zeros(0, int) for g in groups.values()]).astype(np.int64)
    n_free = int(sum(g.size for g in groups["free"]))
    n_nonneg = int(sum(g.size for g in groups["nonneg"]))
    data = ConicData(c[perm], c0, a[:, perm].tocsr(), b, n_free, n_nonneg, psd_sizes)
    return data, ConicMap(perm, program.ndec)
