"""The door cell's teleop widget in a real browser (Debian's chromium via Playwright): held arrow keys
drive the base, a click on the image marks the handle and ends P1, and on the console's Run page
(``vaplan serve --cell disinfection``, with a token) the widget answers a manual module."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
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


def test_console_run_page_hands_a_door_module_to_the_widget(browser):
    from vaplan.cli import build_parser
    from vaplan.cli.web import app_options
    from vaplan.web import create_app as console_app

    token = "s3cret"
    args = build_parser().parse_args(["serve", "--cell", "disinfection", "--port", "0", "--demo-speed", "0",
                                      "--token", token])
    srv, url = start_in_thread(console_app(**app_options(args), warm=False), host="127.0.0.1", port=args.port,
                               token=token)
    pg = browser.new_page()
    pg.set_viewport_size({"width": 1400, "height": 1000})
    try:
        errors = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        frame = start_all_manual(pg, url, token)
        assert frame.locator("#auto").inner_text().startswith("MANUAL P2")
        assert pg.get_attribute("#teleop-slot", "data-node") == "align"
        assert pg.is_hidden("#prompt-body")  # the console does not prompt: the widget answers
        frame.locator("#ov").click(position={"x": 5, "y": 5})  # focus the widget
        frame.locator("body").press("d")  # subtask done

        def logged():
            s = httpx.get(url + "/api/run", headers={"Authorization": "Bearer " + token}, timeout=30).json()
            return any(e["text"].startswith("align manual: ") for e in s["log"])

        wait_until(logged, timeout=60, interval=0.2, what="the manual P2 recorded")
        stop_run(pg, errors)
    finally:
        pg.close()
        srv.should_exit = True
        srv.thread.join(10)
