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

A problem file switches them through ``analysis.reductions`` (e.g. ``{newton: false}``), the Python API through
``Settings(reductions=...)`` (:class:`~nnsos.analysis.options.Settings`).
"""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from nnsos.errors import InputError


class Reductions(BaseModel):
    """Which reductions are on (all by default; the table above says what each does)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    eliminate: bool = Field(True, description="substitute identity neurons out of the model")
    newton: bool = Field(True, description="prune remainder bases to half the Newton polytope")
    state_multipliers: bool = Field(True, description="Algorithm 1's multipliers in the state only")
    facial: bool = Field(True, description="diagonal facial reduction of the conic data")
    term_sparsity: bool = Field(True, description="drop Gram entries pinned to zero (chordal sparsity)")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The reduction names, in table order."""
        return tuple(cls.model_fields)

    @classmethod
    def from_settings(cls, settings: dict | None) -> "Reductions":
        """From a ``{name: bool}`` mapping; unknown names or non-booleans are an :class:`InputError`."""
        settings = dict(settings or {})
        unknown = sorted(set(settings) - set(cls.names()), key=str)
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
        return self.model_dump()
