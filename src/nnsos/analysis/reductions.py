"""Switchable reductions of the SOS programs (each can be turned off; the verdict must not depend on it).

=====================  ======================================================================================
``eliminate``          identity neurons (affine in the others) are substituted out of the model
                       (:func:`~nnsos.models.semialgebraic.build_loop_sets`) instead of kept as lifting
                       variables with an equality
``newton``             remainder bases pruned to half the identity's Newton polytope (Reznick)
                       (:func:`~nnsos.poly.basis.newton_prune`); off: every monomial up to half the degree
``state_multipliers``  the multipliers of Algorithm 1's inequalities and equalities are polynomials in the
                       state only (the identities' other terms are state-only); off: in all variables
``facial``             diagonal facial reduction of the conic data (:mod:`~nnsos.sos.facial`)
``term_sparsity``      Gram entries pinned to zero are dropped and the backend exploits the resulting
                       chordal sparsity (Clarabel's chordal decomposition)
=====================  ======================================================================================

A problem file or example switches them through ``settings["reductions"]``, e.g. ``{"newton": False}``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from nnsos.errors import InputError


@dataclass(frozen=True)
class Reductions:
    """Which reductions are on (all by default)."""

    eliminate: bool = True
    newton: bool = True
    state_multipliers: bool = True
    facial: bool = True
    term_sparsity: bool = True

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The reduction names, in table order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_settings(cls, settings: dict | None) -> "Reductions":
        """From a ``{name: bool}`` mapping; unknown names or non-booleans are an :class:`InputError`."""
        settings = dict(settings or {})
        unknown = sorted(set(settings) - set(cls.names()))
        if unknown:
            raise InputError(f"unknown reductions {unknown}; known: {', '.join(cls.names())}")
        bad = sorted(k for k, v in settings.items() if not isinstance(v, bool))
        if bad:
            raise InputError(f"reductions {bad} must be true or false")
        return cls(**settings)

    @classmethod
    def none(cls) -> "Reductions":
        """Every reduction off (the unreduced formulation)."""
        return cls(**{name: False for name in cls.names()})

    def solver_kwargs(self) -> dict:
        """The options :func:`~nnsos.sos.solution.solve_program` takes for the conic-level reductions."""
        return {"facial_reduction": self.facial, "term_sparsity": self.term_sparsity}

    def to_dict(self) -> dict[str, bool]:
        """``{name: on}``."""
        return asdict(self)
