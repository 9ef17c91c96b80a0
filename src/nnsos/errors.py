"""Exception hierarchy of nnsos.

Errors that are the user's to fix subclass :class:`InputError` (a ``ValueError``); the command line turns
them into a one-line message and exit code 2. Messages say what was expected and what was given, in the
style of python-control's ``ControlDimension``.
"""
from __future__ import annotations


class NNSOSError(Exception):
    """Base class of every error raised on purpose by nnsos."""


class InputError(NNSOSError, ValueError):
    """Bad input: a malformed problem, wrong dimensions, an invalid parameter."""


class DimensionError(InputError):
    """Incompatible dimensions; the message names the entry, the expected and the given shape."""


class EquilibriumError(InputError):
    """The origin (or the stated equilibrium) is not an equilibrium of the closed loop."""


class WellPosednessError(InputError):
    """An implicit network or REN is not well posed (no unique solution is guaranteed)."""


class PolynomialInvariantError(NNSOSError, ValueError):
    """A polynomial was constructed in violation of its stated invariants."""


class SolverUnavailableError(NNSOSError, RuntimeError):
    """The requested solver backend is not installed or not licensed."""


class ProgramTooLarge(NNSOSError):
    """An SOS program's estimated memory exceeds the limit (:mod:`nnsos.sos.size`); raised before it is built.

    Not an :class:`InputError`: the input is valid, the analysis it asks for does not fit, so a run ends
    ``not_certified`` (exit 1) with this message as its reason. ``details`` holds the estimate (blocks,
    largest side, PSD scalars, rows, bytes, limit); the exception pickles with it, so it crosses process
    boundaries (Algorithm 1's workers) intact.
    """

    def __init__(self, message: str, details: dict | None = None) -> None:
        super().__init__(message)
        self.details = dict(details or {})

    def __reduce__(self):
        return type(self), (str(self), self.details)


def expect_shape(name: str, array_shape: tuple[int, ...], expected: tuple[int, ...]) -> None:
    """Raise :class:`DimensionError` unless ``array_shape == expected``.

    Parameters
    ----------
    name
        The entry being checked, as the user would recognise it (e.g. ``"network.layers[1].W"``).
    array_shape, expected
        Given and expected shapes.
    """
    if tuple(array_shape) != tuple(expected):
        raise DimensionError(f"{name}: expected shape {tuple(expected)}, got {tuple(array_shape)}")
