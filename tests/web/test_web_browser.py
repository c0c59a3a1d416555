"""End-to-end tests in a real browser: Debian's chromium driven by Playwright.

Skipped when /usr/bin/chromium is missing, unless VAPLAN_REQUIRE_SERVICES=1 (then they fail: see
``support.require``).
Screenshots go to test-artifacts/ (gitignored).
"""

import os
import pathlib
import shutil
import tempfile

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
    page2, errors = _open(browser, url + "/#run")
    page2.wait_for_selector("#hold-banner:not([hidden])")
    assert page2.get_attribute("#prompt-card", "data-prompt") == prompt["id"]
    assert "console disconnected" in page2.inner_text("#log")
    page3, _ = _open(browser, url + "/#run")  # a second tab sees the same state
    page3.wait_for_selector("#hold-banner:not([hidden])")
    page2.screenshot(path=str(ART / "console-run-holding.png"), full_page=True)
    page2.click("#btn-resume")
    page3.wait_for_selector("#hold-banner", state="hidden")
    page2.click("#btn-stop")
    page3.wait_for_selector("#mode-indicator[data-mode='idle']", timeout=10000)
    assert console.run.snapshot()["last_result"]["status"] == "stopped"
    assert not errors
    page2.close()
    page3.close()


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
