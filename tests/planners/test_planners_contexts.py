"""Contexts: the per-scene optima, the blind plan, the aware value, the value of scene analysis and its
value at a classifier's accuracy, on a worked example checked by hand and against a plain reference."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.engine import ties
from vaplan.model import in_context, parse_task
from vaplan.planners import contexts, mixture_task
from vaplan.testing import random_modes_dict, random_task_dict

GLARE = """
name: glare
units: s
contexts:
  clear: {p: 0.7}
  glare:
    p: 0.3
    changes:
      nodes.a.autonomous.next[0].p: 0.4
start: a
subtasks: {P1: detect}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: g, p: 0.9}], failure_cost: 20},
      manual: {cost: 5, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_the_worked_example_by_hand():
    task = vaplan.loads_task(GLARE)
    res = contexts(task, accuracy=0.9)
    # clear: autonomous 1 + 0.1 * 20 = 3 < manual 5; glare: autonomous 1 + 0.6 * 20 = 13 > manual 5
    (clear, glare) = res.contexts
    assert (clear.name, clear.p, clear.modes, clear.expected_cost) == ("clear", 0.7, {"P1": "autonomous"},
                                                                        pytest.approx(3.0))
    assert (glare.name, glare.p, glare.modes, glare.expected_cost) == ("glare", 0.3, {"P1": "manual"}, 5.0)
    # blind: autonomous 0.7 * 3 + 0.3 * 13 = 6, manual 5: manual
    assert res.blind.modes == {"P1": "manual"} and res.blind.expected_cost == 5.0
    assert res.aware_expected_cost == pytest.approx(0.7 * 3 + 0.3 * 5)
    assert res.value_of_scene_analysis == pytest.approx(5 - 3.6)
    # right 90 %: clear 0.9 * 3 + 0.1 * 5, glare 0.9 * 5 + 0.1 * 13
    assert res.value_at_accuracy == pytest.approx(5 - (0.7 * (0.9 * 3 + 0.1 * 5) + 0.3 * (0.9 * 5 + 0.1 * 13)))
    d = res.to_dict()
    assert list(d) == ["contexts", "blind", "aware_expected_cost", "value_of_scene_analysis", "accuracy",
                       "value_at_accuracy"]
    assert d["contexts"][0] == {"name": "clear", "p": 0.7, "modes": {"P1": "autonomous"},
                                "expected_cost": pytest.approx(3.0)}
    assert d["blind"] == {"modes": {"P1": "manual"}, "expected_cost": 5.0}
    assert "accuracy" not in contexts(task).to_dict()
    # a perfect classifier is worth the whole value, a coin in two scenes is worth less
    assert contexts(task, accuracy=1.0).value_at_accuracy == pytest.approx(res.value_of_scene_analysis)
    assert contexts(task, accuracy=0.0).value_at_accuracy < 0


def test_the_default_context_is_the_files_values_unless_one_is_named_so():
    task = vaplan.loads_task(GLARE)
    assert in_context(task, "default") is task
    named = vaplan.loads_task(GLARE.replace("clear: {p: 0.7}", "default: {p: 0.7, changes: "
                                            "{'nodes.a.manual.cost': 4}}"))
    assert in_context(named, "default").get("nodes.a.manual.cost") == 4
    with pytest.raises(vaplan.PlanError, match="did you mean 'glare'"):
        in_context(task, "glar")


def plain_contexts(task):
    """Every plan of the product of the choices, priced in every scene by the engine's cost."""
    from vaplan.model import choices

    ch = choices(task)
    subs = list(ch)
    plans = [dict(zip(subs, c, strict=True)) for c in itertools.product(*(ch[s] for s in subs))]
    scenes = {n: in_context(task, n) for n in task.contexts}
    cost = {(n, i): vaplan.expected_cost(scenes[n], modes=p).expected_cost for n in scenes for i, p in enumerate(plans)}
    p = {n: c.p for n, c in task.contexts.items()}
    aware = sum(p[n] * min(cost[(n, i)] for i in range(len(plans))) for n in scenes)
    blind = min(sum(p[n] * cost[(n, i)] for n in scenes) for i in range(len(plans)))
    return blind, aware


def _with_contexts(doc: dict, seed: int) -> dict:
    import numpy as np

    rng = np.random.default_rng(seed)
    task = parse_task(doc, warn=False)
    paths = [k for k, _ in task.parameters() if k.endswith(".cost")]
    w = rng.dirichlet(np.ones(3))
    doc["contexts"] = {f"c{i}": {"p": float(w[i]) if i < 2 else float(1 - w[0] - w[1]),
                                 "changes": {str(q): round(float(rng.uniform(0, 30)), 3)
                                             for q in rng.choice(paths, size=min(3, len(paths)), replace=False)}}
                       for i in range(3)}
    return doc


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31), st.booleans())
def test_blind_and_aware_are_the_plain_minima(seed, multi):
    doc = (random_modes_dict(seed, n_nodes=6, n_subtasks=3) if multi
           else random_task_dict(seed, n_nodes=7, n_subtasks=3))
    task = parse_task(_with_contexts(doc, seed), warn=False)
    res = contexts(task)
    blind, aware = plain_contexts(task)
    assert ties(res.blind.expected_cost, blind) or abs(res.blind.expected_cost - blind) < 1e-9
    assert ties(res.aware_expected_cost, aware) or abs(res.aware_expected_cost - aware) < 1e-9
    assert res.value_of_scene_analysis >= 0


def test_the_mixture_task_prices_a_plan_at_the_mixture():
    task = vaplan.loads_task(GLARE)
    mix = mixture_task(task)
    for auto in ([], ["P1"]):
        want = sum(c.p * vaplan.expected_cost(in_context(task, n), auto).expected_cost for n, c in task.contexts.items())
        assert vaplan.expected_cost(mix, auto).expected_cost == pytest.approx(want)


def test_a_task_without_contexts_is_refused():
    with pytest.raises(vaplan.PlanError, match="no contexts"):
        contexts(vaplan.testing.toy_task())
    with pytest.raises(vaplan.PlanError, match="accuracy"):
        contexts(vaplan.loads_task(GLARE), accuracy=1.5)
