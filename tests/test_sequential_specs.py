"""Line searches that do not rebuild: a specification of problem A or B carries its level-free part, built once,
and every level it is asked gives the program a build from scratch gives (issue 16, item 5)."""
from __future__ import annotations

import os
import pickle
from dataclasses import replace

import numpy as np
import pytest

from nnsos.analysis import sequential_specs
from nnsos.analysis.initial import initial_sigma_q
from nnsos.analysis.sequential import Runner, SequentialOptions, Trace
from nnsos.analysis.line_search import Evaluator, Shared
from nnsos.analysis.sequential_sdp import (FixedMultipliers, GrowObjective, Previous, SDPShape, build_problem_a,
                                          build_problem_b)
from nnsos.analysis.sequential_specs import ProblemA, ProblemB, prepared
from nnsos.examples import get_example
from nnsos.models.semialgebraic import build_loop_sets
from nnsos.sos.certificate import check_certificate, proven_point


def _same_program(p, q) -> None:
    """Equal programs: blocks, constraints in order, and the solver's data entry by entry."""
    assert [(b.name, b.size, b.offset) for b in p.blocks] == [(b.name, b.size, b.offset) for b in q.blocks]
    assert [(c.name, c.kind) for c in p.constraints] == [(c.name, c.kind) for c in q.constraints]
    ap, bp, _ = p.equality_rows()
    aq, bq, _ = q.equality_rows()
    assert ap.shape == aq.shape and abs(ap - aq).max() == 0.0
    assert np.array_equal(bp, bq)


@pytest.fixture()
def sat_lqr():
    sets = build_loop_sets(get_example("sat_lqr").loop)
    sq, _ = initial_sigma_q(sets)
    return sets, sq


def _counting(monkeypatch, name: str) -> list[int]:
    calls = [0]
    real = getattr(sequential_specs, name)

    def counted(*args, **kwargs):
        calls[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(sequential_specs, name, counted)
    return calls


def test_prepared_problem_a_at_any_level_is_the_program_built_from_scratch(sat_lqr, monkeypatch):
    sets, sq = sat_lqr
    shape = SDPShape()
    frees = _counting(monkeypatch, "problem_a_free")
    spec = prepared(ProblemA(sq), sets, shape)
    spec = pickle.loads(pickle.dumps(spec))  # as a worker of the line search receives it
    first = spec.build(sets, 0.1, shape)
    later = spec.build(sets, 0.35, shape)
    assert frees[0] == 1  # the level-free part was built once
    _same_program(later.program, build_problem_a(sets, 0.35, sq, shape).program)
    # the first build is untouched by the second (each level gets its own copy)
    _same_program(first.program, build_problem_a(sets, 0.1, sq, shape).program)
    sol = later.program.solve("clarabel")
    assert sol.ok and check_certificate(later.program, sol.x).sound
    other = SDPShape(families=frozenset({"sos_times_g"}))
    spec.build(sets, 0.35, other)  # a part prepared for another shape is not used
    assert frees[0] == 2  # (the scratch builds above do not go through the specification)
    assert prepared(spec, sets, shape) is spec


def test_problem_b_and_its_growth_variant_share_the_level_free_part(sat_lqr, monkeypatch):
    sets, sq = sat_lqr
    shape = SDPShape()
    a = build_problem_a(sets, 0.1, sq, shape)
    sol = a.program.solve("clarabel")
    point = proven_point(a.program, sol.x)
    gram = lambda k: a.program.blocks[k].gram(point)  # noqa: E731
    fixed = FixedMultipliers(a.m_V.freeze(point, gram), a.m_Q.freeze(point, gram),
                             tuple(c.value(point) for c in a.m_box))
    previous = Previous(sq, 0.1)
    frees = _counting(monkeypatch, "problem_b_free")
    spec = prepared(ProblemB(fixed, previous), sets, shape)
    box = GrowObjective((np.array([-1.0, -1.0]), np.array([1.0, 1.0])))
    grown = replace(spec, grow=box).build(sets, 0.12, shape)
    assert frees[0] == 1
    _same_program(grown.program, build_problem_b(sets, 0.12, fixed, previous, shape, grow=box).program)
    assert grown.program.objective is not None
    assert spec.build(sets, 0.12, shape).program.objective is None  # the growth objective stays its variant's
    names = [c.name for c in grown.program.constraints]
    assert names[:2] == ["decrease", "invariance"] and names[-1] == "containment"


def test_the_runner_counts_the_level_free_build(sat_lqr):
    sets, sq = sat_lqr
    trace = Trace()
    with Evaluator(1) as pool:
        run = Runner(sets, SequentialOptions(workers=1), "clarabel", {}, trace, pool, None)
        spec = run.prepare(ProblemA(sq))
        assert spec.free is not None and trace.timing["build_s"] > 0 and trace.sdps == 0
        assert run.one(spec, 0.1) is not None and trace.sdps == 1


def test_workers_get_each_problem_once_and_answer_as_the_main_process(sat_lqr):
    """With a pool, the calls of a line search carry only the path of the problem's file: the pickle of a call is
    a few hundred bytes, the answers are those of the main process, and the previous problem's file is deleted."""
    sets, sq = sat_lqr
    levels = [0.05, 0.1, 1e4]
    with Evaluator(1) as pool:
        alone = Runner(sets, SequentialOptions(workers=1), "clarabel", {}, Trace(), pool, None)
        want = alone.many(alone.prepare(ProblemA(sq)), levels)
    with Evaluator(2) as pool:
        run = Runner(sets, SequentialOptions(workers=2), "clarabel", {}, Trace(), pool, None)
        spec = run.prepare(ProblemA(sq))
        shared = run.oracle(spec)
        assert run.oracle(spec) is shared and len(pickle.dumps(shared)) < 1000
        assert len(pickle.dumps(spec)) > 10_000
        got = run.many(spec, levels)
        assert [s is None for s in got] == [s is None for s in want] == [False, False, True]
        assert all(g.alpha == w.alpha and np.array_equal(g.solution.x, w.solution.x) for g, w in zip(got[:2], want[:2]))
        assert isinstance(shared, Shared) and os.path.exists(shared.path)
        run.many(run.prepare(ProblemA(sq)), levels[:2])
        assert not os.path.exists(shared.path)
    assert Evaluator(1).share(len) is len  # no pool: the function itself


def test_a_problem_that_cannot_be_written_travels_with_each_call(monkeypatch):
    from nnsos.analysis import line_search

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    with Evaluator(2) as pool:
        monkeypatch.setattr(line_search.pickle, "dump", full_disk)
        fn = pool.share(abs)
        assert fn is abs and os.listdir(pool._dir) == []
        assert pool.map(fn, [-1.0, -2.0]) == [1.0, 2.0]
