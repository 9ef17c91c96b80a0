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
