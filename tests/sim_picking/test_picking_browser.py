"""The teleop widget in a real browser (Debian's chromium via Playwright): a scripted operator reads
the HUD in the page and picks an object with the keyboard (arrows, m, space, h)."""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time

import pytest  # noqa: E402

from support import require, require_module
from support.console_page import start_all_manual, stop_run

CHROMIUM = "/usr/bin/chromium"
require(os.path.exists(CHROMIUM), f"{CHROMIUM} (apt-get install chromium)")
sync_api = require_module("playwright.sync_api")
require_module("fastapi")
require_module("mujoco")

sys.path.insert(0, os.path.dirname(__file__))
from test_picking_teleop import SEED, HudPilot  # noqa: E402

from vaplan.sim.picking.pick_teleop import TeleopCell  # noqa: E402
from vaplan.web import start_in_thread  # noqa: E402
from vaplan.web.routers.teleop import create_app  # noqa: E402

pytestmark = [pytest.mark.timeout(180)]
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]


@pytest.fixture(scope="module")
def server():
    app = create_app(TeleopCell(seed=SEED, n_clutter=0))
    srv, url = start_in_thread(app, host="127.0.0.1", port=0)
    yield app, url
    srv.should_exit = True
    srv.thread.join(10)


@pytest.fixture(scope="module")
def page(server):
    profile = tempfile.mkdtemp(prefix="vaplan-cell-chromium-")
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=ARGS, headless=True)
        pg = ctx.new_page()
        errors = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(server[1] + "/")
        pg.wait_for_selector("body[data-ready='1']", timeout=30000)
        yield pg, errors
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


def _hud(pg):
    d = pg.evaluate("() => ({...document.body.dataset})")

    def num(k):
        v = d.get(k)
        return None if v in (None, "", "null", "undefined") else float(v)

    return {"mode": d.get("mode"), "gripper": d.get("gripper"), "verdict": d.get("verdict") or None,
            "width": int(d["width"]), "height": int(d["height"]),
            "detection": json.loads(d["detection"]) if d.get("detection") else None,
            "distances": {"left": num("left"), "center": num("center"), "right": num("right")}}


def _fresh(pg):
    """Wait for a HUD refresh after the last action."""
    t = pg.evaluate("() => performance.now()")
    pg.wait_for_function(f"() => performance.now() > {t} + 250")
    return _hud(pg)


def _mode(pg, want):
    """Press m (next mode) until the HUD shows ``want``, each press waited for in the page."""
    for _ in range(5):
        mode = _hud(pg)["mode"]
        if mode == want:
            return
        pg.keyboard.press("m")
        pg.wait_for_function("(was) => document.body.dataset.mode !== was", arg=mode, timeout=10000)
    assert _hud(pg)["mode"] == want


def _stick(pg, ax, ay):
    keys = []
    if ax > 0.05:
        keys.append("ArrowRight")
    elif ax < -0.05:
        keys.append("ArrowLeft")
    if ay > 0.05:
        keys.append("ArrowUp")
    elif ay < -0.05:
        keys.append("ArrowDown")
    if not keys:
        return
    # a key is full deflection: hold it for the time the pilot's proportional command would take
    # (25 px of image error ~ 0.5 s at the joystick's 10 cm/s), slightly short to avoid overshoot
    ms = max(30, int(450 * max(abs(ax), abs(ay))))
    for k in keys:
        pg.keyboard.down(k)
    pg.wait_for_timeout(ms)
    for k in keys:
        pg.keyboard.up(k)


def test_keyboard_teleop_picks_an_object(page, server):
    pg, errors = page
    hud = _hud(pg)
    assert hud["mode"] == "xy" and pg.inner_text("#auto") == "MANUAL"
    pilot = HudPilot(xy_tol=2.5)
    phase_mode = {"xy": "xy", "roll": "roll", "z": "z"}
    deadline = time.monotonic() + 120
    while pilot.phase != "grasp" and time.monotonic() < deadline:
        hud = _fresh(pg)
        phase, axes = pilot.decide(hud)
        if os.environ.get("VAPLAN_DEBUG_TELEOP"):
            print(phase, axes, hud["detection"], hud["distances"], hud["mode"], flush=True)
        if phase == "grasp":
            break
        _mode(pg, phase_mode[phase])
        _stick(pg, *axes)
    assert pilot.phase == "grasp", "the scripted operator did not reach the grasp"
    pg.keyboard.press(" ")  # gripper button
    pg.wait_for_function("() => document.body.dataset.gripper === 'closed'", timeout=5000)
    pg.wait_for_timeout(1200)
    _mode(pg, "z")
    pg.keyboard.down("ArrowUp")
    pg.wait_for_timeout(1500)
    pg.keyboard.up("ArrowUp")
    pg.keyboard.press("h")
    pg.wait_for_function("() => document.body.dataset.verdict === 'success'", timeout=10000)
    assert pg.inner_text("#verdict") == "success"
    assert not errors


# -- the same widget plugged into the console's Run page (vaplan serve --cell uncluttered) ------------
@pytest.mark.parametrize("token", [None, "s3cret"])
def test_console_run_page_shows_the_cell_widget_in_the_teleop_slot(token, page):
    from vaplan.cli import build_parser
    from vaplan.cli.web import app_options
    from vaplan.web import create_app as console_app

    argv = ["serve", "--cell", "uncluttered", "--port", "0", "--demo-speed", "0"] + (["--token", token] if token else [])
    args = build_parser().parse_args(argv)
    app = console_app(**app_options(args), warm=False)
    srv, url = start_in_thread(app, host="127.0.0.1", port=args.port)
    pg = page[0].context.new_page()  # the module's browser (one sync Playwright per thread)
    pg.set_viewport_size({"width": 1400, "height": 1000})
    try:
        errors = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        frame = start_all_manual(pg, url, token, timeout_ms=30000)
        assert frame.locator("#auto").inner_text().startswith("MANUAL P1")
        assert pg.get_attribute("#teleop-slot", "data-node") == "xy"
        assert pg.is_hidden("#prompt-body")  # the console does not prompt: the widget answers
        frame.locator("#ov").click(position={"x": 5, "y": 5})  # focus the widget
        frame.locator("body").press("d")  # subtask done
        pg.wait_for_function("() => document.getElementById('teleop-slot').dataset.node === 'roll_first'",
                             timeout=20000)
        assert pg.is_hidden("#prompt-body")
        stop_run(pg, errors, timeout_ms=20000)
    finally:
        pg.close()
        srv.should_exit = True
        srv.thread.join(10)
