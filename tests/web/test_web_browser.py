"""End-to-end tests in a real browser: Debian's chromium driven by Playwright.

Skipped when /usr/bin/chromium is missing, unless VAPLAN_REQUIRE_SERVICES=1 (then they fail: see
``support.require``).
Screenshots go to test-artifacts/ (gitignored).
"""

import os
import pathlib
import shutil
import tempfile
import time

import httpx
import pytest

import vaplan
from support import require, require_module, wait_until
from vaplan.export.graph import to_svg
from vaplan.web import create_app, start_in_thread

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ART = pathlib.Path(__file__).resolve().parents[2] / "test-artifacts"

require(os.path.exists(CHROMIUM), f"{CHROMIUM} (apt-get install chromium)")
sync_api = require_module("playwright.sync_api")

pytestmark = [pytest.mark.browser, pytest.mark.timeout(120)]

CHAIN = """
format: vaplan/1
name: browser chain
units: s
start: a
subtasks: {P1: first step, P2: second step}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 4, next: [{to: b, p: 0.99}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 2, next: [{to: g, p: 0.6}], failure_cost: 10},
      manual: {cost: 3, next: [{to: g, p: 0.95}], failure_cost: 10}}
  g: {goal: true}
"""


def _task():
    return vaplan.loads_task(CHAIN, source="chain.yaml")


@pytest.fixture(scope="module")
def browser():
    ART.mkdir(exist_ok=True)
    profile = tempfile.mkdtemp(prefix="vaplan-chromium-")
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=ARGS, headless=True,
                                                   viewport={"width": 1400, "height": 900})
        yield ctx
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from vaplan.data import open_store, synth
    from vaplan.sim import SimulatedModules

    t = _task()
    store = str(tmp_path_factory.mktemp("store") / "t.db")
    st = open_store(store)
    st.add_events(synth(t, trials=60, operators=2, seed=3, levels="all").to_pylist(), task=t)
    st.close()
    app = create_app(tasks=[t], store=store, modules_factory=lambda task: SimulatedModules(task, seed=2),
                     speed=0.6, allowed_hosts=["127.0.0.1"])
    srv, url = start_in_thread(app, host="127.0.0.1", port=0)
    yield app.app.state.console, url
    app.app.state.console.run.shutdown()
    srv.should_exit = True
    srv.thread.join(10)


def _open(browser, url):
    page = browser.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", timeout=20000)
    page.wait_for_selector("body[data-live='1']", timeout=10000)
    return page, errors


def _costs(page):
    return [float(x) for x in page.eval_on_selector_all("#level-table td[data-cost]", "els => els.map(e => e.textContent)")]


def test_plan_page_whatif_changes_the_table(browser, server):
    console, url = server
    page, errors = _open(browser, url + "/#plan")
    page.wait_for_selector("#level-table td.c")
    want = vaplan.levels(_task())
    assert _costs(page) == [round(lv.expected_cost, 1) for lv in want.levels]
    page.screenshot(path=str(ART / "console-plan.png"), full_page=True)
    # why of a cell, then edit a probability with its slider
    page.click("#level-table td.c[data-l='0'][data-s='P2']")
    page.wait_for_selector("#why-params button[data-path='nodes.b.autonomous.next[0].p']")
    assert "operator (M)" in page.inner_text("#why")
    page.click("#why-params button[data-path='nodes.b.autonomous.next[0].p']")
    rev = page.get_attribute("#level-table", "data-rev")
    page.eval_on_selector(".param[data-path='nodes.b.autonomous.next[0].p'] input",
                          "el => { el.value = 0.999; el.dispatchEvent(new Event('input')); }")
    page.wait_for_function(f"document.getElementById('level-table').dataset.rev !== '{rev}'")
    changed = vaplan.levels(_task().with_values({"nodes.b.autonomous.next[0].p": 0.999}))
    page.wait_for_function("document.querySelector('.why .verdict') !== null")
    assert _costs(page) == [round(lv.expected_cost, 1) for lv in changed.levels]
    assert _costs(page) != [round(lv.expected_cost, 1) for lv in want.levels]
    cells = page.eval_on_selector_all("#level-table td.c[data-l='1']", "els => els.map(e => e.dataset.s + e.textContent)")
    assert sorted(cells) == sorted(f"{s}{'A' if s in changed.levels[1].autonomous else 'M'}" for s in ("P1", "P2"))
    page.screenshot(path=str(ART / "console-plan-whatif.png"), full_page=True)
    assert not errors
    page.close()


def test_run_page_slider_prompt_and_mode_indicator(browser, server):
    console, url = server
    page, errors = _open(browser, url + "/#run")
    page.eval_on_selector("#al-slider", "el => { el.value = 0; el.dispatchEvent(new Event('input')); el.dispatchEvent(new Event('change')); }")
    page.click("#btn-start")
    page.wait_for_selector("#mode-indicator[data-mode='manual']")
    page.wait_for_selector("#prompt-body:not([hidden])")
    assert "P1" in page.inner_text("#prompt-text")
    # A_L up to 2 while P1 is manual: applies from the next subtask (P2 runs autonomously)
    page.eval_on_selector("#al-slider", "el => { el.value = 2; el.dispatchEvent(new Event('input')); el.dispatchEvent(new Event('change')); }")
    page.wait_for_function("document.getElementById('al-text').textContent.includes('next subtask')")
    page.screenshot(path=str(ART / "console-run-manual.png"), full_page=True)
    page.click("#btn-success")
    page.wait_for_selector("#mode-indicator[data-mode='autonomous']", timeout=10000)
    assert page.inner_text("#mode-indicator") == "AUTONOMOUS"
    page.screenshot(path=str(ART / "console-run-autonomous.png"), full_page=True)
    page.wait_for_selector("#mode-indicator[data-mode='idle']", timeout=15000)
    log = page.inner_text("#log")
    assert "operator reported success" in log and "A_L 0 -> 2" in log
    assert console.run.snapshot()["last_result"]["level"] == 2
    assert not errors
    page.close()


def test_reconnect_restores_view_and_drop_holds(browser, server):
    console, url = server
    page, _ = _open(browser, url + "/#run")
    page.eval_on_selector("#al-slider", "el => { el.value = 0; el.dispatchEvent(new Event('change')); }")
    page.click("#btn-start")
    page.wait_for_selector("#prompt-body:not([hidden])")
    prompt = console.run.snapshot()["prompt"]
    page.close()  # the browser connection drops: the executive holds
    wait_until(lambda: console.run.snapshot()["status"] == "holding", timeout=10, what="the hold on disconnect")
    assert "hold" in console.run.robot.calls
    held_seen = time.monotonic()
    page2, errors = _open(browser, url + "/#run")
    page2.wait_for_selector("#hold-banner:not([hidden])")
    assert page2.get_attribute("#prompt-card", "data-prompt") == prompt["id"]
    assert "console disconnected" in page2.inner_text("#log")
    page3, _ = _open(browser, url + "/#run")  # a second tab sees the same state
    page3.wait_for_selector("#hold-banner:not([hidden])")
    page2.screenshot(path=str(ART / "console-run-holding.png"), full_page=True)
    held_at_least = time.monotonic() - held_seen
    page2.click("#btn-resume")
    page3.wait_for_selector("#hold-banner", state="hidden")
    page2.click("#btn-success")  # the manual module the hold interrupted ends: its time excludes the hold
    page2.wait_for_function("document.getElementById('prompt-text').textContent.includes('P2')")
    page2.wait_for_function("document.getElementById('log').textContent.includes('not module time')")
    page2.click("#btn-stop")
    page3.wait_for_selector("#mode-indicator[data-mode='idle']", timeout=10000)
    assert console.run.snapshot()["last_result"]["status"] == "stopped"
    ev = console.run.recorder.events(prompt["trial_id"])
    (manual,) = [e for e in ev if e["node"] == "a" and e["mode"] == "manual"]
    (hold,) = [e for e in ev if e["mode"] == "hold"]
    held = hold["end"] - hold["start"]
    assert hold["node"] == "a" and hold["reason"] == "console disconnected" and held >= held_at_least
    assert manual["end"] - manual["start"] == pytest.approx(manual["mono_end"] - manual["mono_start"] - held, abs=1e-6)
    assert manual["end"] == hold["start"]  # the hold row follows the execution it interrupted
    assert not errors
    page2.close()
    page3.close()


# -- the console at 1400 px: seven subtasks, two tasks of one name, a wide chain, a steep chain -----
WIDE = 24  # subtasks of a chain wider than the level table's card
STEEP = """
name: steep chain
units: s
start: a
subtasks: {P1: find, P2: grasp}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 5, next: [{to: b, p: 0.99}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 400, next: [{to: g, p: 0.9}], failure_cost: 20},
      manual: {cost: 6, next: [{to: g, p: 0.99}], failure_cost: 20}}
  g: {goal: true}
"""
DISINFECTION = pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml"


def _wide_chain():
    subs = ", ".join(f"Q{i}: step {i}" for i in range(WIDE))
    nodes = "".join(f"  n{i}: {{subtask: Q{i}, autonomous: {{cost: {1 + i % 3}, next: [{{to: n{i + 1}, p: 0.95}}]}}, "
                    f"manual: {{cost: {2 + i % 2}, next: [{{to: n{i + 1}, p: 0.99}}]}}}}\n" for i in range(WIDE))
    return vaplan.loads_task(f"name: wide chain\nunits: s\nstart: n0\nsubtasks: {{{subs}}}\nnodes:\n{nodes}"
                             f"  n{WIDE}: {{goal: true}}\n", source="wide.yaml")


@pytest.fixture(scope="module")
def seven(tmp_path_factory):
    """A console with the seven-subtask disinfection task, a copy of it elsewhere (same file name and
    task name), a chain wider than the level table's card and a chain whose top level costs > 10x
    its best. Yields the console, the URL and the task ids in that order."""
    from vaplan.sim import SimulatedModules

    other = tmp_path_factory.mktemp("copy") / "other" / "disinfection.yaml"
    other.parent.mkdir()
    other.write_text(DISINFECTION.read_text())
    app = create_app(tasks=[str(DISINFECTION), str(other), _wide_chain(), vaplan.loads_task(STEEP, source="steep.yaml")],
                     warm=False, speed=0.05, modules_factory=lambda task: SimulatedModules(task, seed=2),
                     allowed_hosts=["127.0.0.1"])
    srv, url = start_in_thread(app, host="127.0.0.1", port=0)
    console = app.app.state.console
    yield console, url, list(console.tasks)
    console.run.shutdown()
    srv.should_exit = True
    srv.thread.join(10)


def _box(page, selector):
    return page.eval_on_selector(selector, "e => { const r = e.getBoundingClientRect(); "
                                           "return {l: r.left, r: r.right, t: r.top, b: r.bottom, w: r.width}; }")


def _plan(browser, url, task_id=None):
    page, errors = _open(browser, url + "/#plan")
    page.wait_for_selector("#level-table td.c")
    if task_id is not None:
        page.select_option("#plan-task", task_id)
        page.wait_for_selector(f"#level-table[data-task='{task_id}'] td.c")
    return page, errors


def _slide(page, level):
    page.eval_on_selector("#al-slider", f"el => {{ el.value = {level}; el.dispatchEvent(new Event('input')); }}")


def test_level_table_keeps_the_G_column_in_view_at_1400px(browser, seven):
    console, url, ids = seven
    page, errors = _plan(browser, url, ids[0])
    assert page.viewport_size["width"] == 1400 and len(console.tasks[ids[0]].task.subtasks) == 7
    wrap, g = _box(page, ".levels-wrap"), _box(page, "#level-table thead th.gopt")
    assert g["r"] <= wrap["r"] + 0.5 and page.eval_on_selector(".levels-wrap", "e => e.scrollWidth <= e.clientWidth")
    assert page.is_hidden(".scroll-hint")
    page.screenshot(path=str(ART / "console-plan-seven.png"), full_page=True)
    # a table wider than its card scrolls, says so, and keeps G in view at the right edge
    page.select_option("#plan-task", ids[2])
    page.wait_for_selector(f"#level-table[data-task='{ids[2]}']")
    page.wait_for_selector(".levels-wrap.scrolls")
    wrap, g = _box(page, ".levels-wrap"), _box(page, "#level-table thead th.gopt")
    assert wrap["l"] < g["l"] and g["r"] <= wrap["r"] + 0.5 and page.is_visible(".scroll-hint")
    assert not errors
    page.close()


def test_cost_curve_clips_a_huge_level_or_shows_a_log_scale(browser, seven):
    console, url, ids = seven
    page, errors = _plan(browser, url, ids[0])
    costs = [lv.expected_cost for lv in vaplan.levels(console.tasks[ids[0]].task).levels]
    top = costs.index(max(costs))
    assert max(costs) > 3 * min(costs)  # one level far above the rest
    # linear: the huge level is a marker at the top edge with its value; the others use the height
    assert f"{max(costs):.1f}" in page.text_content(f"#curve .clip[data-level='{top}'] text")
    ys = page.eval_on_selector_all("#curve circle.pt", "els => els.map(e => +e.getAttribute('cy'))")
    assert len(ys) == len(costs) - 1 and max(ys) - min(ys) > 100
    assert f"level {top} (E = {max(costs):.1f})" in page.inner_text("#curve-note")
    page.locator("#curve").screenshot(path=str(ART / "console-curve-clipped.png"))
    # log: every level is a point, on decade ticks
    page.check("#curve-log")
    page.wait_for_selector("#curve[data-scale='log']")
    assert page.locator("#curve .clip").count() == 0 and page.locator("#curve circle.pt").count() == len(costs)
    assert "1000" in page.eval_on_selector_all("#curve text.ytick", "els => els.map(e => e.textContent)")
    page.locator("#curve").screenshot(path=str(ART / "console-curve-log.png"))
    assert not errors
    page.close()


def test_tasks_of_one_name_show_their_files(browser, seven):
    console, url, ids = seven
    name = console.tasks[ids[0]].task.name
    assert console.tasks[ids[1]].task.name == name
    page, errors = _plan(browser, url)
    for sel in ("#plan-task", "#run-task", "#data-task"):
        labels = page.eval_on_selector_all(f"{sel} option", "els => els.map(e => e.textContent)")
        assert len(labels) == len(set(labels)) == len(ids)
        assert labels[0].startswith(f"{name} · file: examples/disinfection.yaml (7 subtasks")
        assert labels[1].startswith(f"{name} · file: other/disinfection.yaml (7 subtasks")
    assert not errors
    page.close()


def test_run_page_runs_the_task_the_plan_page_shows(browser, seven):
    _, url, ids = seven
    page, errors = _plan(browser, url)
    page.select_option("#plan-task", ids[2])
    page.click("a[data-page='run']")
    assert page.eval_on_selector("#run-task", "e => e.value") == ids[2]
    page.select_option("#run-task", ids[1])  # and the other way round
    assert page.eval_on_selector("#plan-task", "e => e.value") == ids[1]
    page.reload()  # kept for this tab
    page.wait_for_selector("body[data-ready='1']")
    assert page.eval_on_selector("#run-task", "e => e.value") == ids[1] == page.eval_on_selector("#plan-task", "e => e.value")
    assert not errors
    page.close()


def test_trials_input_stays_inside_its_card(browser, seven):
    _, url, _ = seven
    page, errors = _open(browser, url + "/#run")
    card, trials, op = _box(page, ".controls"), _box(page, "#run-trials"), _box(page, "#run-operator")
    assert card["l"] < trials["l"] and trials["r"] <= card["r"] - 12 and op["r"] < trials["l"]
    page.locator(".controls").screenshot(path=str(ART / "console-run-controls.png"))
    assert not errors
    page.close()


@pytest.mark.parametrize(("index", "policy", "label"), [(2, "vap", "VAP: A_L threshold (Alg. 2.1)"),
                                                        (0, "vap+", "VAP+: ladder level (Alg. 3.1)")])
def test_policy_selector_names_the_policy_as_the_status_does(browser, seven, index, policy, label):
    console, url, ids = seven
    assert console.run.wait(20)  # no run of an earlier test still ending (its state would show)
    page, errors = _plan(browser, url, ids[index])
    page.click("a[data-page='run']")
    page.wait_for_function(f"document.querySelector(\"#run-policy-kind option[value='vap']\").textContent === {label!r}")
    page.click("#btn-start")
    page.wait_for_function(f"document.getElementById('run-policy').textContent === {label!r}")
    assert console.run.snapshot()["policy"] == policy
    assert page.inner_text("#run-policy") == label and page.is_disabled("#run-task")
    page.click("#btn-stop")
    page.wait_for_selector("#mode-indicator[data-mode='idle']", timeout=20000)
    assert console.run.wait(20)
    assert not errors
    page.close()


def test_a_level_far_above_the_best_warns(browser, seven):
    console, url, ids = seven
    assert console.run.wait(20)  # no run of an earlier test still ending (the Run page would follow it)
    page, errors = _plan(browser, url, ids[3])
    page.click("a[data-page='run']")
    costs = [lv.expected_cost for lv in vaplan.vap(console.tasks[ids[3]].task).levels]
    best, top = costs.index(min(costs)), costs.index(max(costs))
    assert costs[top] >= 10 * costs[best]
    page.wait_for_function(f"document.getElementById('al-slider').max === '{len(costs) - 1}'")
    _slide(page, top)
    page.wait_for_selector(f"#al-warn.warn[data-level='{top}']")
    text = page.inner_text("#al-warn")
    assert text.startswith("⚠") and f"{costs[top] / costs[best]:.1f}× the best level {best}" in text
    assert f"+{costs[top] - costs[best]:.1f} s per trial" in text
    page.locator(".al-card").screenshot(path=str(ART / "console-run-level-warning.png"))
    _slide(page, best)
    page.wait_for_selector(f"#al-warn:not(.warn):not(.caution)[data-level='{best}']")
    assert "cheapest" in page.inner_text("#al-warn")
    # between 1.5x and 10x: a caution, no warning sign (the disinfection task's top level)
    page.select_option("#run-task", ids[0])
    d = [lv.expected_cost for lv in vaplan.levels(console.tasks[ids[0]].task).levels]
    dt, db = d.index(max(d)), d.index(min(d))
    assert 1.5 <= d[dt] / d[db] < 10
    page.wait_for_function(f"document.getElementById('al-slider').max === '{len(d) - 1}'")
    _slide(page, dt)
    page.wait_for_selector(f"#al-warn.caution[data-level='{dt}']")
    assert not page.inner_text("#al-warn").startswith("⚠")
    # while a run is going the warning follows the level it runs at
    page.click("#btn-start")
    page.wait_for_function("document.getElementById('run-policy').textContent !== '–'")
    page.wait_for_selector(f"#al-warn.caution[data-level='{dt}']")
    page.click("#btn-stop")
    page.wait_for_selector("#mode-indicator[data-mode='idle']", timeout=20000)
    assert console.run.wait(20)
    assert not errors
    page.close()


def test_data_page(browser, server):
    _, url = server
    page, errors = _open(browser, url + "/#data")
    page.wait_for_selector("#trials-table tbody tr")
    page.wait_for_selector("#cmp-table tr.avg")
    page.wait_for_selector("#ops-table tbody tr")
    page.wait_for_selector("#fit-table tbody tr")
    assert page.locator("#cmp-plot rect").count() > 0
    head = page.inner_text("#cmp-table thead")
    assert "Pred." in head and "Meas." in head
    page.screenshot(path=str(ART / "console-data.png"), full_page=True)
    assert not errors
    page.close()


def test_token_page_and_upload_limits(browser):
    app = create_app(tasks=[_task()], token="tok-123", max_upload=400, warm=False)
    srv, url = start_in_thread(app, host="127.0.0.1", port=0, token="tok-123")
    try:
        page = browser.new_page()
        page.goto(url + "/")
        page.wait_for_selector("#tok")
        page.fill("#tok", "wrong")
        page.click("button[type=submit]")
        page.wait_for_function("document.getElementById('err').textContent === 'wrong token'")
        page.fill("#tok", "tok-123")
        page.click("button[type=submit]")
        page.wait_for_selector("body[data-live='1']", timeout=20000)  # WebSocket accepted via subprotocol
        page.wait_for_selector("#level-table td.c")
        # an oversize upload is refused client- and server-side, a malformed one names the file
        big = tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False)
        big.write("#" * 1000)
        big.close()
        page.set_input_files("#upload", big.name)
        page.wait_for_function("document.getElementById('plan-msg').textContent.includes('limit')")
        bad = tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False, prefix="bad")
        bad.write("name: [unclosed\n")
        bad.close()
        page.set_input_files("#upload", bad.name)
        page.wait_for_function(f"document.getElementById('plan-msg').textContent.includes('{os.path.basename(bad.name)}')")
        page.screenshot(path=str(ART / "console-token-upload-error.png"), full_page=True)
        os.unlink(big.name)
        os.unlink(bad.name)
        page.close()
    finally:
        srv.should_exit = True
        srv.thread.join(10)


def test_run_page_adaptive_proposal_approve(browser, server):
    console, url = server
    page, errors = _open(browser, url + "/#run")
    page.select_option("#run-policy-kind", "adaptive")
    page.fill("#run-trials", "4")  # a robot fault at P1 can end a trial before P2
    page.click("#btn-start")
    page.wait_for_function("document.getElementById('prompt-text').textContent.includes('P2')", timeout=15000)
    console.run.update({"nodes.b.autonomous.next[0].p": 0.999})  # the numbers move: re-plan at the next node
    page.click("#btn-success")
    page.wait_for_selector("#proposal-card:not([hidden])", timeout=10000)
    assert "E " in page.inner_text("#proposal-text")
    page.screenshot(path=str(ART / "console-run-proposal.png"), full_page=True)
    page.click("#btn-approve")
    page.wait_for_selector("#proposal-card[hidden]", state="attached")
    page.wait_for_function("document.getElementById('log').textContent.includes('operator approved')")
    page.click("#btn-stop")
    page.wait_for_selector("#mode-indicator[data-mode='idle']", timeout=20000)
    assert console.run.executive.policy.proposals[-1][1] == "approved"
    assert not errors
    page.close()


# -- the task graph under the selected level --------------------------------------------------------
def test_the_graph_endpoint_draws_the_levels_plan(server):
    _, server = server
    ladder = vaplan.levels(_task())
    with httpx.Client(base_url=server) as c:
        task_id = c.get("/api/tasks").json()["tasks"][0]["id"]
        for lv in ladder.levels:
            r = c.post(f"/api/tasks/{task_id}/graph.svg", json={"level": lv.level})
            assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")
            assert r.text == to_svg(_task(), lv.autonomous)
        r = c.post(f"/api/tasks/{task_id}/graph.svg", json={})
        assert r.text == to_svg(_task(), ladder.optimal.autonomous)
        changed = {"nodes.b.autonomous.next[0].p": 0.999}  # a what-if: the optimal level moves
        r = c.post(f"/api/tasks/{task_id}/graph.svg", json={"changes": changed})
        moved = vaplan.levels(_task().with_values(changed))
        assert r.text == to_svg(_task().with_values(changed), moved.optimal.autonomous)
        r = c.post(f"/api/tasks/{task_id}/graph.svg", json={"level": 9})
        assert r.status_code == 422 and "level must be an integer in [0, 2], got 9" in r.json()["error"]


def _shown_level(page):
    page.wait_for_function("document.getElementById('graph').complete && document.getElementById('graph').naturalWidth > 0")
    return int(page.get_attribute("#graph", "data-level"))


def test_the_plan_page_draws_the_selected_level(browser, server):
    _, server = server
    page, errors = _open(browser, server + "/#plan")
    page.wait_for_selector("#graph[data-level]", timeout=20000)
    ladder = vaplan.levels(_task())
    assert _shown_level(page) == ladder.optimal_level
    assert page.eval_on_selector_all("#graph-level option", "els => els.length") == len(ladder.levels)
    page.screenshot(path=str(ART / "console-plan-graph.png"), full_page=True)
    page.select_option("#graph-level", "2")
    page.wait_for_selector("#graph[data-level='2']")
    assert _shown_level(page) == 2
    # the drawing is that level's plan: the image the page shows is the server's drawing of level 2
    svg = page.evaluate("fetch(document.getElementById('graph').src).then(r => r.text())")
    assert svg == to_svg(_task(), ladder.levels[2].autonomous)
    # a click in the level table selects that level for the drawing too
    page.click("#level-table td.c[data-l='0'][data-s='P2']")
    page.wait_for_selector("#graph[data-level='0']")
    assert page.input_value("#graph-level") == "0"
    page.locator("#graph-card").screenshot(path=str(ART / "console-plan-graph-level0.png"))
    assert not errors
    page.close()
