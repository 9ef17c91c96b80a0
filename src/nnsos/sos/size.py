"""Size guard: estimate an SOS program's size from its planned Gram bases and refuse it above a memory limit.

An SOS program is refused *before* the expensive parts are built (the blocks' affine polynomials, the
identities, assembly, the solver), because the failure it prevents cannot be caught: the kernel's OOM
killer (exit 137) or a Rust allocation abort inside Clarabel (exit 134). :class:`SizeGuard` keeps running
totals as :class:`~nnsos.sos.program.SOSProgram` registers (or reserves) Gram blocks and raises
:class:`~nnsos.errors.ProgramTooLarge` as soon as the estimate passes the limit.

Memory model (:func:`estimate_memory`), for PSD blocks of sides ``s_i`` with ``k_i = s_i (s_i + 1) / 2``
``svec`` scalars each, ``nnz`` non-zeros of the coefficient-matching matrix and ``m`` rows::

    bytes = BASE + HESSIAN * sum_i k_i^2 + NNZ * nnz + ROW * (m + sum_i k_i)

An interior-point method forms a dense ``k x k`` scaling block per PSD cone in its KKT matrix (Clarabel:
upper triangle in CSC, 16 bytes per entry, then an LDL factor with full fill-in of that block and a
permuted copy), which dominates every large program. ``nnz`` counts the copies of the sparse constraint
matrix made by coefficient matching, assembly, facial reduction, presolve and the backend.

Calibration (Clarabel, one thread, term sparsity on; peak RSS of a fresh process minus its RSS after the
imports, ``resource.getrusage(RUSAGE_SELF).ru_maxrss``, against the estimate of :meth:`SOSProgram.check_size`):

=====================================================  ==========  ========  ========
program                                                 ``k``       measured  estimate
=====================================================  ==========  ========  ========
dense SOS polynomial, degree 6 in 5 variables (56x56)   1,596       0.13 GB   0.22 GB
dense SOS polynomial, degree 6 in 6 variables (84x84)   3,570       0.63 GB   0.82 GB
dense SOS polynomial, degree 6 in 7 variables (120x120) 7,260       2.57 GB   3.20 GB
paper's mass-spring-damper, global (``msd``), 14 blocks  <= 21 each  0.01 GB   0.07 GB
saturated example, local (``sat_lqr``), 7 blocks         <= 10 each  0.003 GB  0.06 GB
=====================================================  ==========  ========  ========

The three dense programs use 52-55 bytes per squared ``svec`` scalar; ``HESSIAN = 64`` keeps a 20 % margin.
By this model the cubic two-ReLU loop of ``problems/cubic_relu2.yaml`` (ten 126x126 blocks and one 209x209)
needs about 67 GB.

The limit (:func:`memory_limit`) is ``NNSOS_MAX_MEMORY`` when set (bytes, or a number with a unit ``K``,
``M``, ``G``, ``T``, powers of 1024; ``nnsos verify --max-memory`` sets it, and worker processes of
Algorithm 1 inherit it), else :data:`DEFAULT_FRACTION` of the available memory: the smaller of
``MemAvailable`` (``/proc/meminfo``) and the address-space limit (``RLIMIT_AS``, e.g. ``ulimit -v``) minus
the process's current virtual size. Without an environment variable, each worker process takes that
fraction of what is available when it starts.
"""
from __future__ import annotations

import os
import re
import resource
from dataclasses import dataclass, field
from typing import Sequence

from nnsos.errors import InputError, ProgramTooLarge

ENV_VAR = "NNSOS_MAX_MEMORY"
DEFAULT_FRACTION = 0.5
BASE = 64 * 2 ** 20
HESSIAN = 64
NNZ = 200
ROW = 64
SHRINK_HINT = ("shrink it with a lower lyapunov_degree or multiplier_degree (sequential: lyapunov_degree, "
               "sigma_q, eq_degree), fewer multiplier families or products (products: none; sequential.families, "
               "pairs_keep), the reductions (newton, state_multipliers), or raise the limit with --max-memory "
               f"(environment {ENV_VAR})")
_UNITS = {"": 1, "K": 2 ** 10, "M": 2 ** 20, "G": 2 ** 30, "T": 2 ** 40}


def parse_bytes(text: str | int, where: str = ENV_VAR) -> int:
    """Bytes from ``"4000000000"``, ``"4G"``, ``"512M"``, ``"1.5GiB"`` (units are powers of 1024).

    Raises
    ------
    InputError
        When ``text`` is not a positive size.
    """
    match = re.fullmatch(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*([KMGT]?)(?:i?B)?\s*", str(text), re.IGNORECASE)
    value = float(match.group(1)) * _UNITS[match.group(2).upper()] if match else 0.0
    if not match or value < 1:
        raise InputError(f"{where}: expected a positive size in bytes or with a unit (e.g. 4G, 512M), got {text!r}")
    return int(value)


def format_bytes(n: float) -> str:
    """``1.2 GB`` style (powers of 1024)."""
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if abs(n) < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TB"


def _proc_kb(path: str, key: str) -> int | None:
    try:
        with open(path, encoding="ascii") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def available_memory() -> int | None:
    """The smaller of ``MemAvailable`` and the unused part of ``RLIMIT_AS`` (``None`` if neither is known)."""
    candidates = []
    avail = _proc_kb("/proc/meminfo", "MemAvailable")
    if avail is not None:
        candidates.append(avail)
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        candidates.append(max(0, soft - (_proc_kb("/proc/self/status", "VmSize") or 0)))
    return min(candidates) if candidates else None


def memory_limit() -> tuple[int | None, str]:
    """The limit in bytes (``None``: unlimited) and where it comes from, for messages."""
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        return parse_bytes(env), f"{ENV_VAR}/--max-memory"
    avail = available_memory()
    if avail is None:
        return None, "no limit known"
    return int(DEFAULT_FRACTION * avail), f"{DEFAULT_FRACTION:g} of the available {format_bytes(avail)}"


def estimate_memory(hessian_entries: int, psd_scalars: int, nnz: int, rows: int) -> int:
    """Conservative peak memory (bytes) of assembly plus the interior-point KKT factorisation (see module)."""
    return int(BASE + HESSIAN * hessian_entries + NNZ * nnz + ROW * (rows + psd_scalars))


@dataclass
class SizeGuard:
    """Running size totals of one program, checked against :func:`memory_limit` at every new block.

    ``reserved`` holds planned blocks (name -> side) counted until the block of that name is registered,
    so that an identity's remainder counts before the identity is formed.
    """

    blocks: int = 0
    largest: int = 0
    psd_scalars: int = 0
    hessian_entries: int = 0
    reserved: dict[str, int] = field(default_factory=dict)
    limit: tuple[int | None, str] | None = None

    def _totals(self) -> tuple[int, int, int, int]:
        sides = list(self.reserved.values())
        ks = [s * (s + 1) // 2 for s in sides]
        return (self.blocks + len(sides), max([self.largest] + sides), self.psd_scalars + sum(ks),
                self.hessian_entries + sum(k * k for k in ks))

    def summary(self, nnz: int | None = None, rows: int | None = None) -> dict:
        """Blocks, largest side, PSD scalars and estimated bytes (``nnz`` and ``rows`` default to lower bounds)."""
        blocks, largest, scalars, hess = self._totals()
        nnz = scalars if nnz is None else nnz
        rows = 0 if rows is None else rows
        return {"psd_blocks": blocks, "largest_block": largest, "psd_scalars": scalars, "rows": rows, "nnz": nnz,
                "memory_bytes": estimate_memory(hess, scalars, nnz, rows)}

    def check(self, what: str, nnz: int | None = None, rows: int | None = None) -> None:
        """Raise :class:`ProgramTooLarge` when the estimate exceeds the limit; ``what`` names the step."""
        if self.limit is None:
            self.limit = memory_limit()
        limit, origin = self.limit
        info = self.summary(nnz, rows)
        if limit is None or info["memory_bytes"] <= limit:
            return
        side = info["largest_block"]
        raise ProgramTooLarge(
            f"SOS program too large ({what}): {info['psd_blocks']} PSD blocks, largest {side}x{side}, "
            f"{info['psd_scalars']:,} PSD scalars, estimated memory {format_bytes(info['memory_bytes'])} > limit "
            f"{format_bytes(limit)} ({origin}); {SHRINK_HINT}", {**info, "limit_bytes": limit, "limit": origin})

    def add_block(self, side: int, name: str) -> None:
        """Count a new Gram block of side ``side`` (releasing a reservation of that name) and check."""
        self.add_blocks(side, [name])

    def add_blocks(self, side: int, names: Sequence[str]) -> None:
        """Count one Gram block of side ``side`` per name (releasing their reservations), then check once."""
        for name in names:
            self.reserved.pop(name, None)
        k = side * (side + 1) // 2
        self.blocks += len(names)
        self.largest = max(self.largest, side)
        self.psd_scalars += k * len(names)
        self.hessian_entries += k * k * len(names)
        where = f"block {names[0]!r}" if len(names) == 1 else f"{len(names)} blocks {names[0]!r}..{names[-1]!r}"
        self.check(f"at {where}, {side}x{side}")

    def reserve(self, side: int, name: str) -> None:
        """Count a planned block of at most ``side`` monomials until ``add_block(.., name)`` and check."""
        self.reserved[name] = side
        self.check(f"planning block {name!r}, up to {side}x{side}")
