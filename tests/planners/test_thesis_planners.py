"""The planners under the thesis reading: the same ladder, optimum and VAP levels as a plainly written
search over the plain thesis evaluator, every result saying which reading produced it."""

from __future__ import annotations

import itertools
import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from support.thesis import finish_constants, thesis_reference, with_failures
from vaplan.engine import ties

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _cost(task, auto) -> float:
    return thesis_reference(task, set(auto), finish_constants(task, auto))[task.start]


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 9), k=st.integers(1, 4))
def test_thesis_ladder_and_optimum_match_plain_search(seed, n, k):
    task = with_failures(seed, n, k, back_absent=False)
    res = vaplan.levels(task, semantics="thesis")
    assert res.semantics == "thesis"
    auto: list[str] = []
    remaining = list(task.switchable)
    assert res.levels[0].expected_cost == pytest.approx(_cost(task, []), rel=1e-9, abs=1e-9)
    for lv in res.levels[1:]:  # Alg. 3.1 read plainly: the lowest E(start), the earliest on ties
        scores = [_cost(task, auto + [s]) for s in remaining]
        best = 0
        for i in range(1, len(scores)):
            if scores[i] < scores[best] and not ties(scores[i], scores[best]):
                best = i
        assert lv.switched == remaining[best]
        assert lv.expected_cost == pytest.approx(scores[best], rel=1e-9, abs=1e-9)
        auto.append(remaining.pop(best))
    sw = list(task.switchable)
    exact = min(_cost(task, [s for s, on in zip(sw, bits, strict=True) if on])
                for bits in itertools.product((0, 1), repeat=len(sw)))
    best_plan = vaplan.optimum(task, semantics="thesis")
    assert best_plan.semantics == "thesis"
    assert best_plan.expected_cost == pytest.approx(exact, rel=1e-9, abs=1e-9)
    assert vaplan.expected_cost(task, best_plan.autonomous, semantics="thesis").expected_cost == \
        pytest.approx(best_plan.expected_cost, rel=1e-12, abs=1e-12)


def test_every_result_says_which_reading(examples_dir):
    task = vaplan.load_task(examples_dir / "pick_and_place_vap.yaml")
    for semantics in ("finish", "thesis"):
        for res in (vaplan.expected_cost(task, ["XY"], semantics=semantics), vaplan.levels(task, semantics=semantics),
                    vaplan.optimum(task, semantics=semantics), vaplan.vap(task, semantics=semantics)):
            assert res.semantics == semantics
            doc = res.to_dict()
            assert doc["semantics"] == semantics
            json.dumps(doc, allow_nan=False)
    # the default is vaplan's reading
    assert vaplan.levels(task).semantics == vaplan.optimum(task).semantics == "finish"


def test_a_compiled_task_has_no_thesis_reading(examples_dir):
    from vaplan.engine import compile_task

    task = vaplan.load_task(examples_dir / "pick_and_place_vap.yaml")
    with pytest.raises(vaplan.PlanError, match="pass the Task"):
        vaplan.optimum(compile_task(task), semantics="thesis")


def test_the_worked_example_gives_different_plans(examples_dir):
    """docs/planners.md, "Two readings": a measured reset of 10 s; the finish reading restarts, the
    thesis reading ends the task there, so failing looks cheap and it runs more of the robot."""
    task = vaplan.load_task(examples_dir / "pick_with_resets.yaml")
    finish, thesis = vaplan.optimum(task), vaplan.optimum(task, semantics="thesis")
    assert finish.autonomous == ("locate",) and round(finish.expected_cost, 2) == 8.90
    assert thesis.autonomous == ("locate", "grasp") and round(thesis.expected_cost, 2) == 7.50
    assert finish.success_probability == pytest.approx(1.0) and round(thesis.success_probability, 2) == 0.54
    lf, lt = vaplan.levels(task), vaplan.levels(task, semantics="thesis")
    assert [round(c, 2) for c in lf.costs] == [11.82, 8.90, 13.89] and lf.optimal_level == 1
    assert [round(c, 2) for c in lt.costs] == [11.35, 7.77, 7.50] and lt.optimal_level == 2
    # the finish plan costs 7.77 s under the thesis reading: it reads the same plan as cheaper too
    assert round(vaplan.expected_cost(task, ["locate"], semantics="thesis").expected_cost, 2) == 7.77
    # without the measured reset the thesis derives E(S) as the failure cost: the readings agree
    free = task.with_values({p: 0.0 for p, _ in task.parameters() if p.endswith("failure_cost")})
    for auto in ([], ["locate"], ["grasp"], ["locate", "grasp"]):
        assert vaplan.expected_cost(free, auto, semantics="thesis").expected_cost == pytest.approx(
            vaplan.expected_cost(free, auto).expected_cost)


def test_vap_under_the_thesis_reading(examples_dir):
    """On a chain whose failures end the task, P(goal) of the thesis reading is Eq. 2.6's product
    times the fixed steps' probabilities."""
    task = vaplan.load_task(examples_dir / "pick_and_place_vap.yaml")
    fin, th = vaplan.vap(task), vaplan.vap(task, semantics="thesis")
    assert fin.ranking == th.ranking
    for a, b in zip(fin.levels, th.levels, strict=True):
        assert a.one_pass_probability == b.one_pass_probability
        assert a.success_probability == pytest.approx(1.0)
        assert b.success_probability == pytest.approx(b.one_pass_probability * 0.95)  # the fixed grasp
        assert b.expected_cost == pytest.approx(
            vaplan.expected_cost(task, b.autonomous, semantics="thesis").expected_cost)
