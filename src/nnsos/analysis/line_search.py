"""Bisection line search for Algorithm 1, optionally evaluating several SDPs at once on local cores.

The parallel search is *speculative bisection*: when the sequential bisection needs the point ``p``, the
pool also evaluates the points it would visit next if ``p`` and its successors were infeasible (the common
case late in Algorithm 1). Decisions still use the true answers in the sequential order, so the result is
exactly the one of the sequential search; only the wall time changes.
"""
from __future__ import annotations

import os
import pickle
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Generic, TypeVar

T = TypeVar("T")

_LOADED: dict[str, Callable] = {}
"""The shared function a worker process loaded last (one: the previous one is freed before the next is read)."""


class Shared(Generic[T]):
    """A function of many pool calls (a line search's oracle with its problem data) that reaches each worker
    process once instead of with every call.

    In the process that made it (:meth:`Evaluator.share`) it holds the function; pickled, it is the path of the
    file that process wrote once, and a worker reads that file at its first call and keeps it for the next."""

    def __init__(self, fn: Callable[[float], T], path: str) -> None:
        self._fn: Callable[[float], T] | None = fn
        self.path = path

    def __getstate__(self) -> dict:
        return {"path": self.path}

    def __setstate__(self, state: dict) -> None:
        self._fn, self.path = None, state["path"]

    def __call__(self, point: float) -> T:
        if self._fn is None:
            if self.path not in _LOADED:
                _LOADED.clear()
                with open(self.path, "rb") as f:
                    _LOADED[self.path] = pickle.load(f)
            self._fn = _LOADED[self.path]
        return self._fn(point)


class Evaluator(Generic[T]):
    """Maps a picklable function over points, in a process pool when ``workers > 1``."""

    def __init__(self, workers: int = 1) -> None:
        self.workers = max(1, int(workers))
        self._pool: ProcessPoolExecutor | None = None
        self._dir: str | None = None

    def __enter__(self) -> "Evaluator[T]":
        if self.workers > 1:
            self._pool = ProcessPoolExecutor(max_workers=self.workers)
            self._dir = tempfile.mkdtemp(prefix="nnsos-shared-")
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)

    def share(self, fn: Callable[[float], T]) -> Callable[[float], T]:
        """``fn`` for many :meth:`map` calls: with a pool, a :class:`Shared` pickled once to a file (streamed, so
        the process never holds the pickle in memory) that each worker reads once; without a pool, or where the
        file cannot be written, ``fn`` itself (then each call carries it, as any function :meth:`map` gets)."""
        if self._dir is None:
            return fn
        fd, path = tempfile.mkstemp(suffix=".pickle", dir=self._dir)
        try:
            with os.fdopen(fd, "wb") as f:
                pickle.dump(fn, f, protocol=pickle.HIGHEST_PROTOCOL)
        except OSError:  # a full or read-only temporary directory: the slower way, not a failure
            os.unlink(path)
            return fn
        return Shared(fn, path)

    @staticmethod
    def release(fn: Callable[[float], T]) -> None:
        """Delete the file of a shared function no call will need again (nothing for a plain function)."""
        if isinstance(fn, Shared) and fn.path is not None and os.path.exists(fn.path):
            os.unlink(fn.path)

    def map(self, fn: Callable[[float], T], points: list[float]) -> list[T]:
        """``[fn(p) for p in points]``, in parallel where possible."""
        if self._pool is None or len(points) == 1:
            return [fn(p) for p in points]
        return list(self._pool.map(fn, points))


def bisection(evaluate: Callable[[list[float]], list[T | None]], lo: float, width: float, rel_tol: float,
              best: T | None, workers: int = 1, report: Callable[[float, bool], None] = lambda a, ok: None,
              stop: Callable[[], bool] = lambda: False, known: dict[float, T | None] | None = None,
              resolution: float | None = None) -> T | None:
    """Feasible point of ``[lo, lo + width]`` by bisection, ``lo`` known feasible (its result ``best``): the
    largest to ``rel_tol``, or to a ``resolution`` of the gain.

    Tries ``lo + width`` first, then halves the interval until its width is below ``rel_tol * lo`` or, with a
    ``resolution``, below ``resolution`` times the gain found over the starting point (``resolution = 1`` stops
    at the first feasible point of ``lo + width / 2^k``: a backtracking search). Where nothing above the start is
    feasible the search always resolves to ``rel_tol``. ``evaluate`` answers a list of points (``None`` = infeasible);
    ``workers`` points are asked at a time. ``stop`` (a time budget) ends the search early with the
    best point found so far. ``known`` holds answers evaluated beforehand (e.g. beside another SDP); they are
    reported and not asked again.

    Guarantee: the result is ``best`` or a point the oracle answered feasible, and with ``workers > 1`` the
    same point as with one (speculative points only anticipate the sequential order).
    """
    known = dict(known or {})
    for p, res in known.items():
        report(p, res is not None)
    start = lo

    def wide(left: float, right: float) -> bool:
        gain = resolution * (left - start) if resolution is not None else 0.0
        return (right - left) > max(rel_tol * max(left, 1e-12), gain)

    def chain(point: float, left: float) -> list[float]:
        pts, p = [point], point
        while len(pts) < workers and wide(left, p):
            p = 0.5 * (left + p)
            pts.append(p)
        return pts

    def ask(point: float, left: float) -> T | None:
        if point not in known:
            todo = [p for p in chain(point, left) if p not in known]
            for p, res in zip(todo, evaluate(todo)):
                known[p] = res
                report(p, res is not None)
        return known[point]

    if stop():
        return best
    hi = lo + width
    step = ask(hi, lo)
    if step is not None:
        return step
    while wide(lo, hi) and not stop():
        mid = 0.5 * (lo + hi)
        step = ask(mid, lo)
        if step is not None:
            lo, best = mid, step
        else:
            hi = mid
    return best
