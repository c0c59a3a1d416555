"""The door cell's teleop widget in a real browser (Debian's chromium via Playwright): held arrow keys
drive the base, a click on the image marks the handle and ends P1, and on the console's Run page
(``vaplan serve --cell disinfection``, with a token) the widget answers a manual module."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from support import require, require_module, wait_until  # noqa: E402
from support.console_page import start_all_manual, stop_run  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
sync_api = require_module("playwright.sync_api")
require_module("fastapi")
require_module("mujoco")
require_module("cv2")
httpx = require_module("httpx")

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "sim_disinfection"))
from test_teleop_door import _Manual  # noqa: E402

from vaplan.sim.disinfection.door_judge import JUDGE  # noqa: E402
from vaplan.sim.disinfection.door_operators import patches  # noqa: E402
from vaplan.sim.disinfection.door_teleop import TeleopDoor  # noqa: E402
from vaplan.sim.disinfection.door_world import DOOR_X, generate_door_scene  # noqa: E402
from vaplan.web import start_in_thread  # noqa: E402
from vaplan.web.routers.teleop import create_app  # noqa: E402

pytestmark = [pytest.mark.timeout(240)]
ART = os.path.join(os.path.dirname(__file__), "..", "..", "test-artifacts")
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]


@pytest.fixture(scope="module")
def browser():
    require(os.path.exists(CHROMIUM), CHROMIUM)
    profile = tempfile.mkdtemp(prefix="vaplan-door-chromium-")
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=ARGS, headless=True)
        yield ctx
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


def test_keys_drive_the_base_and_a_click_marks_the_handle(browser):
    sc = replace(generate_door_scene("knob", seed=4), start=(DOOR_X - 1.2, 0.0, 0.0), handle_y=0.0)
    s = TeleopDoor(scene=sc)
    srv, url = start_in_thread(create_app(s), host="127.0.0.1", port=0)
    pg = browser.new_page()
    try:
        errors = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(url + "/")
        pg.wait_for_selector("body[data-ready='1']", timeout=30000)
        assert pg.inner_text("#auto") == "MANUAL" and pg.get_attribute("body", "data-mode") == "base"
        assert "q / e: turn" in pg.inner_text("#help")
        x0 = s.cell.base_pose[0]
        pg.locator("#ov").click(position={"x": 5, "y": 5})  # focus the widget
        pg.keyboard.down("ArrowUp")
        pg.wait_for_timeout(1000)
        pg.keyboard.up("ArrowUp")
        wait_until(lambda: s.cell.base_pose[0] - x0 > 0.05, timeout=10, what="the base to drive forward")
        # P1 handed to the person: a click on the handle in the page ends it
        job = _Manual(s, "P1")
        pg.wait_for_function("() => document.body.dataset.subtask === 'P1'", timeout=10000)
        handle, _ = patches(s._seen().rgb)
        rr, cc = np.nonzero(handle)
        k = 640 / s.cell.width
        pg.locator("#ov").click(position={"x": float(cc.mean() * k), "y": float(rr.mean() * k)})
        assert job.join() == ("ok", 0.0)
        assert JUDGE.after(s.state, "P1") is None
        assert not errors, errors
    finally:
        pg.close()
        srv.should_exit = True
        srv.thread.join(10)


def _box(loc):
    b = loc.bounding_box()
    return b["x"], b["y"], b["x"] + b["width"], b["y"] + b["height"]


def test_console_run_page_hands_a_door_module_to_the_widget(browser, tmp_path):
    from vaplan.cli import build_parser
    from vaplan.cli.web import app_options
    from vaplan.sim.disinfection.door_teleop import CONTROLS
    from vaplan.web import create_app as console_app

    token = "s3cret"
    args = build_parser().parse_args(["serve", "--cell", "disinfection", "--port", "0", "--demo-speed", "0",
                                      "--token", token, "--store", str(tmp_path / "trials.db")])
    app = console_app(**app_options(args), warm=False)
    session, run = app.app.state.cell, app.app.state.console.run
    srv, url = start_in_thread(app, host="127.0.0.1", port=args.port, token=token)
    pg = browser.new_page()
    pg.set_viewport_size({"width": 1400, "height": 1000})
    try:
        errors = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        frame = start_all_manual(pg, url, token)
        assert frame.locator("#auto").inner_text().startswith("MANUAL P2")
        assert pg.get_attribute("#teleop-slot", "data-node") == "align"
        assert pg.is_hidden("#prompt-body")  # the console does not prompt: the widget answers
        assert pg.is_hidden("#prompt-empty")  # ... nor says that no manual module is waiting
        # the key hint is the door cell's, for this subtask, and nothing of the widget is cut off
        pg.wait_for_function("document.getElementById('teleop-keys').textContent.includes('q / e')")
        assert pg.inner_text("#teleop-keys") == CONTROLS["P2"]["help"]
        fx0, fy0, fx1, fy1 = _box(pg.locator("#teleop-frame"))
        cx0, cy0, cx1, cy1 = _box(frame.locator("#cam"))
        assert cx1 - cx0 >= 700 and fx0 <= cx0 and cx1 <= fx1 + 0.5  # a large camera view, whole
        inner = frame.locator("body").evaluate("b => b.getBoundingClientRect().height")
        assert fy1 - fy0 >= inner and _box(frame.locator("#readouts"))[3] <= fy1
        # the robot starts looking at the door: the handle is in the first manual view
        cell = session.cell
        col, row, depth = cell.project(cell.handle_center())
        assert depth > 0 and abs(col - (cell.width - 1) / 2) < cell.width / 6 and 0 <= row < cell.height
        # (whether a person's glance finds it there depends on the layout's clutter and light, as
        # in a real deployment: tests/sim_disinfection checks that on clean scenes)
        pg.screenshot(path=os.path.join(ART, "console-run-door-teleop.png"), full_page=True)
        # a hold during the manual module: the cell's clock stops and the hold is its own row
        def polls():  # the widget's POST /cell/state answers (each one a tick when not held)
            return int(frame.locator("body").get_attribute("data-polls"))

        pg.click("#btn-hold")
        frame.locator("body[data-held='1']").wait_for(timeout=20000)
        t0, t_held, seen = time.monotonic(), session.cell.time, polls()
        frame.locator("#ov").click(position={"x": 5, "y": 5})
        frame.locator("body").press("ArrowUp")  # refused while held (409)
        wait_until(lambda: polls() >= seen + 10, timeout=30, interval=0.05, what="ten polls while held")
        assert session.cell.time == t_held and run.holding
        held_at_least = time.monotonic() - t0
        pg.click("#btn-resume")
        frame.locator("body[data-held='0']").wait_for(timeout=20000)
        frame.locator("#ov").click(position={"x": 5, "y": 5})  # focus the widget
        frame.locator("body").press("d")  # subtask done

        def recorded():
            return [e for e in run.recorder.events() if e["node"] == "align"]

        rows = wait_until(lambda: len(recorded()) >= 2 and recorded(), timeout=60, interval=0.2,
                          what="the manual P2 recorded")
        manual, hold = rows[0], rows[1]
        assert (manual["mode"], hold["mode"], hold["reason"]) == ("manual", "hold", "operator hold")
        held = hold["end"] - hold["start"]
        assert held >= held_at_least and hold["mono_end"] - hold["mono_start"] == pytest.approx(held)
        # the manual module's time is the cell's simulated time, which stood still while held
        assert manual["end"] - manual["start"] <= (manual["mono_end"] - manual["mono_start"]) - held_at_least + 1e-6
        stop_run(pg, errors)
    finally:
        pg.close()
        srv.should_exit = True
        srv.thread.join(10)
