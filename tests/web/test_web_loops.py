"""The console's Plan and Run pages on tasks with loops: success probability per level, and a plan
that never finishes shown as such (JSON null, never NaN or a huge number)."""

import json
import math
import warnings

import pytest

with warnings.catch_warnings():  # starlette 1.x asks for httpx2; httpx works the same here
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

import vaplan
from vaplan.web import create_app

# the manual plan loops forever (E = +inf); the robot restarts until it succeeds (E = c / p)
LOOP = """
format: vaplan/1
name: restart
start: a
subtasks: {P1: pick, P2: place}
nodes:
  a:
    subtask: P1
    autonomous: {cost: 2, next: [{to: b, p: 0.5}], failure_to: a}
    manual: {cost: 6, next: [{to: a, p: 1}]}
  b:
    subtask: P2
    autonomous: {cost: 1, next: [{to: g, p: 0.8}], failure_cost: 3}
    manual: {cost: 4, next: [{to: g, p: 1}]}
  g: {goal: true}
"""


def _task():
    return vaplan.loads_task(LOOP, source="loop.yaml", warn=False)


@pytest.fixture
def client():
    app = create_app(tasks=[_task()], warm=False)
    with TestClient(app) as c:
        yield c


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_plan_page_reports_success_probability_and_never_finishes(client):
    tid = client.get("/api/tasks").json()["tasks"][0]["id"]
    r = client.get(f"/api/tasks/{tid}")
    plan = _strict(r.text)["plan"]
    ladder = vaplan.levels(_task())
    for row, lv in zip(plan["levels"], ladder.levels, strict=True):
        if math.isinf(lv.expected_cost):
            assert row["expected_cost"] is None and row["finishes"] is False
        else:
            assert row["expected_cost"] == pytest.approx(lv.expected_cost) and row["finishes"] is True
        assert row["success_probability"] == pytest.approx(lv.success_probability)
    assert any(row["expected_cost"] is None for row in plan["levels"])  # level 0 runs P1 manually
    best = vaplan.optimum(_task())
    assert plan["optimum"]["expected_cost"] == pytest.approx(best.expected_cost)
    assert plan["optimum"]["success_probability"] == pytest.approx(best.success_probability)
    # the plan that tries P2 autonomously can abort: P(success) < 1 is what the page shows
    assert min(row["success_probability"] for row in plan["levels"] if row["finishes"]) < 1.0


def test_why_on_a_never_finishing_cell_is_null_not_nan(client):
    tid = client.get("/api/tasks").json()["tasks"][0]["id"]
    r = client.post(f"/api/tasks/{tid}/why", json={"level": 0, "subtask": "P1"})
    w = _strict(r.text)
    assert w["expected_cost"] is None and w["delta"] is None and w["expected_cost_switched"] is not None


def test_run_page_predictions_mark_never_finishing_levels():
    from vaplan.web.run_levels import levels_of

    rows = levels_of(_task(), False)[0]
    ladder = vaplan.levels(_task())
    assert [r["level"] for r in rows] == [lv.level for lv in ladder.levels]
    for r, lv in zip(rows, ladder.levels, strict=True):
        assert (r["expected_cost"] is None) == math.isinf(lv.expected_cost)
        assert r["success_probability"] == pytest.approx(lv.success_probability)
    json.dumps(rows, allow_nan=False)  # strict JSON
