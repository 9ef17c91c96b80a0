"""The one registry of problem sources: how a result's ``source`` entry is turned back into its problem.

A run records in ``result.json`` where its loop came from: ``{"example": name}`` (a built-in example,
:mod:`nnsos.examples`), ``{"file": path}`` (a problem file, :mod:`nnsos.io.problem_file`) or
``{"document": {...}}`` (the whole problem document of a loop built with the Python API, :mod:`nnsos.api`). :func:`rebuild`
is the only place that maps such an entry to a :class:`~nnsos.problem.Problem`; ``nnsos check`` receives it
as a parameter, so :mod:`nnsos.check` itself imports neither the examples nor the loaders.
"""
from __future__ import annotations

from nnsos.errors import InputError
from nnsos.problem import Problem


def rebuild(source: object) -> Problem:
    """The problem a result was computed for.

    Parameters
    ----------
    source
        ``{"example": name}``, ``{"file": path}`` or ``{"document": problem}``, as written by the run.

    Returns
    -------
    Problem
        Built from scratch (the example's code, or the file or document validated again).

    Raises
    ------
    InputError
        ``source`` is neither form, names an unknown example, or the file cannot be loaded.
    """
    if isinstance(source, dict) and set(source) == {"example"} and isinstance(source["example"], str):
        from nnsos.examples import get_example

        return get_example(source["example"])
    if isinstance(source, dict) and set(source) == {"file"} and isinstance(source["file"], str):
        from nnsos.io.problem_file import load_problem

        return load_problem(source["file"])
    if isinstance(source, dict) and set(source) == {"document"} and isinstance(source["document"], dict):
        from nnsos.io.problem_file import problem_from_dict

        problem = problem_from_dict(source["document"])
        problem.source = dict(source)
        return problem
    raise InputError("result.json: source: expected {'example': name}, {'file': path} or {'document': problem}, "
                     f"got {source!r:.80}")
