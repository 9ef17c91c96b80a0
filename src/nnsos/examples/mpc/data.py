"""Training data for the paper's MPC imitation (section "MPC Imitation").

The paper trains on 62,500 samples of the tube MPC ``u_MPC`` of
``eq:LocallyLinearStableSystemTubeBasedMPCOptimizationProblem``. Here they come from a ``grid x grid`` lattice
over a box that covers the MPC feasible set (optionally jittered within each cell, seeded); the QP is solved
at every point (daqp), infeasible points are dropped, and the feasible ones are shuffled with the seed.
Results are cached as ``.npz`` files keyed by a hash of every setting, so a rerun loads them.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from nnsos.errors import InputError
from nnsos.examples.mpc.tube import TubeMPC, tube_mpc

DEFAULT_CACHE = Path("results/.cache/mpc")


def cache_dir(path: str | os.PathLike | None = None) -> Path:
    """The cache directory: ``path``, else ``$NNSOS_MPC_CACHE``, else ``results/.cache/mpc`` (created)."""
    out = Path(path) if path is not None else Path(os.environ.get("NNSOS_MPC_CACHE", DEFAULT_CACHE))
    out.mkdir(parents=True, exist_ok=True)
    return out


def settings_hash(settings: dict) -> str:
    """A short, stable hash of a JSON-serialisable settings dictionary."""
    blob = json.dumps(settings, sort_keys=True, default=lambda o: np.asarray(o).tolist())
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass
class DataSettings:
    """What defines a data set (all of it enters the cache key).

    Attributes
    ----------
    grid
        Points per axis (``grid**2`` samples; the paper uses 62,500 = 250**2).
    box
        ``((x1_lo, x2_lo), (x1_hi, x2_hi))``; it must cover the MPC feasible set (x1 in +-2.62, x2 in +-1.27).
    jitter
        Uniform jitter as a fraction of the grid spacing (0 = the plain lattice).
    seed
        Seed of the jitter and of the shuffle of the feasible samples.
    tube
        Keyword arguments of :func:`~nnsos.examples.mpc.tube.tube_mpc`.
    """

    grid: int = 250
    box: tuple[tuple[float, float], tuple[float, float]] = ((-2.65, -1.3), (2.65, 1.3))
    jitter: float = 0.0
    seed: int = 0
    tube: dict = field(default_factory=dict)

    def key(self) -> str:
        """Cache key of these settings."""
        return settings_hash({"kind": "mpc-data", **asdict(self)})


@dataclass
class MPCData:
    """Feasible samples ``x`` (``(M, 2)``) with ``u = u_MPC(x)`` (``(M,)``) and bookkeeping."""

    x: np.ndarray
    u: np.ndarray
    n_samples: int
    key: str
    seconds: float
    loaded: bool
    path: Path

    @property
    def n_feasible(self) -> int:
        """Number of feasible samples kept."""
        return len(self.u)


def sample_points(settings: DataSettings) -> np.ndarray:
    """The ``grid**2`` sample points (lattice, jittered if asked), reproducible from ``settings.seed``."""
    if settings.grid < 2:
        raise InputError(f"data.grid: expected at least 2 points per axis, got {settings.grid}")
    lo, hi = (np.asarray(v, dtype=float) for v in settings.box)
    if not np.all(hi > lo):
        raise InputError(f"data.box: expected lo < hi, got {settings.box}")
    axes = [np.linspace(lo[i], hi[i], settings.grid) for i in range(2)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    if settings.jitter:
        rng = np.random.default_rng(settings.seed)
        step = (hi - lo) / (settings.grid - 1)
        pts = np.clip(pts + rng.uniform(-0.5, 0.5, pts.shape) * settings.jitter * step, lo, hi)
    return pts


def generate(settings: DataSettings, mpc: TubeMPC | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Solve the MPC QP on every sample point; return the shuffled feasible ``(x, u)`` and the sample count."""
    mpc = mpc if mpc is not None else tube_mpc(**settings.tube)
    pts = sample_points(settings)
    u, ok = mpc.solve(pts)
    order = np.random.default_rng(settings.seed).permutation(int(ok.sum()))
    return pts[ok][order], u[ok][order], len(pts)


def load_or_generate(settings: DataSettings | None = None, cache: str | os.PathLike | None = None,
                     mpc: TubeMPC | None = None) -> MPCData:
    """The data set for ``settings`` from the cache, generated (and cached) when missing.

    Parameters
    ----------
    settings
        Data settings (defaults: 250 x 250 lattice over the default box, seed 0).
    cache
        Cache directory (see :func:`cache_dir`).
    mpc
        A design to reuse; it must match ``settings.tube`` (only used when the cache is missing).
    """
    settings = settings or DataSettings()
    key = settings.key()
    path = cache_dir(cache) / f"data-{key}.npz"
    t0 = time.perf_counter()
    if path.exists():
        with np.load(path) as z:
            x, u, n = z["x"], z["u"], int(z["n_samples"])
        return MPCData(x, u, n, key, time.perf_counter() - t0, True, path)
    x, u, n = generate(settings, mpc)
    seconds = time.perf_counter() - t0
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, x=x, u=u, n_samples=n, seconds=seconds,
             settings=json.dumps(asdict(settings), default=lambda o: np.asarray(o).tolist()))
    tmp.replace(path)
    return MPCData(x, u, n, key, seconds, False, path)
