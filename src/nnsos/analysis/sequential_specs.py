"""Problems A and B of Algorithm 1 as specifications: what each needs besides its level ``alpha``.

A line search asks one specification at many levels, in this process or in the workers of
:class:`~nnsos.analysis.line_search.Evaluator`. :func:`prepared` builds the level-free part of its program once
(:class:`~nnsos.analysis.sequential_sdp.LevelFree`: ``V``, the multipliers and their terms, about four fifths of a
build) and the specification carries it, pickled once per problem to each worker
(:meth:`~nnsos.analysis.line_search.Evaluator.share`); each level then builds only the terms of
``q = alpha - sigma_q`` and the remainders on a copy (issue "line searches that do not rebuild").
:func:`dataclasses.replace` keeps the part, so a growth variant of problem B shares it.

Guarantee: ``spec.build(sets, alpha, shape)`` is the program :func:`~nnsos.analysis.sequential_sdp.build_problem_a`
(resp. ``build_problem_b``) builds from scratch, the same data in the same order, prepared or not
(``tests/test_sequential_specs.py``); a part prepared for another shape is not used. A specification is only
ever prepared and built for the loop sets it was made for.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar, TypeVar

from nnsos.analysis.sequential_sdp import (FixedMultipliers, GrowObjective, LevelFree, Previous, SDPShape,
                                          SequentialSDP, add_grow, problem_a_free, problem_b_free)
from nnsos.models.semialgebraic import LoopSets
from nnsos.poly.polynomial import Polynomial

Prepared = tuple[SDPShape, LevelFree]
"""A level-free part with the shape it was built for."""

Spec = TypeVar("Spec", "ProblemA", "ProblemB")


def _carried(spec: "ProblemA | ProblemB", shape: SDPShape) -> LevelFree | None:
    """The level-free part ``spec`` carries for ``shape`` (``None``: none, or one of another shape)."""
    return spec.free[1] if spec.free is not None and spec.free[0] == shape else None


def _level_free(spec: "ProblemA | ProblemB", sets: LoopSets, shape: SDPShape) -> LevelFree:
    return _carried(spec, shape) or spec.level_free(sets, shape)


def prepared(spec: Spec, sets: LoopSets, shape: SDPShape) -> Spec:
    """``spec`` carrying its level-free part for ``shape`` (built now unless it carries it already)."""
    return spec if _carried(spec, shape) is not None else replace(spec, free=(shape, spec.level_free(sets, shape)))


@dataclass(frozen=True)
class ProblemA:
    """What problem A needs besides its level: the fixed ``sigma_q`` and the pair products kept."""

    sigma_q: Polynomial
    pairs: frozenset[tuple[int, int]] | None = None
    free: Prepared | None = field(default=None, compare=False, repr=False)
    """The level-free part (:func:`prepared`), or ``None``: each build builds it."""
    kind: ClassVar[str] = "A"

    def level_free(self, sets: LoopSets, shape: SDPShape) -> LevelFree:
        """:func:`~nnsos.analysis.sequential_sdp.problem_a_free`."""
        return problem_a_free(sets, self.sigma_q, shape, self.pairs)

    def build(self, sets: LoopSets, alpha: float, shape: SDPShape) -> SequentialSDP:
        """Problem A at level ``alpha``."""
        return _level_free(self, sets, shape).at_level(alpha, shape.reductions)


@dataclass(frozen=True)
class ProblemB:
    """What problem B needs besides its level: A's fixed multipliers, A's region, pairs kept, growth objective."""

    fixed: FixedMultipliers
    previous: Previous
    pairs: frozenset[tuple[int, int]] | None = None
    grow: GrowObjective | None = None
    free: Prepared | None = field(default=None, compare=False, repr=False)
    """The level-free part (:func:`prepared`; the growth objective is not part of it), or ``None``."""
    kind: ClassVar[str] = "B"

    def level_free(self, sets: LoopSets, shape: SDPShape) -> LevelFree:
        """:func:`~nnsos.analysis.sequential_sdp.problem_b_free`."""
        return problem_b_free(sets, self.fixed, self.previous, shape, self.pairs)

    def build(self, sets: LoopSets, alpha: float, shape: SDPShape) -> SequentialSDP:
        """Problem B at level ``alpha``, with the growth objective or bound when :attr:`grow` is set."""
        sdp = _level_free(self, sets, shape).at_level(alpha, shape.reductions)
        if self.grow is not None:
            add_grow(sdp, sets, self.grow)
        return sdp
