"""The console on a file with modes of its own: the level table's letter per mode with its legend
and the why view listing every offered mode with its E if chosen (API and real Chromium); a
two-mode file's plan JSON has none of the new keys."""

from __future__ import annotations

import os
import warnings

import pytest

import vaplan
from support import require_module
from vaplan.web import create_app, start_in_thread
from vaplan.web.planview import mode_letters

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

GRADED = """
format: vaplan/1
name: graded console
units: s
modes: {manual: 0, assisted: 0.5, autonomous: 1, autonomous_cascade: 1}
start: a
subtasks: {P1: detect, P6: cover}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: b, p: 0.9}], failure_cost: 20},
      autonomous_cascade: {cost: 1.5, next: [{to: b, p: 0.95}], failure_cost: 20},
      manual: {cost: 5, next: [{to: b, p: 1}]}}
  b: {subtask: P6, manual: {cost: 4, next: [{to: g, p: 1}]}, assisted: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""

CHAIN = """
format: vaplan/1
name: chain
start: a
subtasks: {P1: first, P2: second}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 4, next: [{to: b, p: 0.99}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 2, next: [{to: g, p: 0.6}], failure_cost: 10},
      manual: {cost: 3, next: [{to: g, p: 0.95}], failure_cost: 10}}
  g: {goal: true}
"""


def _graded():
    return vaplan.loads_task(GRADED, source="graded.yaml")


@pytest.fixture
def client():
    app = create_app(tasks=[_graded(), vaplan.loads_task(CHAIN, source="chain.yaml")], warm=False)
    with TestClient(app) as c:
        yield c


def _ids(c):
    return {t["name"]: t["id"] for t in c.get("/api/tasks").json()["tasks"]}


def test_letters_one_per_mode_a_and_m_as_on_two_mode_files():
    assert mode_letters(_graded()) == {"manual": "M", "assisted": "S", "autonomous": "A", "autonomous_cascade": "C"}
    t = vaplan.loads_task(GRADED.replace("autonomous_cascade", "assistant"), source="x.yaml")
    assert mode_letters(t)["assistant"] == "I"  # A, M and S taken: the next letter of its name


def test_the_plan_json_gives_each_levels_modes_and_the_legend(client):
    task = _graded()
    plan = client.get(f"/api/tasks/{_ids(client)['graded console']}").json()["plan"]
    ladder = vaplan.levels(task)
    assert [lv["modes"] for lv in plan["levels"]] == [dict(lv.modes) for lv in ladder.levels]
    assert [lv["expected_cost"] for lv in plan["levels"]] == pytest.approx([lv.expected_cost for lv in ladder.levels])
    assert [s["id"] for s in plan["subtasks"]] == ["P1", "P6"]
    assert plan["modes"] == [{"mode": "manual", "letter": "M", "degree": 0.0, "kind": "M"},
                             {"mode": "assisted", "letter": "S", "degree": 0.5, "kind": "X"},
                             {"mode": "autonomous", "letter": "A", "degree": 1.0, "kind": "A"},
                             {"mode": "autonomous_cascade", "letter": "C", "degree": 1.0, "kind": "A"}]
    best = vaplan.optimum(task)
    assert plan["optimum"]["modes"] == dict(best.modes)
    assert plan["optimum"]["expected_cost"] == pytest.approx(best.expected_cost)
    # what-if changes replan the modes file
    moved = client.post(f"/api/tasks/{_ids(client)['graded console']}/plan",
                        json={"changes": {"nodes.a.manual.cost": 0.5}}).json()
    want = vaplan.levels(task.with_values({"nodes.a.manual.cost": 0.5}))
    assert [lv["modes"] for lv in moved["levels"]] == [dict(lv.modes) for lv in want.levels]


def test_a_two_mode_plan_has_none_of_the_new_keys(client):
    plan = client.get(f"/api/tasks/{_ids(client)['chain']}").json()["plan"]
    assert "modes" not in plan and all("modes" not in lv for lv in plan["levels"])
    assert "modes" not in (plan["optimum"] or {})
    w = client.post(f"/api/tasks/{_ids(client)['chain']}/why", json={"level": 0, "subtask": "P2"}).json()
    assert "options" not in w and w["mode"] == "M"


def test_why_lists_every_offered_mode_with_its_e_if_chosen(client):
    task = _graded()
    tid = _ids(client)["graded console"]
    ladder = vaplan.levels(task)
    for level, lv in enumerate(ladder.levels):
        w = client.post(f"/api/tasks/{tid}/why", json={"level": level, "subtask": "P1"}).json()
        assert [o["mode"] for o in w["options"]] == ["manual", "autonomous", "autonomous_cascade"]
        for o in w["options"]:  # the level's plan with P1 in that mode, priced by the engine
            e = vaplan.expected_cost(task, modes={**dict(lv.modes), "P1": o["mode"]}).expected_cost
            assert o["expected_cost"] == pytest.approx(e)
            assert o["current"] == (o["mode"] == lv.modes["P1"])
        assert w["mode_name"] == lv.modes["P1"] and w["mode"] == mode_letters(task)[lv.modes["P1"]]
        assert set(w["nodes"][0]["modes"]) == {"manual", "autonomous", "autonomous_cascade"}
    w = client.post(f"/api/tasks/{tid}/why", json={"level": 0, "subtask": "P6"}).json()
    assert [o["mode"] for o in w["options"]] == ["manual", "assisted"]
    r = client.post(f"/api/tasks/{tid}/why", json={"level": 0, "subtask": "P9"})
    assert r.status_code == 422


CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.mark.browser
@pytest.mark.timeout(120)
@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} missing")
def test_the_level_table_and_why_view_in_chromium(tmp_path):
    sync_api = require_module("playwright.sync_api")
    task = _graded()
    app = create_app(tasks=[task], warm=False, allowed_hosts=["127.0.0.1"])
    srv, url = start_in_thread(app, host="127.0.0.1", port=0)
    try:
        with sync_api.sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(str(tmp_path / "profile"), executable_path=CHROMIUM, args=ARGS,
                                                       headless=True, viewport={"width": 1400, "height": 900})
            page = ctx.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url + "/#plan")
            page.wait_for_selector("body[data-ready='1']", timeout=20000)
            page.wait_for_selector("#level-table td.c")
            ladder = vaplan.levels(task)
            letters = mode_letters(task)
            for i, lv in enumerate(ladder.levels):
                cells = page.eval_on_selector_all(f"#level-table td.c[data-l='{i}']",
                                                  "els => els.map(e => [e.dataset.s, e.textContent, e.dataset.mode])")
                assert cells == [[s, letters[m], m] for s, m in lv.modes.items()]
            legend = page.inner_text("#mode-legend")
            for m in task.modes:
                assert m in legend
            page.click("#level-table td.c[data-l='0'][data-s='P1']")
            page.wait_for_selector("#why table.why-modes")
            rows = page.eval_on_selector_all("#why table.why-modes tbody tr", "els => els.map(e => e.dataset.mode)")
            assert rows == ["manual", "autonomous", "autonomous_cascade"]
            assert "E if chosen" in page.inner_text("#why")
            assert errors == []
            ctx.close()
    finally:
        app.app.state.console.run.shutdown()
        srv.should_exit = True
        srv.thread.join(10)
