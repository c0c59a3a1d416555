"""End-to-end tests in a real browser: Debian's chromium driven by Playwright.

Skipped when /usr/bin/chromium is missing, unless VAPLAN_REQUIRE_SERVICES=1 (then they fail).
Screenshots go to test-artifacts/ (gitignored).
"""

import os
import pathlib
import shutil
import tempfile

import pytest

import vaplan
from support import require_module
from vaplan.web import create_app, start_in_thread

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ART = pathlib.Path(__file__).resolve().parents[2] / "test-artifacts"

if not os.path.exists(CHROMIUM):
    if os.environ.get("VAPLAN_REQUIRE_SERVICES") == "1":
        raise RuntimeError(f"{CHROMIUM} is missing and VAPLAN_REQUIRE_SERVICES=1")
    pytest.skip(f"{CHROMIUM} is not installed", allow_module_level=True)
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
    import time

    end = time.monotonic() + 10
    while console.run.snapshot()["status"] != "holding" and time.monotonic() < end:
        time.sleep(0.05)
    assert console.run.snapshot()["status"] == "holding" and "hold" in console.run.robot.calls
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


# -- the console at 1400 px with seven subtasks, two tasks of one name, a wide chain ----------------
WIDE = 24  # subtasks of a chain wider than the level table's card


def _wide_chain():
    subs = ", ".join(f"Q{i}: step {i}" for i in range(WIDE))
    nodes = "".join(f"  n{i}: {{subtask: Q{i}, autonomous: {{cost: {1 + i % 3}, next: [{{to: n{i + 1}, p: 0.95}}]}}, "
                    f"manual: {{cost: {2 + i % 2}, next: [{{to: n{i + 1}, p: 0.99}}]}}}}\n" for i in range(WIDE))
    return vaplan.loads_task(f"name: wide chain\nunits: s\nstart: n0\nsubtasks: {{{subs}}}\nnodes:\n{nodes}"
                             f"  n{WIDE}: {{goal: true}}\n", source="wide.yaml")


@pytest.fixture(scope="module")
def seven(tmp_path_factory):
    from vaplan.sim import SimulatedModules

    mine = pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml"
    other = tmp_path_factory.mktemp("copy") / "other" / "disinfection.yaml"  # same file and task name
    other.parent.mkdir()
    other.write_text(mine.read_text())
    app = create_app(tasks=[str(mine), str(other), _wide_chain()], warm=False, speed=0.05,
                     modules_factory=lambda task: SimulatedModules(task, seed=2), allowed_hosts=["127.0.0.1"])
    srv, url = start_in_thread(app, host="127.0.0.1", port=0)
    yield app.app.state.console, url
    app.app.state.console.run.shutdown()
    srv.should_exit = True
    srv.thread.join(10)


def _box(page, selector):
    return page.eval_on_selector(selector, "e => { const r = e.getBoundingClientRect(); "
                                           "return {l: r.left, r: r.right, t: r.top, b: r.bottom, w: r.width}; }")


def test_console_at_1400px_with_seven_subtasks(browser, seven):
    console, url = seven
    page, errors = _open(browser, url + "/#plan")
    page.wait_for_selector("#level-table td.c")
    # two tasks with the same name: the selector shows their files
    labels = page.eval_on_selector_all("#plan-task option", "els => els.map(e => e.textContent)")
    assert len(set(labels)) == 3
    assert "file: examples/disinfection.yaml" in labels[0] and "file: other/disinfection.yaml" in labels[1]
    # the G column fits in the table's card at 1400 px
    wrap = _box(page, ".levels-wrap")
    g = _box(page, "#level-table thead th.gopt")
    assert g["r"] <= wrap["r"] + 0.5 and page.eval_on_selector(".levels-wrap", "e => e.scrollWidth <= e.clientWidth")
    # one huge level (1077 s beside ~280 s) is clipped with a marker, not flattening the others
    want = vaplan.levels(vaplan.load_task(vaplan.__file__.replace("__init__.py", "examples/disinfection.yaml")))
    costs = [lv.expected_cost for lv in want.levels]
    assert max(costs) > 3 * min(costs)
    top = costs.index(max(costs))
    assert f"{max(costs):.1f}" in page.text_content(f"#curve .clip[data-level='{top}'] text")
    ys = page.eval_on_selector_all("#curve circle.pt", "els => els.map(e => +e.getAttribute('cy'))")
    assert len(ys) == len(costs) - 1 and max(ys) - min(ys) > 100  # the rest use the plot's height
    assert "above the scale" in page.inner_text("#curve-note")
    page.screenshot(path=str(ART / "console-plan-seven.png"), full_page=True)
    page.check("#curve-log")  # the log scale shows every level
    page.wait_for_selector("#curve[data-scale='log']")
    assert page.locator("#curve .clip").count() == 0 and page.locator("#curve circle.pt").count() == len(costs)
    assert "1000" in page.eval_on_selector_all("#curve text.ytick", "els => els.map(e => e.textContent)")
    page.locator("#curve").screenshot(path=str(ART / "console-curve-log.png"))
    page.uncheck("#curve-log")
    # a table wider than its card scrolls, visibly, and keeps G in view
    wide = console.tasks[page.eval_on_selector("#plan-task option:nth-child(3)", "e => e.value")]
    page.select_option("#plan-task", wide.id)
    page.wait_for_selector(".levels-wrap.scrolls")
    wrap, g = _box(page, ".levels-wrap"), _box(page, "#level-table thead th.gopt")
    assert wrap["l"] < g["l"] and g["r"] <= wrap["r"] + 0.5
    assert page.is_visible(".scroll-hint")
    # the Run page runs the task the Plan page shows, and the other way round
    page.click("a[data-page='run']")
    assert page.eval_on_selector("#run-task", "e => e.value") == wide.id
    assert page.inner_text("#run-policy-kind option[value='vap']") == "VAP: A_L threshold (Alg. 2.1)"
    disinf = page.eval_on_selector("#run-task option:nth-child(2)", "e => e.value")
    page.select_option("#run-task", disinf)
    assert page.eval_on_selector("#plan-task", "e => e.value") == disinf
    page.wait_for_function("document.querySelector(\"#run-policy-kind option[value='vap']\").textContent.startsWith('VAP+')")
    # the Trials input stays inside its card
    card, trials = _box(page, ".controls"), _box(page, "#run-trials")
    assert trials["r"] <= card["r"] - 12
    # choosing a level far above the best one warns, and says by how much
    best = min(range(len(costs)), key=lambda i: costs[i])
    page.eval_on_selector("#al-slider", f"el => {{ el.value = {top}; el.dispatchEvent(new Event('input')); }}")
    page.wait_for_selector(f"#al-warn.warn[data-level='{top}']")
    text = page.inner_text("#al-warn")
    assert f"{costs[top] / costs[best]:.1f}× the best level {best}" in text and f"+{costs[top] - costs[best]:.1f} s" in text
    page.eval_on_selector("#al-slider", f"el => {{ el.value = {best}; el.dispatchEvent(new Event('input')); }}")
    page.wait_for_function("document.getElementById('al-warn').textContent.includes('cheapest')")
    page.eval_on_selector("#al-slider", f"el => {{ el.value = {top}; el.dispatchEvent(new Event('input')); }}")
    page.screenshot(path=str(ART / "console-run-level-warning.png"), full_page=True)
    # the status names the policy as the selector does
    page.click("#btn-start")
    page.wait_for_function("document.getElementById('run-policy').textContent !== '–'")
    assert page.inner_text("#run-policy") == page.inner_text("#run-policy-kind option[value='vap']")
    assert page.is_disabled("#run-task")
    page.click("#btn-stop")
    page.wait_for_selector("#mode-indicator[data-mode='idle']", timeout=20000)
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
